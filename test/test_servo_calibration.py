"""config/hardware.yaml loading, validation and the length → angle → pulse mapping."""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import pytest
import yaml

from trussbot_ros.servo_calibration import (
    CalibrationError,
    default_config_path,
    load_hardware_config,
    parse_hardware_config,
)

REPO_CONFIG = Path(__file__).resolve().parent.parent / "config" / "hardware.yaml"

BASE: dict[str, Any] = {
    "version": 1,
    "defaults": {
        "spool_diameter_m": 0.0063, "direction": -1, "pulse_min_us": 1000, "pulse_max_us": 2000,
        "angle_min_rad": -0.7854, "angle_max_rad": 0.7854, "max_length_rate_m_s": 0.005,
    },
    "tendons": [
        {"name": "a", "pin": 2, "length_at_zero_m": 0.1},
        {"name": "b", "pin": 20, "length_at_zero_m": 0.2, "direction": 1, "relaxed_length_m": 0.2},
    ],
}


def cfg(**changes: Any) -> dict[str, Any]:
    data = copy.deepcopy(BASE)
    for dotted, value in changes.items():
        node: Any = data
        keys = dotted.split("__")
        for k in keys[:-1]:
            node = node[int(k)] if isinstance(node, list) else node[k]
        last = keys[-1]
        if value is ...:
            del node[last]
        else:
            node[last] = value
    return data


def test_default_file_is_valid_and_has_ten_ring_tendons() -> None:
    config = load_hardware_config(REPO_CONFIG)
    assert config.names == [f"pair{i}_{s}" for i in range(1, 6) for s in "ab"]
    assert len({t.pin for t in config.tendons}) == 10
    for t in config.tendons:
        assert t.spool_diameter_m == pytest.approx(0.0063)
        assert 544 <= t.pulse_min_us < t.pulse_max_us <= 2500
        lo, hi = t.length_range
        assert lo < hi and lo <= t.relaxed_length <= hi
        assert t.length_to_pulse_us(t.length_at_zero_m) == 1500


def test_default_config_path_points_at_an_existing_file() -> None:
    assert default_config_path().is_file()


def test_mapping_numbers() -> None:
    a, b = parse_hardware_config(cfg()).tendons
    r = 0.00315
    assert a.spool_radius_m == pytest.approx(r)
    assert a.length_range == pytest.approx((0.1 - 0.7854 * r, 0.1 + 0.7854 * r))
    # direction -1: 1 mm shorter = +0.31746 rad -> 1000 + (0.31746 + 0.7854) / 1.5708 * 1000 µs
    assert a.length_to_angle(0.099) == pytest.approx(0.001 / r)
    assert a.length_to_pulse_us(0.099) == 1702
    assert b.length_to_angle(0.201) == pytest.approx(0.001 / r)  # direction +1
    assert b.length_to_pulse_us(0.201) == 1702
    assert a.angle_to_length(a.length_to_angle(0.0987)) == pytest.approx(0.0987)
    assert a.relaxed_length == pytest.approx(a.length_range[1])  # default: fully paid out
    assert b.relaxed_length == pytest.approx(0.2)
    assert a.max_angle_rate_rad_s == pytest.approx(0.005 / r)
    assert a.relax_length_rate_m_s == pytest.approx(0.005)  # defaults to the max rate


def test_clamping_never_leaves_the_calibrated_range() -> None:
    a = parse_hardware_config(cfg()).tendons[0]
    assert a.length_to_pulse_us(10.0) == 1000
    assert a.length_to_pulse_us(-10.0) == 2000
    assert not a.in_reach(0.2) and a.in_reach(0.1)
    assert a.clamp_length(0.2) == pytest.approx(a.length_range[1])
    assert a.angle_to_pulse_us(100.0) == 2000
    assert a.clamp_pulse_us(1e9) == 2000 and a.clamp_pulse_us(-5) == 1000
    for bad in (math.nan, math.inf):
        with pytest.raises(ValueError):
            a.length_to_pulse_us(bad)
    for length in [x * 1e-4 for x in range(900, 1100)]:
        assert 1000 <= a.length_to_pulse_us(length) <= 2000


