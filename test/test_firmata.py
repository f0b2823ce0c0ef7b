"""Firmata encoding/parsing and FirmataBoard against the pty board emulator."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from firmata_emulator import FirmataEmulator

from trussbot_ros import firmata
from trussbot_ros.firmata import (
    FirmataBoard,
    FirmataError,
    FirmataParser,
    FirmwareReport,
    StringReport,
    VersionReport,
)


def test_to_7bit_splits_lsb_first() -> None:
    assert firmata.to_7bit(1500) == (0x5C, 0x0B)
    assert firmata.to_7bit(0) == (0, 0)
    assert firmata.to_7bit(0x3FFF) == (0x7F, 0x7F)
    with pytest.raises(ValueError):
        firmata.to_7bit(0x4000)
    with pytest.raises(ValueError):
        firmata.to_7bit(-1)


def test_set_pin_mode_bytes() -> None:
    assert firmata.encode_set_pin_mode(9, firmata.PIN_MODE_SERVO) == bytes.fromhex("F4 09 04")
    assert firmata.encode_set_pin_mode(2, firmata.PIN_MODE_INPUT) == bytes.fromhex("F4 02 00")
    with pytest.raises(ValueError):
        firmata.encode_set_pin_mode(128, 4)


def test_servo_config_bytes() -> None:
    # 1000 µs = 0x3E8 -> 68 07 ; 2000 µs = 0x7D0 -> 50 0F
    assert firmata.encode_servo_config(2, 1000, 2000) == bytes.fromhex("F0 70 02 68 07 50 0F F7")
    assert firmata.encode_servo_config(9, 544, 2400) == bytes.fromhex("F0 70 09 20 04 60 12 F7")
    with pytest.raises(ValueError):
        firmata.encode_servo_config(2, 2000, 1000)


def test_analog_write_uses_extended_analog_above_pin_15() -> None:
    assert firmata.encode_analog_write(2, 1500) == bytes.fromhex("E2 5C 0B")
    assert firmata.encode_analog_write(15, 1500) == bytes.fromhex("EF 5C 0B")
    assert firmata.encode_analog_write(16, 1500) == bytes.fromhex("F0 6F 10 5C 0B F7")
    assert firmata.encode_analog_write(20, 1702) == bytes.fromhex("F0 6F 14 26 0D F7")
    for data in (firmata.encode_analog_write(p, v) for p in (0, 15, 16, 127) for v in (0, 1702, 0x3FFF)):
        assert all(b < 0x80 for b in data[1:] if b not in (0xF0, 0xF7))


def test_queries() -> None:
    assert firmata.encode_report_version() == b"\xf9"
    assert firmata.encode_report_firmware() == bytes.fromhex("F0 79 F7")


def test_parser_version_firmware_string_and_noise() -> None:
    p = FirmataParser()
    name = b"".join(bytes((ord(c), 0)) for c in "StdF")
    stream = (bytes.fromhex("E0 10 02 90 01 00 05") + bytes.fromhex("F9 02 05")
              + bytes.fromhex("F0 79 02 05") + name + b"\xf7"
              + bytes.fromhex("F0 71") + b"".join(bytes((ord(c), 0)) for c in "Max servos attached")
              + b"\xf7")
    events = []
    for i in range(len(stream)):  # byte by byte: partial messages are kept across calls
        events += p.feed(stream[i:i + 1])
    assert events == [VersionReport(2, 5), FirmwareReport(2, 5, "StdF"), StringReport("Max servos attached")]


def test_parser_resyncs_after_truncated_message() -> None:
    p = FirmataParser()
    assert p.feed(bytes.fromhex("F9 02")) == []
    assert p.feed(bytes.fromhex("F9 02 06")) == [VersionReport(2, 6)]


@pytest.fixture
def emulator(tmp_path: Path):
    emu = FirmataEmulator(tmp_path / "ttyACM0").start()
    yield emu
    emu.stop()


def _open(emu: FirmataEmulator) -> FirmataBoard:
    board = FirmataBoard(str(emu.link_path))
    board.open()
    return board


def test_board_version_query_against_emulator(emulator: FirmataEmulator) -> None:
    board = _open(emulator)
    board.request_version()
    events: list = []
    assert emulator.wait_for(lambda e: len(e.messages) >= 2)
    for _ in range(200):
        events += board.poll()
        if len(events) >= 2:
            break
        time.sleep(0.005)
    assert events == [VersionReport(2, 5), FirmwareReport(2, 5, "StandardFirmata.ino")]
    board.close()


def test_board_servo_bytes_and_lowest_layer_clamp(emulator: FirmataEmulator) -> None:
    board = _open(emulator)
    board.configure_servo(3, 1000, 2000)
    board.configure_servo(20, 1100, 1900)
    assert board.write_servo_us(3, 1500.4) == 1500
    assert board.write_servo_us(3, 5000) == 2000  # clamped just before the bytes are written
    assert board.write_servo_us(20, 100) == 1100  # never < 544 (would be read as degrees)
    assert board.clamped_writes == 2
    with pytest.raises(ValueError):
        board.write_servo_us(3, float("nan"))
    with pytest.raises(FirmataError):
        board.write_servo_us(4, 1500)  # not configured: nothing is sent
    expected = bytes.fromhex(
        "F4 03 04 F0 70 03 68 07 50 0F F7"  # pin 3: servo mode, 1000..2000 µs
        "F4 14 04 F0 70 14 4C 08 6C 0E F7"  # pin 20: servo mode, 1100..1900 µs
        "E3 5C 0B"  # pin 3 <- 1500 µs
        "E3 50 0F"  # pin 3 <- 2000 µs (clamped from 5000)
        "F0 6F 14 4C 08 F7"  # pin 20 <- 1100 µs (EXTENDED_ANALOG, clamped from 100)
    )
    assert emulator.wait_for(lambda e: len(e.raw) >= len(expected))
    state, messages, raw, errors = emulator.snapshot()
    assert raw == expected
    assert errors == []
    assert state.pin_modes == {3: 4, 20: 4}
    assert state.servo_configs == {3: (1000, 2000), 20: (1100, 1900)}
    assert state.pulses == {3: 2000, 20: 1100}
    assert messages[-1] == ("extended_analog", 20, 1100)
    board.detach_servo(3)
    with pytest.raises(FirmataError):
        board.write_servo_us(3, 1500)  # detached pins are no longer writable
    assert emulator.wait_for(lambda e: e.state.pin_modes.get(3) == 0)
    board.close()


def test_board_reports_vanished_port_and_reopens(emulator: FirmataEmulator) -> None:
    board = _open(emulator)
    board.configure_servo(2, 1000, 2000)
    emulator.unplug()
    with pytest.raises(FirmataError):
        board.poll()
    assert not board.is_open
    with pytest.raises(FirmataError):
        board.open()
    emulator.replug()
    board.open()
    assert board.servo_range(2) is None  # ranges must be configured again after a reopen
    board.configure_servo(2, 1000, 2000)
    board.write_servo_us(2, 1234)
    assert emulator.wait_for(lambda e: e.state.pulses.get(2) == 1234)
    board.close()


def test_write_error_closes_board(emulator: FirmataEmulator) -> None:
    board = FirmataBoard("relative-name-no-path-check")
    board._serial = None
    with pytest.raises(FirmataError):
        board.request_version()  # not open
    board = _open(emulator)
    board.configure_servo(2, 1000, 2000)
    emulator.unplug()  # the host still holds the descriptor: the next write fails with EIO
    with pytest.raises(FirmataError):
        for _ in range(100):
            board.write_servo_us(2, 1500)
    assert not board.is_open
