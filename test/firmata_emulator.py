"""An emulated StandardFirmata servo board on a pseudo-terminal, for tests.

The board is exposed at a symlink path the test chooses (like ``/dev/ttyACM0``), pointing at the
slave side of an ``os.openpty()`` pair; a thread reads the master side and parses Firmata byte by
byte, independently of ``trussbot_ros.firmata``. It records pin modes, servo configurations,
every servo write and any protocol violation, and answers REPORT_VERSION / REPORT_FIRMWARE.

:meth:`unplug` closes the pty and removes the symlink (the port path vanishes, the host's open
descriptor fails); :meth:`replug` creates a new pty at the same path, by default as a freshly
booted board (empty state, announcing its version unprompted as StandardFirmata does at boot).
Servo semantics follow the Arduino/Teensyduino ``Servo`` library: a value below 544 is taken as
degrees, anything else as µs clamped to the configured range.
"""

from __future__ import annotations

import contextlib
import os
import select
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Self

START_SYSEX, END_SYSEX = 0xF0, 0xF7
SERVO_LIB_MIN_PULSE = 544
DEFAULT_SERVO_RANGE = (544, 2400)
PIN_MODE_SERVO = 4


@dataclass
class BoardState:
    """What the emulated board currently holds (all pulses in µs)."""

    pin_modes: dict[int, int] = field(default_factory=dict)
    servo_configs: dict[int, tuple[int, int]] = field(default_factory=dict)
    attached: set[int] = field(default_factory=set)
    positions: dict[int, int] = field(default_factory=dict)  # raw value last written per pin
    pulses: dict[int, int] = field(default_factory=dict)  # effective pulse per pin (µs)