def test_angle_rate_alternative_and_per_tendon_override() -> None:
    data = cfg(defaults__max_length_rate_m_s=..., defaults__max_angle_rate_rad_s=2.0)
    data["tendons"][1]["max_length_rate_m_s"] = 0.001
    data["tendons"][1]["relax_length_rate_m_s"] = 0.01  # capped at the max rate
    a, b = parse_hardware_config(data).tendons
    assert a.max_length_rate_m_s == pytest.approx(2.0 * 0.00315)
    assert b.max_length_rate_m_s == pytest.approx(0.001)
    assert b.relax_length_rate_m_s == pytest.approx(0.001)


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"tendons__0__pin": 2.5}, "tendons[0] (a).pin"),
        ({"tendons__1__pin": 2}, "tendons[1].pin"),
        ({"tendons__1__name": "a"}, "tendons[1].name"),
        ({"tendons__0__name": ""}, "tendons[0].name"),
        ({"tendons__0__direction": 0}, "tendons[0] (a).direction"),
        ({"tendons__0__spool_diameter_m": 6.3}, "tendons[0] (a).spool_diameter_m"),
        ({"tendons__0__spool_diameter_m": -0.001}, "tendons[0] (a).spool_diameter_m"),
        ({"tendons__0__pulse_min_us": 500}, "tendons[0] (a).pulse_min_us"),
        ({"tendons__0__pulse_max_us": 3000}, "tendons[0] (a).pulse_max_us"),
        ({"tendons__0__pulse_max_us": 900}, "tendons[0] (a).pulse_max_us"),
        ({"tendons__0__angle_max_rad": -1.0}, "tendons[0] (a).angle_max_rad"),
        ({"tendons__0__angle_max_rad": 4.0}, "tendons[0] (a).angle_max_rad"),
        ({"tendons__0__length_at_zero_m": float("nan")}, "tendons[0] (a).length_at_zero_m"),
        ({"tendons__0__length_at_zero_m": ...}, "tendons[0].length_at_zero_m"),
        ({"tendons__0__relaxed_length_m": 0.5}, "tendons[0] (a).relaxed_length_m"),
        ({"tendons__0__spool_diamter_m": 0.006}, "tendons[0].spool_diamter_m"),
        ({"tendons__0__max_angle_rate_rad_s": 1.0, "defaults__max_length_rate_m_s": ...}, None),
        ({"defaults__max_length_rate_m_s": ...}, "tendons[0] (a).max_length_rate_m_s"),
        ({"defaults__max_length_rate_m_s": 0.0}, "tendons[0] (a).max_length_rate_m_s"),
        ({"defaults__name": "x"}, "defaults.name"),
        ({"tendons": []}, "tendons"),
        ({"version": 2}, "version"),
        ({"extra": 1}, "extra"),
    ],
)
def test_validation_names_the_field(changes: dict[str, Any], field: str | None) -> None:
    data = cfg(**changes)
    if field is None:  # valid variant: per-tendon angle rate, the other tendon has none
        with pytest.raises(CalibrationError) as info:
            parse_hardware_config(data, "hw.yaml")
        assert info.value.field == "tendons[1] (b).max_length_rate_m_s"
        return
    with pytest.raises(CalibrationError) as info:
        parse_hardware_config(data, "hw.yaml")
    assert info.value.field == field
    assert str(info.value).startswith("hw.yaml: " + field)


def test_load_errors_name_the_file(tmp_path: Path) -> None:
    missing = tmp_path / "none.yaml"
    with pytest.raises(CalibrationError, match=r"none\.yaml"):
        load_hardware_config(missing)
    bad = tmp_path / "bad.yaml"
    bad.write_text("tendons: [a: 1\n")
    with pytest.raises(CalibrationError, match=r"bad\.yaml: <yaml>"):
        load_hardware_config(bad)
    good = tmp_path / "good.yaml"
    good.write_text(yaml.safe_dump(cfg()))
    assert load_hardware_config(good).names == ["a", "b"]


def test_check_command_prints_reach(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    from trussbot_ros.servo_calibration import main

    assert main(["check", str(REPO_CONFIG)]) == 0
    out = capsys.readouterr().out
    assert "pair5_b" in out and "0.09753..0.10247" in out
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(cfg(tendons__0__direction=2)))
    assert main(["check", str(bad)]) == 1
    assert "direction" in capsys.readouterr().err


def _detached_after(messages: list[tuple], pin: int, pulse: int) -> bool:
    """Whether the board recorded ``pin`` set to mode 0 (detached) after a write of ``pulse``."""
    written = [k for k, m in enumerate(messages) if m[0] == "analog" and m[1] == pin and m[2] == pulse]
    detached = [k for k, m in enumerate(messages) if m == ("set_pin_mode", pin, 0)]
    return bool(written and detached and detached[-1] > written[-1])


def test_jog_drives_one_servo_within_limits(tmp_path: Path) -> None:
    from firmata_emulator import FirmataEmulator

    from trussbot_ros.servo_calibration import jog

    out: list[str] = []
    with FirmataEmulator(tmp_path / "ttyACM0") as emu:
        rc = jog(str(emu.link_path), 5, pulse_min_us=1100, pulse_max_us=1900,
                 lines=["+50", "-100", "1800", "5000", "oops", "d", "1600", "q"], out=out.append)
        assert rc == 0
        # detached at the end: after the last pulse ("d" detaches earlier too, so the pin's mode
        # alone does not tell that the board has read everything)
        assert emu.wait_for(lambda e: _detached_after(e.messages, 5, 1600))  # wait_for holds the lock
        _, messages, _, errors = emu.snapshot()
    writes = [m[2] for m in messages if m[0] == "analog"]
    assert writes == [1500, 1550, 1450, 1800, 1900, 1600]
    assert errors == []
    assert any("clamped from 5000" in line for line in out)
    assert any("not understood" in line for line in out)


def test_jog_refuses_unsafe_limits_and_silent_boards(tmp_path: Path) -> None:
    from firmata_emulator import FirmataEmulator

    from trussbot_ros.servo_calibration import jog

    out: list[str] = []
    assert jog("/nonexistent", 2, pulse_min_us=400, lines=[], out=out.append) == 2
    with FirmataEmulator(tmp_path / "ttyACM0", answer_queries=False) as emu:
        assert jog(str(emu.link_path), 2, lines=[], out=out.append, board_timeout_s=0.3) == 1
        assert emu.snapshot()[0].pin_modes == {}
    assert "StandardFirmata" in out[-1]
