"""Per-tendon servo calibration: load and validate ``config/hardware.yaml`` (no rclpy).

Model (SI units; pulses in µs):

* spool angle from tendon length: ``angle = direction * (length - length_at_zero_m) / r``,
  with ``r = spool_diameter_m / 2`` — ``direction = +1`` when a positive spool angle pays the
  tendon out (longer), ``-1`` when it winds it in (shorter);
* pulse from angle: linear between the calibrated points ``(angle_min_rad, pulse_min_us)`` and
  ``(angle_max_rad, pulse_max_us)``; these two angles are also the spool's travel limits, so the
  reachable tendon lengths are ``length(angle_min_rad) .. length(angle_max_rad)`` (sorted).

A length outside that range is clamped to it (the caller warns); a pulse is always rounded to
whole µs and clamped to ``[pulse_min_us, pulse_max_us]``.

Command line (no ROS needed), used by the calibration procedure in ``docs/hardware.md``::

    python -m trussbot_ros.servo_calibration check [FILE]         # validate, print reach per tendon
    python -m trussbot_ros.servo_calibration jog --pin 2 [--port /dev/ttyACM0] [--min 1000 --max 2000]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

#: Below 544 µs the Arduino/Teensyduino ``Servo::write`` reads the value as *degrees*.
SERVO_LIB_MIN_PULSE_US = 544
#: No standard RC servo is driven past this; larger values are rejected as a likely typo.
SERVO_MAX_PULSE_US = 2500
#: Largest |angle| accepted for a spool on a standard (non-continuous) servo, rad.
MAX_ABS_ANGLE_RAD = math.pi
DEFAULT_SPOOL_DIAMETER_M = 0.0063  # paper, Section IV: 6.3 mm spools
LENGTH_TOLERANCE_M = 1e-9

_TENDON_KEYS = {
    "name", "pin", "spool_diameter_m", "length_at_zero_m", "direction", "pulse_min_us",
    "pulse_max_us", "angle_min_rad", "angle_max_rad", "relaxed_length_m",
    "max_length_rate_m_s", "max_angle_rate_rad_s", "relax_length_rate_m_s",
}
_DEFAULTABLE_KEYS = _TENDON_KEYS - {"name", "pin", "length_at_zero_m", "relaxed_length_m"}
_TOP_KEYS = {"version", "board", "defaults", "tendons"}
_BUILTIN_DEFAULTS: dict[str, Any] = {"spool_diameter_m": DEFAULT_SPOOL_DIAMETER_M}


class CalibrationError(ValueError):
    """Invalid calibration file: names the file, the field and what is allowed."""

    def __init__(self, path: str | Path | None, fieldname: str, message: str) -> None:
        self.path = str(path) if path is not None else "<calibration>"
        self.field = fieldname
        super().__init__(f"{self.path}: {fieldname}: {message}")


@dataclass(frozen=True)
class ServoCalibration:
    """One tendon's spool + servo. Lengths m, angles rad, pulses µs, rates per second."""

    name: str
    pin: int
    length_at_zero_m: float
    direction: int
    pulse_min_us: int
    pulse_max_us: int
    angle_min_rad: float
    angle_max_rad: float
    max_length_rate_m_s: float
    relax_length_rate_m_s: float
    spool_diameter_m: float = DEFAULT_SPOOL_DIAMETER_M
    relaxed_length_m: float | None = None  # None: the longest reachable length

    @property
    def spool_radius_m(self) -> float:
        return 0.5 * self.spool_diameter_m

    @property
    def length_range(self) -> tuple[float, float]:
        """Reachable tendon lengths (min, max), m."""
        a = self.angle_to_length(self.angle_min_rad)
        b = self.angle_to_length(self.angle_max_rad)
        return (min(a, b), max(a, b))

    @property
    def relaxed_length(self) -> float:
        """Length the watchdog's ``relax`` action goes to (and the start-up pose), m."""
        return self.length_range[1] if self.relaxed_length_m is None else self.relaxed_length_m

    @property
    def max_angle_rate_rad_s(self) -> float:
        return self.max_length_rate_m_s / self.spool_radius_m

    def length_to_angle(self, length_m: float) -> float:
        """Spool angle (rad) for a tendon length (m); not clamped."""
        return self.direction * (length_m - self.length_at_zero_m) / self.spool_radius_m

    def angle_to_length(self, angle_rad: float) -> float:
        """Tendon length (m) at a spool angle (rad)."""
        return self.length_at_zero_m + self.direction * angle_rad * self.spool_radius_m

    def in_reach(self, length_m: float) -> bool:
        lo, hi = self.length_range
        return lo - LENGTH_TOLERANCE_M <= length_m <= hi + LENGTH_TOLERANCE_M

    def clamp_length(self, length_m: float) -> float:
        """Nearest reachable length, m (raises ValueError for a non-finite value)."""
        if not math.isfinite(length_m):
            raise ValueError(f"{self.name}: length is not finite: {length_m!r}")
        lo, hi = self.length_range
        return min(max(length_m, lo), hi)

    def angle_to_pulse_us(self, angle_rad: float) -> float:
        """Linear calibration, angle clamped to [angle_min_rad, angle_max_rad]; µs (float)."""
        a = min(max(angle_rad, self.angle_min_rad), self.angle_max_rad)
        frac = (a - self.angle_min_rad) / (self.angle_max_rad - self.angle_min_rad)
        return self.pulse_min_us + frac * (self.pulse_max_us - self.pulse_min_us)

    def clamp_pulse_us(self, pulse_us: float) -> int:
        """Whole µs within [pulse_min_us, pulse_max_us]."""
        if not math.isfinite(pulse_us):
            raise ValueError(f"{self.name}: pulse is not finite: {pulse_us!r}")
        return int(min(max(round(pulse_us), self.pulse_min_us), self.pulse_max_us))

    def length_to_pulse_us(self, length_m: float) -> int:
        """Tendon length (m) → pulse (µs), clamped at every stage."""
        return self.clamp_pulse_us(self.angle_to_pulse_us(self.length_to_angle(self.clamp_length(length_m))))


