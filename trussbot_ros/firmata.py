"""Minimal Firmata client for a servo board (StandardFirmata) over pyserial — no rclpy.

Only the handful of messages the hardware bridge needs are implemented; the exact bytes are
documented with worked examples in ``docs/firmata-protocol.md``:

* ``SET_PIN_MODE``   ``F4 pin mode``                       (mode 4 = SERVO, 0 = INPUT / detach)
* ``SERVO_CONFIG``   ``F0 70 pin minLSB minMSB maxLSB maxMSB F7``  (pulse range, µs)
* ``ANALOG_MESSAGE`` ``E0|pin LSB MSB``                   (servo pulse in µs, pins 0–15)
* ``EXTENDED_ANALOG````F0 6F pin LSB MSB F7``              (servo pulse in µs, pins 16–127)
* ``REPORT_VERSION`` ``F9`` → board answers ``F9 major minor`` (alive check)
* ``REPORT_FIRMWARE````F0 79 F7`` → ``F0 79 major minor name… F7``

Every multi-byte value is sent as 7-bit groups, least significant first (Firmata/MIDI data bytes
have the top bit clear). :class:`FirmataBoard` enforces the registered pulse range of each servo
pin immediately before bytes are written, so no caller can put a pulse outside it on the wire.
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import serial

# Commands (status bytes).
ANALOG_MESSAGE = 0xE0
DIGITAL_MESSAGE = 0x90
REPORT_ANALOG = 0xC0
REPORT_DIGITAL = 0xD0
START_SYSEX = 0xF0
SET_PIN_MODE = 0xF4
SET_DIGITAL_PIN_VALUE = 0xF5
END_SYSEX = 0xF7
REPORT_VERSION = 0xF9
SYSTEM_RESET = 0xFF

# Sysex sub-commands.
EXTENDED_ANALOG = 0x6F
SERVO_CONFIG = 0x70
STRING_DATA = 0x71
REPORT_FIRMWARE = 0x79

# Pin modes.
PIN_MODE_INPUT = 0x00
PIN_MODE_OUTPUT = 0x01
PIN_MODE_ANALOG = 0x02
PIN_MODE_PWM = 0x03
PIN_MODE_SERVO = 0x04

MAX_PIN = 127
MAX_ANALOG_MESSAGE_PIN = 15
MAX_14BIT = 0x3FFF
DEFAULT_BAUD = 57600


class FirmataError(Exception):
    """The serial link failed (port missing, write/read error) or a message is malformed."""


def _check_pin(pin: int) -> int:
    if not isinstance(pin, int) or isinstance(pin, bool) or not 0 <= pin <= MAX_PIN:
        raise ValueError(f"Firmata pin must be an int in 0..{MAX_PIN}, got {pin!r}")
    return pin


def _check_14bit(value: int, what: str) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value <= MAX_14BIT:
        raise ValueError(f"{what} must be an int in 0..{MAX_14BIT}, got {value!r}")
    return value


def to_7bit(value: int) -> tuple[int, int]:
    """Split a 14-bit value into (LSB bits 0–6, MSB bits 7–13)."""
    _check_14bit(value, "value")
    return value & 0x7F, (value >> 7) & 0x7F


def encode_set_pin_mode(pin: int, mode: int) -> bytes:
    """``F4 pin mode``."""
    _check_pin(pin)
    if not 0 <= mode <= 0x7F:
        raise ValueError(f"pin mode must be 0..127, got {mode!r}")
    return bytes((SET_PIN_MODE, pin, mode))


def encode_servo_config(pin: int, min_pulse_us: int, max_pulse_us: int) -> bytes:
    """``F0 70 pin minLSB minMSB maxLSB maxMSB F7`` (pulse range in µs)."""
    _check_pin(pin)
    lo = to_7bit(_check_14bit(min_pulse_us, "min pulse (µs)"))
    hi = to_7bit(_check_14bit(max_pulse_us, "max pulse (µs)"))
    if min_pulse_us >= max_pulse_us:
        raise ValueError(f"min pulse {min_pulse_us} µs must be < max pulse {max_pulse_us} µs")
    return bytes((START_SYSEX, SERVO_CONFIG, pin, *lo, *hi, END_SYSEX))


def encode_analog_write(pin: int, value: int) -> bytes:
    """A 14-bit analog/servo value: ``E0|pin LSB MSB`` for pins 0–15, else ``F0 6F pin LSB MSB F7``."""
    _check_pin(pin)
    lsb, msb = to_7bit(value)
    if pin <= MAX_ANALOG_MESSAGE_PIN:
        return bytes((ANALOG_MESSAGE | pin, lsb, msb))
    return bytes((START_SYSEX, EXTENDED_ANALOG, pin, lsb, msb, END_SYSEX))


def encode_report_version() -> bytes:
    """``F9``: ask for the protocol version."""
    return bytes((REPORT_VERSION,))


def encode_report_firmware() -> bytes:
    """``F0 79 F7``: ask for the firmware name and version."""
    return bytes((START_SYSEX, REPORT_FIRMWARE, END_SYSEX))


@dataclass(frozen=True)
class VersionReport:
    """``F9 major minor``: protocol version (also sent by StandardFirmata at boot)."""

    major: int
    minor: int


@dataclass(frozen=True)
class FirmwareReport:
    """``F0 79 major minor name… F7``: firmware version and sketch name."""

    major: int
    minor: int
    name: str


@dataclass(frozen=True)
class StringReport:
    """``F0 71 text… F7``: a message from the board (e.g. ``Max servos attached``)."""

    text: str


FirmataEvent = VersionReport | FirmwareReport | StringReport


def _decode_7bit_text(data: list[int]) -> str:
    chars = [data[i] | (data[i + 1] << 7) for i in range(0, len(data) - 1, 2)]
    return "".join(chr(c) for c in chars if c)


class FirmataParser:
    """Incremental parser of board → host bytes; keeps the events the bridge cares about."""

    _DATA_LEN: ClassVar[dict[int, int]] = {ANALOG_MESSAGE: 2, DIGITAL_MESSAGE: 2, REPORT_VERSION: 2}

    def __init__(self) -> None:
        self._command: int | None = None
        self._data: list[int] = []
        self._in_sysex = False

    def feed(self, data: bytes) -> list[FirmataEvent]:
        """Consume bytes; return the complete events found (partial messages are kept)."""
        events: list[FirmataEvent] = []
        for byte in data:
            event = self._feed_byte(byte)
            if event is not None:
                events.append(event)
        return events

    def _feed_byte(self, byte: int) -> FirmataEvent | None:
        if byte == START_SYSEX:
            self._in_sysex, self._command, self._data = True, None, []
            return None
        if byte == END_SYSEX:
            if not self._in_sysex:
                return None
            self._in_sysex = False
            return self._sysex(self._data)
        if byte & 0x80:  # another status byte: aborts any message in progress
            self._in_sysex = False
            self._data = []
            cmd = byte & 0xF0 if byte < 0xF0 else byte
            self._command = cmd if cmd in self._DATA_LEN else None
            return None
        if self._in_sysex:
            self._data.append(byte)
            return None
        if self._command is None:
            return None  # stray data byte (e.g. reports we never asked for): ignore
        self._data.append(byte)
        if len(self._data) < self._DATA_LEN[self._command]:
            return None
        cmd, data = self._command, self._data
        self._data = []
        if cmd == REPORT_VERSION:
            self._command = None
            return VersionReport(data[0], data[1])
        return None  # analog/digital reports: running status allowed, nothing to keep

    @staticmethod
    def _sysex(data: list[int]) -> FirmataEvent | None:
        if not data:
            return None
        if data[0] == REPORT_FIRMWARE and len(data) >= 3:
            return FirmwareReport(data[1], data[2], _decode_7bit_text(data[3:]))
        if data[0] == STRING_DATA:
            return StringReport(_decode_7bit_text(data[1:]))
        return None


SerialFactory = Callable[..., Any]


class FirmataBoard:
    """A StandardFirmata board on a serial port: servo setup, pulse writes, version queries.

    Not thread-safe; one owner (the bridge's control loop) calls it. All I/O failures raise
    :class:`FirmataError` and leave the board closed, so the owner can retry :meth:`open`.
    """

    def __init__(
        self,
        port: str,
        baud: int = DEFAULT_BAUD,
        *,
        write_timeout_s: float = 0.5,
        serial_factory: SerialFactory | None = None,
    ) -> None:
        self.port = port
        self.baud = int(baud)
        self.write_timeout_s = write_timeout_s
        self._factory: SerialFactory = serial_factory or serial.Serial
        self._serial: Any = None
        self._parser = FirmataParser()
        self._servo_ranges: dict[int, tuple[int, int]] = {}
        self.bytes_written = 0
        self.clamped_writes = 0  # pulses that arrived outside the range and were clamped here

    # -- connection ---------------------------------------------------------------------------
    @property
    def is_open(self) -> bool:
        return self._serial is not None

    def open(self) -> None:
        """Open the port (non-blocking reads). Raises :class:`FirmataError` if it cannot."""
        self.close()
        try:
            self._serial = self._factory(
                port=self.port, baudrate=self.baud, timeout=0, write_timeout=self.write_timeout_s
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            self._serial = None
            raise FirmataError(f"cannot open {self.port}: {exc}") from exc
        self._parser = FirmataParser()
        self._servo_ranges.clear()

    def close(self) -> None:
        """Close the port (never raises). Servo ranges are forgotten: re-configure after open."""
        ser, self._serial = self._serial, None
        self._servo_ranges.clear()
        if ser is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                ser.close()

    def _write(self, data: bytes) -> None:
        if self._serial is None:
            raise FirmataError(f"{self.port} is not open")
        try:
            written = self._serial.write(data)
            self._serial.flush()
        except (serial.SerialException, OSError) as exc:
            self.close()
            raise FirmataError(f"write to {self.port} failed: {exc}") from exc
        if written is not None and written != len(data):
            self.close()
            raise FirmataError(f"short write to {self.port}: {written} of {len(data)} bytes")
        self.bytes_written += len(data)

    def poll(self) -> list[FirmataEvent]:
        """Read whatever the board has sent (non-blocking) and return parsed events.

        Also notices a device node that vanished (USB cable pulled) even without traffic.
        """
        if self._serial is None:
            raise FirmataError(f"{self.port} is not open")
        if self.port.startswith("/") and not os.path.exists(self.port):
            self.close()
            raise FirmataError(f"{self.port} disappeared")
        try:
            waiting = self._serial.in_waiting
            data = self._serial.read(max(waiting, 1))
        except (serial.SerialException, OSError) as exc:
            self.close()
            raise FirmataError(f"read from {self.port} failed: {exc}") from exc
        return self._parser.feed(data) if data else []

    # -- messages -----------------------------------------------------------------------------
    def request_version(self) -> None:
        """Send REPORT_VERSION and REPORT_FIRMWARE queries (answers arrive through :meth:`poll`)."""
        self._write(encode_report_version() + encode_report_firmware())

    def set_pin_mode(self, pin: int, mode: int) -> None:
        """SET_PIN_MODE; any mode other than SERVO detaches a servo on that pin."""
        self._write(encode_set_pin_mode(pin, mode))
        if mode != PIN_MODE_SERVO:
            self._servo_ranges.pop(pin, None)

    def configure_servo(self, pin: int, min_pulse_us: int, max_pulse_us: int) -> None:
        """Put ``pin`` in servo mode and set its pulse range (µs); later writes are held to it."""
        config = encode_servo_config(pin, min_pulse_us, max_pulse_us)  # validates first
        self._write(encode_set_pin_mode(pin, PIN_MODE_SERVO) + config)
        self._servo_ranges[pin] = (min_pulse_us, max_pulse_us)

    def detach_servo(self, pin: int) -> None:
        """Stop the servo's pulses: SET_PIN_MODE pin INPUT (StandardFirmata detaches the servo)."""
        self.set_pin_mode(pin, PIN_MODE_INPUT)

    def servo_range(self, pin: int) -> tuple[int, int] | None:
        """The pulse range (µs) registered by :meth:`configure_servo`, or None."""
        return self._servo_ranges.get(pin)

    def clamp_servo_us(self, pin: int, pulse_us: float) -> int:
        """Round and clamp a pulse to the pin's registered range (the lowest safety layer)."""
        limits = self._servo_ranges.get(pin)
        if limits is None:
            raise FirmataError(f"pin {pin} is not configured as a servo on {self.port}")
        if not math.isfinite(pulse_us):
            raise ValueError(f"servo pulse for pin {pin} is not finite: {pulse_us!r}")
        lo, hi = limits
        value = round(pulse_us)
        if value < lo or value > hi:
            self.clamped_writes += 1
            value = min(max(value, lo), hi)
        return value

    def encode_servo_write(self, pin: int, pulse_us: float) -> bytes:
        """Bytes that set ``pin``'s pulse (µs), clamped to its range (nothing is written)."""
        return encode_analog_write(pin, self.clamp_servo_us(pin, pulse_us))

    def write_servo_us(self, pin: int, pulse_us: float) -> int:
        """Send a pulse width (µs) to a configured servo pin; returns the value actually sent."""
        value = self.clamp_servo_us(pin, pulse_us)
        self._write(encode_analog_write(pin, value))
        return value

    def write_servos_us(self, pulses: dict[int, float]) -> dict[int, int]:
        """Send several pulses in one serial write; returns {pin: µs actually sent}."""
        sent = {pin: self.clamp_servo_us(pin, us) for pin, us in pulses.items()}
        if sent:
            self._write(b"".join(encode_analog_write(pin, v) for pin, v in sent.items()))
        return sent
