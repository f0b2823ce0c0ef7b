"""trussbot_ros.actuation: command validation, the setpoint ramp, the stage, config loading
(pure logic, no ROS)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from trussbot_ros.actuation import (
    ActuationStage,
    SetpointRamp,
    TendonLimits,
    load_tendon_config,
    tendon_config_from_scenario,
    validate_command,
)

LIMITS = TendonLimits(names=("t0", "t1", "t2"), min_lengths=np.array([0.02, 0.02, 0.05]),
                      max_lengths=np.array([0.25, 0.25, 0.10]), initial=np.array([0.2, 0.1, 0.08]))


@pytest.mark.parametrize(("names", "lengths", "fragment"), [
    ([], [], "empty command"),
    (["t0", "t1"], [0.1], "size mismatch: 2 names but 1 lengths"),
    (["t0"], [0.1, 0.2], "size mismatch"),
    (["t0", ""], [0.1, 0.1], "empty tendon name"),
    (["t0", "t0"], [0.1, 0.1], "duplicate tendon name(s) ['t0']"),
    (["t0", "bogus"], [0.1, 0.1], "unknown tendon(s) ['bogus']"),
    (["t0", "t1"], [math.nan, 0.1], "non-finite length(s): t0=nan"),
    (["t1"], [math.inf], "non-finite length(s): t1=inf"),
    (["t1"], [-math.inf], "non-finite"),
    (["t0"], [-0.05], "negative length(s)"),
    (["t2"], [0.2], "out of range: t2=0.2 m not in [0.05, 0.1] m"),
    (["t0"], [0.01], "out of range"),
])
def test_bad_commands_are_rejected_with_a_reason(names: list[str], lengths: list[float], fragment: str) -> None:
    result = validate_command(names, lengths, LIMITS)
    assert not result.accepted
    assert fragment in result.reason
    assert result.targets == {}


def test_rejection_names_every_offender() -> None:
    result = validate_command(["t0", "t1", "t2"], [0.5, 0.1, 0.0], LIMITS)
    assert "t0=0.5" in result.reason and "t2=0" in result.reason and "t1" not in result.reason.split(":")[1].split(";")[0]


def test_good_command_and_limit_tolerance() -> None:
    result = validate_command(["t2", "t0"], [0.1 + 1e-12, 0.02], LIMITS)
    assert result.accepted and result.reason == ""
    assert result.targets == {"t2": pytest.approx(0.1), "t0": 0.02}
    assert result.names == ("t2", "t0")


def test_clamp_mode_clamps_out_of_range_but_still_rejects_nan_and_negative() -> None:
    result = validate_command(["t0", "t2"], [0.3, 0.01], LIMITS, clamp=True)
    assert result.accepted and result.reason.startswith("clamped:")
    assert result.targets == {"t0": 0.25, "t2": 0.05}
    assert result.clamped == ("t0", "t2")
    assert not validate_command(["t0"], [math.nan], LIMITS, clamp=True).accepted
    assert not validate_command(["t0"], [-1.0], LIMITS, clamp=True).accepted


def test_ramp_moves_at_tendon_speed_and_settles() -> None:
    ramp = SetpointRamp(np.array([0.2, 0.1]), tendon_speed=0.05)
    ramp.set_target(0, 0.1)
    ramp.set_target(1, 0.12)
    ramp.advance(1.0)
    np.testing.assert_allclose(ramp.current, [0.15, 0.12])
    assert not ramp.settled()
    ramp.advance(0.5)
    np.testing.assert_allclose(ramp.current, [0.125, 0.12])
    ramp.advance(10.0)
    np.testing.assert_allclose(ramp.current, [0.1, 0.12])
    assert ramp.settled()


@pytest.mark.parametrize("speed", [0.0, math.inf])
def test_ramp_without_speed_limit_jumps(speed: float) -> None:
    ramp = SetpointRamp(np.array([0.2]), tendon_speed=speed)
    ramp.set_target(0, 0.05)
    ramp.advance(1e-3)
    assert ramp.current[0] == 0.05


def test_ramp_negative_dt_does_nothing_and_reset_restores() -> None:
    ramp = SetpointRamp(np.array([0.2]), tendon_speed=0.1)
    ramp.set_target(0, 0.1)
    ramp.advance(-1.0)
    assert ramp.current[0] == 0.2
    ramp.advance(0.5)
    ramp.reset()
    assert ramp.current[0] == 0.2 and ramp.target[0] == 0.2


def test_unknown_setpoints_are_seeded_or_start_at_their_first_target() -> None:
    limits = TendonLimits(LIMITS.names, LIMITS.min_lengths, LIMITS.max_lengths, np.full(3, np.nan))
    stage = ActuationStage(limits, tendon_speed=0.1)
    assert stage.setpoints() == ([], [])
    assert stage.unknown() == ["t0", "t1", "t2"]
    assert stage.seed(["t0", "bogus", "t2"], [0.2, 0.3, 0.5]) == ["t0", "t2"]   # t2 clamped to 0.1
    assert stage.seed(["t0"], [0.1]) == []                                        # known already
    assert stage.command(["t1"], [0.05]).accepted
    names, values = stage.setpoints()
    assert names == ["t0", "t1", "t2"]
    np.testing.assert_allclose(values, [0.2, 0.05, 0.1])


def test_stage_counts_and_keeps_state_on_rejection() -> None:
    stage = ActuationStage(LIMITS, tendon_speed=0.1)
    assert stage.command(["t0"], [0.1]).accepted
    assert not stage.command(["t0"], [math.nan]).accepted
    assert not stage.command([], []).accepted
    assert (stage.accepted, stage.rejected) == (1, 2)
    stage.advance(0.5)
    np.testing.assert_allclose(stage.setpoints()[1], [0.15, 0.1, 0.08])
    stage.advance(1.0)
    np.testing.assert_allclose(stage.setpoints()[1], [0.1, 0.1, 0.08])
    stage.reset()
    np.testing.assert_allclose(stage.setpoints()[1], LIMITS.initial)


# ------------------------------------------------------------------------ configuration
def test_ring_config_fast_path_matches_the_full_loader() -> None:
    from trussbot_core.config import load_scenario

    fast = load_tendon_config("ring")
    full = tendon_config_from_scenario(load_scenario("ring"))
    assert fast.limits.names == full.limits.names
    np.testing.assert_array_equal(fast.limits.min_lengths, full.limits.min_lengths)
    np.testing.assert_array_equal(fast.limits.max_lengths, full.limits.max_lengths)
    assert np.all(np.isnan(fast.limits.initial))    # ring31.yaml gives no initial lengths
    assert fast.gait == full.gait
    assert fast.dt == full.dt


@pytest.mark.parametrize("name", ["gripper", "two-chain"])
def test_named_configs_load(name: str) -> None:
    cfg = load_tendon_config(name)
    assert len(cfg.limits) == 2 and cfg.gait is None
    assert np.all(cfg.limits.min_lengths < cfg.limits.max_lengths)


def test_yaml_without_limits_falls_back_to_the_full_loader(tmp_path: Path) -> None:
    data = {"name": "c", "truss": {"builder": "chain", "modules": 3},
            "tendons": [{"name": "x", "a": [0, 1], "b": [2, 2]}], "params": {"dt": 0.02}}
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(data))
    cfg = load_tendon_config(str(path))
    assert cfg.limits.names == ("x",) and cfg.dt == 0.02
    assert np.isfinite(cfg.limits.initial[0]) and cfg.limits.max_lengths[0] > 0


def test_yaml_with_explicit_lengths_knows_initial_setpoints(tmp_path: Path) -> None:
    data = {"name": "c", "truss": {"builder": "chain", "modules": 3},
            "tendons": [{"name": "x", "a": [0, 1], "b": [2, 2], "length": 0.1, "min_length": 0.05,
                         "max_length": 0.2}]}
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(data))
    cfg = load_tendon_config(str(path))
    assert cfg.limits.initial.tolist() == [0.1]


def test_bad_yaml_reports_through_the_full_loader(tmp_path: Path) -> None:
    from trussbot_core.config import ConfigError

    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump({"truss": {"builder": "chain", "modules": 3},
                                    "tendons": [{"name": "x", "a": [0, 1], "b": [2, 2], "min_length": 0.3,
                                                 "max_length": 0.2}]}))
    with pytest.raises(ConfigError, match="max_length"):
        load_tendon_config(str(path))
    with pytest.raises(ConfigError):
        load_tendon_config(str(tmp_path / "missing.yaml"))
