"""actuation_node in-process (a Context per test): steady /tendon_setpoint stream, ramping at
tendon_speed, /tendon_cmd_status, bad commands rejected while the node keeps running, seeding from
/tendon_state, sim time, parameters."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from rclpy.parameter import Parameter
from ros_harness import Harness
from rosgraph_msgs.msg import Clock
from trussbot_msgs.msg import CommandStatus, TendonCommand, TendonState

from trussbot_ros.actuation_node import PARAMETERS, ActuationNode

RING = [f"pair{k}_{s}" for k in range(1, 6) for s in "ab"]


@pytest.fixture
def h(rclpy_context):
    harness = Harness(rclpy_context)
    yield harness
    harness.close()


def make_node(h: Harness, **params) -> ActuationNode:
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return h.add(ActuationNode(context=h.ctx, parameter_overrides=overrides))


def listen(h: Harness) -> tuple[list, list]:
    return h.listen(TendonCommand, "/tendon_setpoint"), h.listen(CommandStatus, "/tendon_cmd_status")


def seed_ring(h: Harness, value: float = 0.2) -> None:
    h.publish("/tendon_state", TendonState(names=RING, max_lengths=[value] * 10, lengths=[value] * 10,
                                           tensions=[0.0] * 10))


def test_parameters_declared(h: Harness) -> None:
    node = make_node(h)
    for name, spec in PARAMETERS.items():
        assert node.get_parameter(name).value == spec.default


@pytest.mark.parametrize(("name", "value"), [("rate_hz", 0.0), ("out_of_range", "x"), ("tendon_speed", -1.0)])
def test_bad_parameters_raise(h: Harness, name: str, value) -> None:
    with pytest.raises(ValueError, match=name):
        make_node(h, **{name: value})


def test_nothing_published_until_start_values_are_known(h: Harness) -> None:
    setpoints, _ = listen(h)
    node = make_node(h)
    h.spin_for(0.3)
    assert setpoints == [] and node.stage.unknown() == RING


def test_seeds_from_tendon_state_and_streams_steadily(h: Harness) -> None:
    setpoints, _ = listen(h)
    make_node(h, rate_hz=20.0)
    seed_ring(h, 0.2)
    h.spin_until(lambda: len(setpoints) >= 2, what="setpoints")
    t0 = time.monotonic()
    n0 = len(setpoints)
    h.spin_for(1.0)
    rate = (len(setpoints) - n0) / (time.monotonic() - t0)
    assert 15.0 < rate < 25.0, rate           # steady stream, nothing commanded
    assert list(setpoints[-1].names) == RING
    np.testing.assert_allclose(setpoints[-1].lengths, 0.2)


def test_ramps_at_tendon_speed(h: Harness) -> None:
    setpoints, status = listen(h)
    node = make_node(h, rate_hz=50.0, tendon_speed=0.1)
    seed_ring(h, 0.2)
    h.spin_until(lambda: setpoints, what="setpoints")
    h.publish("/tendon_cmd", TendonCommand(names=["pair1_a"], lengths=[0.1]))
    h.spin_until(lambda: status, what="status")
    assert status[0].accepted and list(status[0].names) == ["pair1_a"]
    t0 = time.monotonic()
    h.spin_until(lambda: setpoints[-1].lengths[0] == pytest.approx(0.1), what="target reached")
    elapsed = time.monotonic() - t0
    assert elapsed > 0.8, elapsed             # 0.1 m at 0.1 m/s: about 1 s, never a jump
    values = [m.lengths[0] for m in setpoints]
    stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in setpoints]
    # never faster than tendon_speed over the time that passed between two setpoints
    assert np.all(np.abs(np.diff(values)) <= 0.1 * np.diff(stamps) + 5e-4)
    assert node.stage.ramp.tendon_speed == 0.1
    assert all(m.lengths[1] == pytest.approx(0.2) for m in setpoints)  # others untouched


BAD = [
    (["pair1_a"], [math.nan], "non-finite"),
    (["pair1_a"], [math.inf], "non-finite"),
    (["pair1_a"], [-0.1], "negative"),
    (["nope"], [0.1], "unknown tendon"),
    (["pair1_a", "pair1_b"], [0.1], "size mismatch"),
    ([], [], "empty command"),
    (["pair1_a"], [10.0], "out of range"),  # far beyond any tendon of config/ring31.yaml
    (["pair1_a", "pair1_a"], [0.1, 0.1], "duplicate"),
]


def test_bad_commands_rejected_and_node_keeps_running(h: Harness) -> None:
    setpoints, status = listen(h)
    node = make_node(h, tendon_speed=0.0)
    seed_ring(h, 0.2)
    h.spin_until(lambda: setpoints, what="setpoints")
    for k, (names, lengths, _f) in enumerate(BAD):
        h.publish("/tendon_cmd", TendonCommand(names=names, lengths=lengths))
        h.spin_until(lambda k=k: len(status) > k, what=f"status {k}")
    for s, (_n, _l, fragment) in zip(status, BAD, strict=True):
        assert not s.accepted and fragment in s.reason, s.reason
    n = len(setpoints)
    h.spin_until(lambda: len(setpoints) > n + 2, what="still streaming")
    np.testing.assert_allclose(setpoints[-1].lengths, 0.2)
    h.publish("/tendon_cmd", TendonCommand(names=["pair2_b", "pair1_a"], lengths=[0.05, 0.09]))
    h.spin_until(lambda: len(status) > len(BAD), what="good status")
    assert status[-1].accepted and status[-1].reason == ""
    h.spin_until(lambda: setpoints[-1].lengths[3] == pytest.approx(0.05), what="good command")
    assert setpoints[-1].lengths[0] == pytest.approx(0.09)
    assert (node.stage.accepted, node.stage.rejected) == (1, len(BAD))


def test_first_command_without_start_values_starts_at_its_target(h: Harness) -> None:
    setpoints, _ = listen(h)
    make_node(h, seed_from_state=False)
    h.publish("/tendon_cmd", TendonCommand(names=["pair3_a"], lengths=[0.1]))
    h.spin_until(lambda: setpoints, what="setpoints")
    assert list(setpoints[-1].names) == ["pair3_a"] and setpoints[-1].lengths[0] == pytest.approx(0.1)


def test_gripper_config_knows_nothing_until_seeded_and_clamp_mode(h: Harness) -> None:
    setpoints, status = listen(h)
    make_node(h, config="gripper", out_of_range="clamp", tendon_speed=0.0)
    h.publish("/tendon_cmd", TendonCommand(names=["close", "open"], lengths=[1.0, 0.1]))
    h.spin_until(lambda: status and setpoints, what="status + setpoints")
    assert status[0].accepted and "clamped" in status[0].reason
    assert list(setpoints[-1].names) == ["close", "open"]
    np.testing.assert_allclose(setpoints[-1].lengths, [0.15, 0.1])


def test_follows_sim_time(h: Harness) -> None:
    """use_sim_time: the ramp advances with /clock, not with the wall clock."""
    setpoints, _ = listen(h)
    make_node(h, use_sim_time=True, rate_hz=20.0, tendon_speed=0.1)
    pub = h.probe.create_publisher(Clock, "/clock", 10)
    seed_ring(h, 0.2)
    sim_ns = 0

    def tick(seconds: float) -> None:
        nonlocal sim_ns
        for _ in range(round(seconds / 0.05)):
            sim_ns += 50_000_000
            pub.publish(Clock(clock=_time(sim_ns)))
            h.spin_for(0.01)

    tick(0.5)
    h.spin_until(lambda: setpoints, what="setpoints")
    h.publish("/tendon_cmd", TendonCommand(names=["pair1_a"], lengths=[0.1]))
    h.spin_for(0.5)                            # wall time passes, sim time does not
    assert setpoints[-1].lengths[0] == pytest.approx(0.2, abs=0.006)
    tick(0.5)                                  # 0.5 s of sim time: 0.05 m
    assert setpoints[-1].lengths[0] == pytest.approx(0.15, abs=0.011)
    stamp = setpoints[-1].header.stamp
    assert stamp.sec + 1e-9 * stamp.nanosec == pytest.approx(sim_ns * 1e-9, abs=0.1)


def _time(ns: int):
    from builtin_interfaces.msg import Time

    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