@dataclass(frozen=True)
class HardwareConfig:
    """All tendons of one robot, in file order."""

    tendons: tuple[ServoCalibration, ...]
    path: str | None = None
    board: Mapping[str, Any] = field(default_factory=dict)

    @property
    def names(self) -> list[str]:
        return [t.name for t in self.tendons]

    def by_name(self) -> dict[str, ServoCalibration]:
        return {t.name: t for t in self.tendons}


# -- validation helpers ---------------------------------------------------------------------

def _number(path: Any, fieldname: str, value: Any, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise CalibrationError(path, fieldname, f"must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise CalibrationError(path, fieldname, f"must be > 0, got {value!r}")
    return float(value)


def _integer(path: Any, fieldname: str, value: Any, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise CalibrationError(path, fieldname, f"must be an integer in {lo}..{hi}, got {value!r}")
    return value


def _tendon(path: Any, index: int, entry: Mapping[str, Any]) -> ServoCalibration:
    where = f"tendons[{index}]"
    unknown = set(entry) - _TENDON_KEYS
    if unknown:
        raise CalibrationError(path, f"{where}.{min(unknown)}",
                               f"unknown key; allowed: {', '.join(sorted(_TENDON_KEYS))}")
    for key in ("name", "pin", "length_at_zero_m", "direction", "pulse_min_us", "pulse_max_us",
                "angle_min_rad", "angle_max_rad"):
        if key not in entry:
            raise CalibrationError(path, f"{where}.{key}", "missing (set it here or in defaults)")
    name = entry["name"]
    if not isinstance(name, str) or not name.strip() or name != name.strip():
        raise CalibrationError(path, f"{where}.name", f"must be a non-empty string, got {name!r}")
    where = f"tendons[{index}] ({name})"
    pin = _integer(path, f"{where}.pin", entry["pin"], 0, 127)
    diameter = _number(path, f"{where}.spool_diameter_m", entry["spool_diameter_m"], positive=True)
    if diameter > 0.1:
        raise CalibrationError(path, f"{where}.spool_diameter_m",
                               f"{diameter} m is over 10 cm — metres expected (6.3 mm = 0.0063)")
    l0 = _number(path, f"{where}.length_at_zero_m", entry["length_at_zero_m"], positive=True)
    direction = entry["direction"]
    if direction not in (1, -1) or isinstance(direction, bool):
        raise CalibrationError(path, f"{where}.direction", f"must be +1 or -1, got {direction!r}")
    pmin = _integer(path, f"{where}.pulse_min_us", entry["pulse_min_us"],
                    SERVO_LIB_MIN_PULSE_US, SERVO_MAX_PULSE_US)
    pmax = _integer(path, f"{where}.pulse_max_us", entry["pulse_max_us"],
                    SERVO_LIB_MIN_PULSE_US, SERVO_MAX_PULSE_US)
    if pmin >= pmax:
        raise CalibrationError(path, f"{where}.pulse_max_us", f"must be > pulse_min_us ({pmin})")
    amin = _number(path, f"{where}.angle_min_rad", entry["angle_min_rad"])
    amax = _number(path, f"{where}.angle_max_rad", entry["angle_max_rad"])
    for key, a in (("angle_min_rad", amin), ("angle_max_rad", amax)):
        if abs(a) > MAX_ABS_ANGLE_RAD:
            raise CalibrationError(path, f"{where}.{key}", f"|angle| must be <= pi rad, got {a}")
    if amin >= amax:
        raise CalibrationError(path, f"{where}.angle_max_rad", f"must be > angle_min_rad ({amin})")
    has_len_rate = "max_length_rate_m_s" in entry
    has_ang_rate = "max_angle_rate_rad_s" in entry
    if has_len_rate == has_ang_rate:
        raise CalibrationError(path, f"{where}.max_length_rate_m_s",
                               "give exactly one of max_length_rate_m_s / max_angle_rate_rad_s")
    if has_len_rate:
        rate = _number(path, f"{where}.max_length_rate_m_s", entry["max_length_rate_m_s"], positive=True)
    else:
        rate = 0.5 * diameter * _number(path, f"{where}.max_angle_rate_rad_s",
                                        entry["max_angle_rate_rad_s"], positive=True)
    relax_rate = _number(path, f"{where}.relax_length_rate_m_s",
                         entry.get("relax_length_rate_m_s", rate), positive=True)
    relax_rate = min(relax_rate, rate)
    relaxed = entry.get("relaxed_length_m")
    cal = ServoCalibration(
        name=name, pin=pin, spool_diameter_m=diameter, length_at_zero_m=l0, direction=int(direction),
        pulse_min_us=pmin, pulse_max_us=pmax, angle_min_rad=amin, angle_max_rad=amax,
        max_length_rate_m_s=rate, relax_length_rate_m_s=relax_rate,
    )
    if relaxed is not None:
        relaxed = _number(path, f"{where}.relaxed_length_m", relaxed, positive=True)
        if not cal.in_reach(relaxed):
            lo, hi = cal.length_range
            raise CalibrationError(path, f"{where}.relaxed_length_m",
                                   f"{relaxed} m is outside the reachable range [{lo:.6f}, {hi:.6f}] m")
        cal = replace(cal, relaxed_length_m=cal.clamp_length(relaxed))
    return cal


def parse_hardware_config(data: Any, path: str | Path | None = None) -> HardwareConfig:
    """Validate an already-loaded YAML document (see ``config/hardware.yaml``)."""
    if not isinstance(data, Mapping):
        raise CalibrationError(path, "<root>", "must be a mapping with a 'tendons' list")
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise CalibrationError(path, min(unknown), f"unknown key; allowed: {', '.join(sorted(_TOP_KEYS))}")
    if data.get("version", 1) != 1:
        raise CalibrationError(path, "version", f"only version 1 is supported, got {data['version']!r}")
    defaults = data.get("defaults") or {}
    if not isinstance(defaults, Mapping):
        raise CalibrationError(path, "defaults", "must be a mapping")
    bad = set(defaults) - _DEFAULTABLE_KEYS
    if bad:
        raise CalibrationError(path, f"defaults.{min(bad)}",
                               f"not allowed in defaults; allowed: {', '.join(sorted(_DEFAULTABLE_KEYS))}")
    board = data.get("board") or {}
    if not isinstance(board, Mapping):
        raise CalibrationError(path, "board", "must be a mapping")
    entries = data.get("tendons")
    if not isinstance(entries, list) or not entries:
        raise CalibrationError(path, "tendons", "must be a non-empty list")
    tendons: list[ServoCalibration] = []
    for i, entry in enumerate(entries):
        if not isinstance(entry, Mapping):
            raise CalibrationError(path, f"tendons[{i}]", "must be a mapping")
        merged = {**_BUILTIN_DEFAULTS, **defaults, **entry}
        if "max_length_rate_m_s" in entry or "max_angle_rate_rad_s" in entry:
            # a per-tendon rate replaces the default rate of the other kind
            for key in ("max_length_rate_m_s", "max_angle_rate_rad_s"):
                if key not in entry:
                    merged.pop(key, None)
        tendons.append(_tendon(path, i, merged))
    _check_unique(path, "name", [t.name for t in tendons])
    _check_unique(path, "pin", [t.pin for t in tendons])
    return HardwareConfig(tendons=tuple(tendons), path=str(path) if path else None, board=dict(board))


def _check_unique(path: Any, key: str, values: Iterable[Any]) -> None:
    seen: set[Any] = set()
    for i, v in enumerate(values):
        if v in seen:
            raise CalibrationError(path, f"tendons[{i}].{key}", f"duplicate {key} {v!r}")
        seen.add(v)


def load_hardware_config(path: str | Path) -> HardwareConfig:
    """Read and validate a calibration YAML file; raises :class:`CalibrationError`."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise CalibrationError(p, "<file>", f"cannot read: {exc.strerror or exc}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise CalibrationError(p, "<yaml>", f"not valid YAML: {exc}") from exc
    return parse_hardware_config(data, p)


def default_config_path() -> Path:
    """``share/trussbot_ros/config/hardware.yaml`` of the installed package, else the repo's."""
    try:
        from ament_index_python.packages import get_package_share_directory

        share = Path(get_package_share_directory("trussbot_ros"))
        candidate = share / "config" / "hardware.yaml"
        if candidate.is_file():
            return candidate
    except (ImportError, LookupError, OSError, ValueError):
        pass  # not installed through ament (PackageNotFoundError is a KeyError), or no index
    return Path(__file__).resolve().parent.parent / "config" / "hardware.yaml"


# -- command line: check a file, jog one servo ----------------------------------------------

def describe(config: HardwareConfig) -> str:
    """A table of every tendon: pin, pulses, reach and the pulse at each end of it."""
    rows = [f"{config.path or '<calibration>'}: {len(config.tendons)} tendons (lengths m, pulses µs)",
            (f"{'name':<12}{'pin':>4}{'dir':>4}  {'pulse range':<11}  {'reach (min..max)':<19}"
             f"{'at l0':>6}{'relaxed':>9}{'max rate':>10}")]
    for t in config.tendons:
        lo, hi = t.length_range
        rows.append(
            f"{t.name:<12}{t.pin:>4}{t.direction:>+4}  {t.pulse_min_us:>4}..{t.pulse_max_us:<5}  "
            f"{lo:.5f}..{hi:.5f}  {t.length_to_pulse_us(t.length_at_zero_m):>5}"
            f"{t.relaxed_length:>9.5f}{t.max_length_rate_m_s:>8.4f}/s")
    return "\n".join(rows)


def jog(
    port: str,
    pin: int,
    *,
    baud: int = 57600,
    pulse_min_us: int = 1000,
    pulse_max_us: int = 2000,
    start_us: int = 1500,
    lines: Iterable[str] | None = None,
    out: Callable[[str], None] = print,
    board_timeout_s: float = 3.0,
) -> int:
    """Drive one servo by hand to find its pulse range, angles and zero length.

    Reads commands (``1500`` absolute µs, ``+10`` / ``-10`` relative, ``d`` detach, ``q`` quit)
    from ``lines`` (default: the terminal); every pulse is clamped to [pulse_min_us, pulse_max_us].
    """
    from .firmata import FirmataBoard, FirmataError, VersionReport

    for key, v in (("--min", pulse_min_us), ("--max", pulse_max_us)):
        if not SERVO_LIB_MIN_PULSE_US <= v <= SERVO_MAX_PULSE_US:
            out(f"{key} {v} µs is outside {SERVO_LIB_MIN_PULSE_US}..{SERVO_MAX_PULSE_US}")
            return 2
    if pulse_min_us >= pulse_max_us:
        out("--min must be below --max")
        return 2
    board = FirmataBoard(port, baud)
    try:
        board.open()
        board.request_version()
        deadline = time.monotonic() + board_timeout_s
        version = None
        while version is None and time.monotonic() < deadline:
            version = next((e for e in board.poll() if isinstance(e, VersionReport)), None)
            time.sleep(0.01)
        if version is None:
            out(f"no Firmata answer on {port} within {board_timeout_s} s: is StandardFirmata loaded?")
            return 1
        out(f"{port}: Firmata {version.major}.{version.minor}; pin {pin}, pulses held to "
            f"{pulse_min_us}..{pulse_max_us} µs. Commands: <µs>, +N, -N, d (detach), q (quit)")
        board.configure_servo(pin, pulse_min_us, pulse_max_us)
        pulse = board.write_servo_us(pin, start_us)
        source: Iterator[str] = iter(lines) if lines is not None else _prompt(lambda: f"pin {pin} @ {pulse} µs> ")
        for raw in source:
            cmd = raw.strip().lower()
            if not cmd:
                continue
            if cmd in ("q", "quit", "exit"):
                break
            if cmd in ("d", "detach"):
                board.detach_servo(pin)
                out(f"pin {pin} detached (no pulses); enter a pulse to re-attach")
                continue
            try:
                wanted = pulse + int(cmd) if cmd[0] in "+-" else int(cmd)
            except ValueError:
                out(f"not understood: {raw.strip()!r}")
                continue
            if board.servo_range(pin) is None:
                board.configure_servo(pin, pulse_min_us, pulse_max_us)
            pulse = board.write_servo_us(pin, wanted)
            note = "" if pulse == wanted else f" (clamped from {wanted})"
            out(f"pin {pin} <- {pulse} µs{note}")
        board.detach_servo(pin)
        out(f"pin {pin} detached; last pulse {pulse} µs")
        return 0
    except FirmataError as exc:
        out(f"serial error: {exc}")
        return 1
    finally:
        board.close()


def _prompt(prompt: Callable[[], str]) -> Iterator[str]:
    while True:
        try:
            yield input(prompt())
        except EOFError:
            return


def main(argv: list[str] | None = None) -> int:
    """``python -m trussbot_ros.servo_calibration {check,jog} ...``"""
    parser = argparse.ArgumentParser(prog="python -m trussbot_ros.servo_calibration",
                                     description="Check config/hardware.yaml or jog one servo.")
    sub = parser.add_subparsers(dest="command", required=True)
    p_check = sub.add_parser("check", help="validate a calibration file and print each tendon's reach")
    p_check.add_argument("file", nargs="?", default=None, help="default: the installed hardware.yaml")
    p_jog = sub.add_parser("jog", help="move one servo by hand (StandardFirmata board)")
    p_jog.add_argument("--port", default="/dev/ttyACM0")
    p_jog.add_argument("--baud", type=int, default=57600)
    p_jog.add_argument("--pin", type=int, required=True)
    p_jog.add_argument("--min", type=int, default=1000, dest="pulse_min", help="lowest pulse, µs")
    p_jog.add_argument("--max", type=int, default=2000, dest="pulse_max", help="highest pulse, µs")
    p_jog.add_argument("--start", type=int, default=1500, help="first pulse, µs")
    args = parser.parse_args(argv)
    if args.command == "check":
        try:
            config = load_hardware_config(args.file or default_config_path())
        except CalibrationError as exc:
            print(f"invalid: {exc}", file=sys.stderr)
            return 1
        print(describe(config))
        return 0
    return jog(args.port, args.pin, baud=args.baud, pulse_min_us=args.pulse_min,
               pulse_max_us=args.pulse_max, start_us=args.start)


if __name__ == "__main__":
    sys.exit(main())