class FirmataEmulator:
    """A fake Teensy running StandardFirmata behind a pty symlink."""

    def __init__(
        self,
        link_path: str | Path,
        *,
        version: tuple[int, int] = (2, 5),
        firmware: str = "StandardFirmata.ino",
        answer_queries: bool = True,
        total_pins: int = 34,
    ) -> None:
        self.link_path = Path(link_path)
        self.version = version
        self.firmware = firmware
        self.answer_queries = answer_queries
        self.total_pins = total_pins
        self._lock = threading.Lock()
        self._master: int | None = None
        self._slave: int | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.state = BoardState()
        self.messages: list[tuple] = []  # parsed host → board messages, in order
        self.raw = bytearray()  # every byte received from the host (since clear_log)
        self.bytes_received = 0  # total, never cleared
        self.errors: list[str] = []  # protocol violations / unsafe commands seen
        self.plug_count = 0
        self._reset_parser()

    # -- lifecycle --------------------------------------------------------------------------
    def start(self) -> Self:
        self._plug(announce=False)
        return self

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _plug(self, announce: bool) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        tty.setraw(master)
        self._master, self._slave = master, slave
        if self.link_path.is_symlink() or self.link_path.exists():
            self.link_path.unlink()
        self.link_path.symlink_to(os.ttyname(slave))
        self._reset_parser()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="firmata-emulator", daemon=True)
        self._thread.start()
        self.plug_count += 1
        if announce:  # StandardFirmata prints its version when it boots
            self.send(bytes((0xF9, *self.version)))

    def unplug(self) -> None:
        """Pull the cable: stop, close both pty ends, remove the port path."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        for fd in (self._master, self._slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = None
        if self.link_path.is_symlink():
            self.link_path.unlink()

    def replug(self, reboot: bool = True) -> None:
        """Put the cable back at the same path; ``reboot`` clears the board (USB-powered)."""
        if self._master is not None:
            self.unplug()
        if reboot:
            with self._lock:
                self.state = BoardState()
        self._plug(announce=reboot)

    def stop(self) -> None:
        self.unplug()

    @property
    def plugged(self) -> bool:
        return self._master is not None

    # -- host I/O ---------------------------------------------------------------------------
    def send(self, data: bytes) -> None:
        """Bytes from the board to the host."""
        if self._master is not None:
            os.write(self._master, data)

    def _run(self) -> None:
        master = self._master
        assert master is not None
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([master], [], [], 0.02)
            except (OSError, ValueError):
                return
            if not ready:
                continue
            try:
                data = os.read(master, 4096)
            except OSError:
                time.sleep(0.01)
                continue
            if data:
                with self._lock:
                    self.raw.extend(data)
                    self.bytes_received += len(data)
                    for byte in data:
                        self._feed(byte)

    # -- byte-by-byte parser ----------------------------------------------------------------
    def _reset_parser(self) -> None:
        self._cmd: int | None = None
        self._chan = 0
        self._need = 0
        self._args: list[int] = []
        self._sysex: list[int] | None = None

    def _error(self, text: str) -> None:
        self.errors.append(text)

    def _feed(self, byte: int) -> None:
        if self._sysex is not None:
            if byte == END_SYSEX:
                data, self._sysex = self._sysex, None
                self._on_sysex(data)
            elif byte & 0x80:
                self._error(f"status byte 0x{byte:02X} inside sysex {bytes(self._sysex).hex(' ')}")
                self._sysex = None
                self._feed(byte)
            else:
                self._sysex.append(byte)
            return
        if byte & 0x80:
            if self._cmd is not None and self._args:
                self._error(f"incomplete message 0x{self._cmd:02X} {self._args}")
            self._cmd, self._args = None, []
            if byte == START_SYSEX:
                self._sysex = []
            elif byte == 0xF9:
                self.messages.append(("report_version",))
                if self.answer_queries:
                    self.send(bytes((0xF9, *self.version)))
            elif byte == 0xFF:
                self.messages.append(("system_reset",))
                self.state = BoardState()
            elif byte == 0xF4:
                self._cmd, self._need = 0xF4, 2
            elif 0xE0 <= byte <= 0xEF:
                self._cmd, self._chan, self._need = 0xE0, byte & 0x0F, 2
            elif 0x90 <= byte <= 0x9F or byte == 0xF5:
                self._cmd, self._chan, self._need = byte & 0xF0 if byte < 0xF0 else byte, byte & 0x0F, 2
            elif 0xC0 <= byte <= 0xDF:
                self._cmd, self._chan, self._need = byte & 0xF0, byte & 0x0F, 1
            else:
                self._error(f"unknown command byte 0x{byte:02X}")
            return
        if self._cmd is None:
            self._error(f"stray data byte 0x{byte:02X}")
            return
        self._args.append(byte)
        if len(self._args) < self._need:
            return
        cmd, args = self._cmd, self._args
        self._args = []
        if cmd == 0xF4:
            self._cmd = None
            self._on_set_pin_mode(args[0], args[1])
        elif cmd == 0xE0:
            self._on_analog(self._chan, args[0] | (args[1] << 7), "analog")
        else:
            self.messages.append(("other", cmd, self._chan, *args))

    def _on_sysex(self, data: list[int]) -> None:
        if not data:
            self._error("empty sysex")
            return
        cmd, args = data[0], data[1:]
        if cmd == 0x79:
            self.messages.append(("report_firmware",))
            if self.answer_queries:
                name = b"".join(bytes((ord(c) & 0x7F, ord(c) >> 7)) for c in self.firmware)
                self.send(bytes((START_SYSEX, 0x79, *self.version)) + name + bytes((END_SYSEX,)))
        elif cmd == 0x70:
            if len(args) < 5:
                self._error(f"short SERVO_CONFIG {args}")
                return
            pin, lo, hi = args[0], args[1] | (args[2] << 7), args[3] | (args[4] << 7)
            self.messages.append(("servo_config", pin, lo, hi))
            if lo >= hi:
                self._error(f"SERVO_CONFIG pin {pin}: min {lo} >= max {hi}")
            self.state.servo_configs[pin] = (lo, hi)
            self.state.attached.add(pin)
            self.state.pin_modes[pin] = PIN_MODE_SERVO
        elif cmd == 0x6F:
            if len(args) < 2:
                self._error(f"short EXTENDED_ANALOG {args}")
                return
            value = 0
            for i, b in enumerate(args[1:]):
                value |= b << (7 * i)
            self._on_analog(args[0], value, "extended_analog")
        else:
            self.messages.append(("sysex", cmd, *args))

    def _on_set_pin_mode(self, pin: int, mode: int) -> None:
        self.messages.append(("set_pin_mode", pin, mode))
        if pin >= self.total_pins:
            self._error(f"SET_PIN_MODE on pin {pin} >= {self.total_pins}")
        if mode == PIN_MODE_SERVO:
            if pin not in self.state.attached:
                self.state.attached.add(pin)
                self.state.servo_configs.setdefault(pin, DEFAULT_SERVO_RANGE)
        else:
            self.state.attached.discard(pin)
            self.state.pulses.pop(pin, None)
        self.state.pin_modes[pin] = mode

    def _on_analog(self, pin: int, value: int, kind: str) -> None:
        self.messages.append((kind, pin, value))
        if self.state.pin_modes.get(pin) != PIN_MODE_SERVO or pin not in self.state.attached:
            self._error(f"{kind} to pin {pin} which is not an attached servo")
            return
        lo, hi = self.state.servo_configs.get(pin, DEFAULT_SERVO_RANGE)
        self.state.positions[pin] = value
        if value < SERVO_LIB_MIN_PULSE:
            self._error(f"pin {pin}: value {value} < 544 would be read as degrees")
            pulse = lo + (hi - lo) * min(value, 180) // 180
        else:
            if not lo <= value <= hi:
                self._error(f"pin {pin}: pulse {value} µs outside configured [{lo}, {hi}]")
            pulse = min(max(value, lo), hi)
        self.state.pulses[pin] = pulse

    # -- test helpers -----------------------------------------------------------------------
    def snapshot(self) -> tuple[BoardState, list[tuple], bytes, list[str]]:
        """Copies of (state, messages, raw bytes, errors), taken under the lock."""
        with self._lock:
            s = self.state
            state = BoardState(dict(s.pin_modes), dict(s.servo_configs), set(s.attached),
                               dict(s.positions), dict(s.pulses))
            return state, list(self.messages), bytes(self.raw), list(self.errors)

    def clear_log(self) -> None:
        """Forget recorded messages and raw bytes (board state is kept)."""
        with self._lock:
            self.messages.clear()
            self.raw.clear()

    def wait_for(self, predicate: Callable[[FirmataEmulator], bool], timeout: float = 2.0) -> bool:
        """Poll ``predicate(self)`` (under the lock) until true or ``timeout`` seconds pass."""
        deadline = time.monotonic() + timeout
        while True:
            with self._lock:
                if predicate(self):
                    return True
            if time.monotonic() > deadline:
                return False
            time.sleep(0.002)
