"""The hardware bridge's control logic, without rclpy: setpoints → slew-limited lengths → pulses.

:class:`ServoController` is a plain state machine driven by :meth:`ServoController.tick` at the
control rate with an explicit monotonic time ``now`` (s), so tests can run it against the pty
board emulator with simulated time. It owns

* the commanded tendon lengths (m), moved toward the target by at most the slew limit of each
  tendon (m/s) times the elapsed time per tick;
* setpoint validation (names known, finite values, matching sizes) and clamping to reach;
* the watchdog (``hold``: freeze the commanded lengths where they are; ``relax``: go at the
  relax rate to each tendon's relaxed length) when no setpoint arrived for ``watchdog_timeout_s``;
* the latched emergency stop (``hold``: stop sending positions, servos keep their last pulse;
  ``detach``: also SET_PIN_MODE INPUT so the servos get no pulses and go limp) until reset;
* the board connection: open, wait for the Firmata version reply, initialise every servo
  (pin mode, pulse range, current position), re-open periodically after any serial failure.
  While disconnected the commanded lengths are frozen, so the robot resumes where it stopped.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import Enum
from typing import Protocol

import numpy as np

from .firmata import (
    FirmataError,
    FirmataEvent,
    FirmwareReport,
    StringReport,
    VersionReport,
)
from .servo_calibration import HardwareConfig, ServoCalibration

WATCHDOG_ACTIONS = ("hold", "relax")
ESTOP_ACTIONS = ("hold", "detach")

OK, WARN, ERROR = 0, 1, 2  # diagnostic levels (same values as diagnostic_msgs/DiagnosticStatus)

LogFn = Callable[[str, str], None]  # (level: "debug"|"info"|"warn"|"error", message)


class Board(Protocol):
    """What the controller needs from a board (implemented by ``firmata.FirmataBoard``)."""

    port: str
    bytes_written: int

    @property
    def is_open(self) -> bool: ...
    def open(self) -> None: ...
    def close(self) -> None: ...
    def poll(self) -> list[FirmataEvent]: ...
    def request_version(self) -> None: ...
    def configure_servo(self, pin: int, min_pulse_us: int, max_pulse_us: int) -> None: ...
    def detach_servo(self, pin: int) -> None: ...
    def write_servos_us(self, pulses: dict[int, float]) -> dict[int, int]: ...


class LinkState(Enum):
    DISCONNECTED = "disconnected"  # port closed; retrying every reconnect_period_s
    WAITING = "waiting for board"  # port open, REPORT_VERSION sent, no answer yet
    READY = "ready"  # servos initialised, positions are being sent


@dataclass(frozen=True)
class ControlSettings:
    """Run-time settings (ROS parameters of the node). Times in s, rates in Hz."""

    control_rate_hz: float = 50.0
    watchdog_timeout_s: float = 1.0
    watchdog_action: str = "hold"
    estop_action: str = "hold"
    reconnect_period_s: float = 1.0
    version_timeout_s: float = 2.0  # after this without a Firmata reply: ERROR, query again
    refresh_period_s: float = 1.0  # resend every pulse at least this often (also a link check)

    def __post_init__(self) -> None:
        for name in ("control_rate_hz", "watchdog_timeout_s", "reconnect_period_s",
                     "version_timeout_s", "refresh_period_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if self.watchdog_action not in WATCHDOG_ACTIONS:
            raise ValueError(f"watchdog_action must be one of {WATCHDOG_ACTIONS}, got {self.watchdog_action!r}")
        if self.estop_action not in ESTOP_ACTIONS:
            raise ValueError(f"estop_action must be one of {ESTOP_ACTIONS}, got {self.estop_action!r}")


@dataclass
class SetpointResult:
    """Outcome of one setpoint message."""

    accepted: bool
    reason: str = ""
    clamped: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class BridgeStatus:
    """One diagnostic status: level OK/WARN/ERROR, a message and key/value details."""

    level: int
    message: str
    values: dict[str, str]


class ServoController:
    """Setpoints in, Firmata servo pulses out — safely. Lengths m, angles rad, pulses µs."""

    def __init__(
        self,
        config: HardwareConfig,
        board: Board,
        settings: ControlSettings | None = None,
        log: LogFn | None = None,
    ) -> None:
        self.config = config
        self.board = board
        self.settings = settings or ControlSettings()
        self._log_fn = log
        self.tendons: tuple[ServoCalibration, ...] = config.tendons
        self.names: list[str] = [t.name for t in self.tendons]
        self._index = {n: i for i, n in enumerate(self.names)}
        relaxed = np.array([t.relaxed_length for t in self.tendons])
        self.lengths = relaxed.copy()  # commanded (slew-limited) lengths, m; start relaxed
        self.target = relaxed.copy()  # where the slew limiter is heading, m
        self._relaxed = relaxed
        self._rate = np.array([t.max_length_rate_m_s for t in self.tendons])
        self._relax_rate = np.array([t.relax_length_rate_m_s for t in self.tendons])
        self._use_relax_rate = False
        self.link = LinkState.DISCONNECTED
        self.estopped = False
        self.watchdog_tripped = False
        self.last_setpoint_time: float | None = None
        self.firmware: str = ""
        self._last_tick: float | None = None
        self._next_open = -math.inf
        self._opened_at = 0.0
        self._last_query = 0.0
        self._last_refresh = -math.inf
        self._sent: dict[int, int] = {}  # pin → pulse µs last written on this connection
        self._throttle: dict[str, float] = {}
        self._now = 0.0
        self.last_error = ""
        self.counters = {"setpoints": 0, "rejected": 0, "clamped": 0, "connects": 0,
                         "disconnects": 0, "watchdog_trips": 0}

    # -- logging ------------------------------------------------------------------------------
    def _log(self, level: str, msg: str, key: str | None = None, period_s: float = 0.0) -> None:
        if key is not None:
            last = self._throttle.get(key)
            if last is not None and self._now - last < period_s:
                return
            self._throttle[key] = self._now
        if self._log_fn is not None:
            self._log_fn(level, msg)

    # -- derived quantities -------------------------------------------------------------------
    def angles(self) -> np.ndarray:
        """Commanded spool angles (rad), one per tendon, from the commanded lengths."""
        return np.array([t.length_to_angle(t.clamp_length(float(length)))
                         for t, length in zip(self.tendons, self.lengths, strict=True)])

    def pulses(self) -> dict[int, int]:
        """Commanded pulse (µs) per servo pin."""
        return {t.pin: t.length_to_pulse_us(float(length)) for t, length in zip(self.tendons, self.lengths, strict=True)}

    # -- setpoints ----------------------------------------------------------------------------
    def handle_setpoint(self, names: Sequence[str], lengths: Sequence[float], now: float) -> SetpointResult:
        """Validate one TendonCommand (names + maximum lengths, m) and make it the new target."""
        self._now = now
        reason = self._validate(names, lengths)
        if reason:
            self.counters["rejected"] += 1
            self._log("warn", f"setpoint rejected: {reason}", key="reject:" + reason[:40], period_s=1.0)
            return SetpointResult(False, reason)
        if self.estopped:
            self._log("warn", "emergency stop latched: setpoint ignored (call ~/reset)",
                      key="estop-ignore", period_s=2.0)
            return SetpointResult(False, "emergency stop latched")
        clamped: list[str] = []
        for name, raw in zip(names, lengths, strict=True):
            cal = self.tendons[self._index[name]]
            value = float(raw)
            if not cal.in_reach(value):
                lo, hi = cal.length_range
                value = cal.clamp_length(value)
                clamped.append(name)
                self._log("warn", f"{name}: setpoint {float(raw):.5f} m is beyond reach "
                          f"[{lo:.5f}, {hi:.5f}] m: clamped to {value:.5f} m",
                          key="clamp:" + name, period_s=2.0)
            self.target[self._index[name]] = cal.clamp_length(value)
        self.counters["setpoints"] += 1
        self.counters["clamped"] += len(clamped)
        self.last_setpoint_time = now
        self._use_relax_rate = False
        if self.watchdog_tripped:
            self.watchdog_tripped = False
            self._log("info", "setpoints resumed: watchdog cleared")
        return SetpointResult(True, "", clamped)

    def _validate(self, names: Sequence[str], lengths: Sequence[float]) -> str:
        if len(names) == 0:
            return "empty command (no names)"
        if len(names) != len(lengths):
            return f"{len(names)} names but {len(lengths)} lengths"
        unknown = [n for n in names if n not in self._index]
        if unknown:
            return f"unknown tendon name(s) {unknown}; known: {self.names}"
        if len(set(names)) != len(names):
            return "duplicate tendon names"
        for n, v in zip(names, lengths, strict=True):
            try:
                fv = float(v)
            except (TypeError, ValueError):
                return f"{n}: length {v!r} is not a number"
            if not math.isfinite(fv):
                return f"{n}: length {fv} is not finite"
        return ""

    # -- safety services ----------------------------------------------------------------------
    def emergency_stop(self, now: float) -> tuple[bool, str]:
        """Latch the e-stop: freeze the commanded lengths and send no new position."""
        self._now = now
        if self.estopped:
            return True, "emergency stop already latched"
        self.estopped = True
        self.target = self.lengths.copy()
        detail = "servos hold their last pulse"
        if self.settings.estop_action == "detach":
            detail = "servos detached (no pulses)"
            if self.link is LinkState.READY:
                try:
                    for t in self.tendons:
                        self.board.detach_servo(t.pin)
                    self._sent.clear()
                except FirmataError as exc:
                    self._disconnect(now, exc)
        self._log("error", f"EMERGENCY STOP latched: {detail}; call ~/reset to resume")
        return True, f"emergency stop latched: {detail}"

    def reset(self, now: float) -> tuple[bool, str]:
        """Release the e-stop; hold the current lengths until a new setpoint arrives."""
        self._now = now
        if not self.estopped:
            return True, "emergency stop was not latched"
        self.estopped = False
        self.target = self.lengths.copy()
        self.last_setpoint_time = None
        self.watchdog_tripped = False
        self._use_relax_rate = False
        if self.settings.estop_action == "detach" and self.link is LinkState.READY:
            self._initialise_servos(now)
        self._log("info", "emergency stop reset: holding the current position until a new setpoint")
        return True, "emergency stop reset; holding position until a new setpoint arrives"

    # -- control loop -------------------------------------------------------------------------
    def tick(self, now: float) -> None:
        """One control step at time ``now`` (s, monotonic)."""
        self._now = now
        period = 1.0 / self.settings.control_rate_hz
        dt = 0.0 if self._last_tick is None else min(max(now - self._last_tick, 0.0), 2.5 * period)
        self._last_tick = now
        self._service_link(now)
        self._check_watchdog(now)
        if self.link is LinkState.READY and not self.estopped:
            rate = self._relax_rate if self._use_relax_rate else self._rate
            step = rate * dt
            self.lengths = self.lengths + np.clip(self.target - self.lengths, -step, step)
            self._send_positions(now)

    def _check_watchdog(self, now: float) -> None:
        if self.estopped or self.last_setpoint_time is None or self.watchdog_tripped:
            return
        age = now - self.last_setpoint_time
        if age <= self.settings.watchdog_timeout_s:
            return
        self.watchdog_tripped = True
        self.counters["watchdog_trips"] += 1
        if self.settings.watchdog_action == "relax":
            self.target = self._relaxed.copy()
            self._use_relax_rate = True
            what = "relaxing slowly to the relaxed lengths"
        else:
            self.target = self.lengths.copy()
            what = "holding the current position"
        self._log("warn", f"watchdog: no setpoint for {age:.2f} s (> {self.settings.watchdog_timeout_s} s): {what}")

    def _send_positions(self, now: float) -> None:
        pulses = self.pulses()
        if now - self._last_refresh >= self.settings.refresh_period_s:
            changed = pulses
            self._last_refresh = now
        else:
            changed = {p: v for p, v in pulses.items() if self._sent.get(p) != v}
        if not changed:
            return
        try:
            self._sent.update(self.board.write_servos_us(dict(changed)))
        except FirmataError as exc:
            self._disconnect(now, exc)

    # -- connection -----------------------------------------------------------------------------
    def _service_link(self, now: float) -> None:
        if self.link is LinkState.DISCONNECTED:
            if now >= self._next_open:
                self._try_open(now)
            return
        try:
            events = self.board.poll()
        except FirmataError as exc:
            self._disconnect(now, exc)
            return
        for event in events:
            self._on_event(event, now)
        if self.link is LinkState.WAITING and now - self._last_query >= self.settings.version_timeout_s:
            self._log("error", f"no Firmata reply from {self.board.port} after "
                      f"{now - self._opened_at:.1f} s: is StandardFirmata loaded? querying again",
                      key="no-reply", period_s=10.0)
            try:
                self.board.request_version()
                self._last_query = now
            except FirmataError as exc:
                self._disconnect(now, exc)

    def _try_open(self, now: float) -> None:
        try:
            self.board.open()
            self.board.request_version()
        except FirmataError as exc:
            self.board.close()
            self._next_open = now + self.settings.reconnect_period_s
            self.last_error = str(exc)
            self._log("warn", f"board not available ({exc}); retrying every "
                      f"{self.settings.reconnect_period_s} s", key="open-fail", period_s=10.0)
            return
        self.link = LinkState.WAITING
        self._opened_at = self._last_query = now
        self._log("info", f"opened {self.board.port}; waiting for the Firmata version reply")

    def _on_event(self, event: FirmataEvent, now: float) -> None:
        if isinstance(event, VersionReport):
            if self.link is LinkState.WAITING:
                self._log("info", f"board on {self.board.port} speaks Firmata {event.major}.{event.minor}")
                self.counters["connects"] += 1
                self._initialise_servos(now)
            elif self.link is LinkState.READY:
                # StandardFirmata announces its version when it boots: the board restarted
                self._log("warn", "unsolicited Firmata version report: board restarted, re-initialising")
                self._initialise_servos(now)
        elif isinstance(event, FirmwareReport):
            self.firmware = f"{event.name} {event.major}.{event.minor}"
        elif isinstance(event, StringReport):
            self._log("warn", f"board says: {event.text}", key="board:" + event.text, period_s=5.0)

    def _initialise_servos(self, now: float) -> None:
        """Per servo: SET_PIN_MODE servo + SERVO_CONFIG range + current position (or detach)."""
        self._sent.clear()
        try:
            if self.estopped and self.settings.estop_action == "detach":
                for t in self.tendons:
                    self.board.detach_servo(t.pin)
            else:
                pulses = self.pulses()
                for t in self.tendons:
                    self.board.configure_servo(t.pin, t.pulse_min_us, t.pulse_max_us)
                    self._sent.update(self.board.write_servos_us({t.pin: pulses[t.pin]}))
        except FirmataError as exc:
            self._disconnect(now, exc)
            return
        self._last_refresh = now
        if self.link is not LinkState.READY:
            self._log("info", f"board ready on {self.board.port}: {len(self.tendons)} servos initialised")
        self.link = LinkState.READY
        self.last_error = ""

    def _disconnect(self, now: float, exc: Exception) -> None:
        was = self.link
        self.board.close()
        self.link = LinkState.DISCONNECTED
        self._sent.clear()
        self._next_open = now + self.settings.reconnect_period_s
        self.last_error = str(exc)
        if was is not LinkState.DISCONNECTED:
            self.counters["disconnects"] += 1
            self._log("error", f"serial link lost ({exc}); holding state, retrying every "
                      f"{self.settings.reconnect_period_s} s")

    def shutdown(self) -> None:
        """Close the port; the board keeps its last pulses (servos hold position)."""
        self.board.close()
        self.link = LinkState.DISCONNECTED

    # -- diagnostics ----------------------------------------------------------------------------
    def status(self, now: float) -> BridgeStatus:
        """Board/bridge health: ERROR while disconnected, OK when connected and following."""
        age = None if self.last_setpoint_time is None else now - self.last_setpoint_time
        values = {
            "port": self.board.port,
            "link": self.link.value,
            "firmware": self.firmware or "unknown",
            "emergency_stop": "latched" if self.estopped else "released",
            "estop_action": self.settings.estop_action,
            "watchdog": ("tripped: " + self.settings.watchdog_action) if self.watchdog_tripped else "ok",
            "last_setpoint_age_s": "never" if age is None else f"{age:.3f}",
            "last_error": self.last_error or "none",
            "bytes_written": str(self.board.bytes_written),
        }
        values.update({k: str(v) for k, v in self.counters.items()})
        if self.link is LinkState.DISCONNECTED:
            return BridgeStatus(ERROR, f"disconnected from {self.board.port}: {self.last_error or 'not opened yet'}", values)
        if self.link is LinkState.WAITING:
            waited = now - self._opened_at
            if waited > self.settings.version_timeout_s:
                return BridgeStatus(ERROR, f"no Firmata reply from {self.board.port} for {waited:.1f} s", values)
            return BridgeStatus(WARN, f"waiting for the board on {self.board.port}", values)
        if self.estopped:
            return BridgeStatus(WARN, "emergency stop latched", values)
        if self.watchdog_tripped:
            return BridgeStatus(WARN, f"watchdog: no setpoints ({self.settings.watchdog_action})", values)
        return BridgeStatus(OK, f"connected to {self.board.port}", values)
