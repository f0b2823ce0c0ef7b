"""gait_node: the plan and the phase sequencer (pure), then the node in-process (a Context per
test) on simulated time: commands per phase, /gait_status, cycles, start/stop, parameters."""

from __future__ import annotations

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rclpy.parameter import Parameter
from ros_harness import Harness
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger
from trussbot_msgs.msg import GaitStatus, TendonCommand

from trussbot_core.gait import GaitSequencer
from trussbot_ros.actuation import load_tendon_config
from trussbot_ros.gait_node import PARAMETERS, GaitNode, make_plan, parse_pattern


@pytest.fixture(scope="module")
def ring():
    return load_tendon_config("ring")


# -------------------------------------------------------------------------------- plan
def test_default_plan_is_the_configs_gait(ring) -> None:
    plan = make_plan(ring)
    assert plan.phases == ring.gait.phases and len(plan.phases) == 5
    assert plan.step_duration == pytest.approx(ring.gait.steps_per_phase * ring.dt)
    t = plan.targets(1)
    assert t["pair2_a"] == ring.gait.contracted["pair2_a"] and t["pair1_a"] == ring.gait.released["pair1_a"]
    assert set(plan.targets(None).values()) == set(ring.gait.released.values())


def test_plan_overrides(ring) -> None:
    plan = make_plan(ring, pattern=["pair1_a, pair1_b", "pair3_a pair3_b"], contracted=[0.06],
                     released=[0.2, 0.21, 0.22, 0.23], step_duration=0.5, cycles=3)
    assert plan.phases == (("pair1_a", "pair1_b"), ("pair3_a", "pair3_b"))
    assert plan.tendons == ("pair1_a", "pair1_b", "pair3_a", "pair3_b")
    assert plan.targets(0) == {"pair1_a": 0.06, "pair1_b": 0.06, "pair3_a": 0.22, "pair3_b": 0.23}
    assert (plan.step_duration, plan.cycles) == (0.5, 3)


@pytest.mark.parametrize(("kwargs", "fragment"), [
    ({"pattern": ["pair1_a", ""]}, "every phase"),
    ({"pattern": ["nope"]}, "unknown tendon"),
    ({"contracted": [0.1, 0.2]}, "2 values for 10 tendons"),
    ({"contracted": [0.001]}, "outside"),
    ({"released": [float("nan")]}, "outside"),
    ({"cycles": -1}, "cycles"),
    ({"step_duration": -2.0}, "step_duration: must be >= 0"),
    ({"step_duration": float("inf")}, "step_duration: must be finite"),
])
def test_bad_plans(ring, kwargs, fragment) -> None:
    with pytest.raises(ValueError, match=fragment):
        make_plan(ring, **kwargs)


def test_config_without_gait_needs_pattern_lengths_and_duration() -> None:
    gripper = load_tendon_config("gripper")
    with pytest.raises(ValueError, match="no gait"):
        make_plan(gripper)
    with pytest.raises(ValueError, match="gives no length"):
        make_plan(gripper, pattern=["close", "open"])
    with pytest.raises(ValueError, match="step_duration"):
        make_plan(gripper, pattern=["close", "open"], contracted=[0.05], released=[0.15])
    plan = make_plan(gripper, pattern=["close", "open"], contracted=[0.05], released=[0.15], step_duration=1.0)
    assert plan.targets(1) == {"close": 0.15, "open": 0.05}


def test_parse_pattern() -> None:
    assert parse_pattern(["a,b", " c  d ", "e"]) == (("a", "b"), ("c", "d"), ("e",))
    with pytest.raises(ValueError):
        parse_pattern([])


# --------------------------------------------------------------------------- sequencer
def test_sequencer_walks_phases_and_cycles(ring) -> None:
    plan = make_plan(ring, step_duration=1.0, cycles=2)
    seq = GaitSequencer(plan)
    assert seq.start(10.0) == plan.targets(0) and seq.running
    assert seq.update(10.5) is None
    seen = []
    for k in range(1, 10):
        targets = seq.update(10.0 + k)
        assert targets == plan.targets(k % 5)
        seen.append((seq.cycle, seq.phase))
    assert seen[:5] == [(0, 1), (0, 2), (0, 3), (0, 4), (1, 0)]
    assert seq.update(20.0) == plan.targets(None)          # 2 cycles done: released
    assert not seq.running and seq.cycle == 2 and seq.contracted_now() == []


def test_sequencer_restarts_phase_on_clock_jumps(ring) -> None:
    seq = GaitSequencer(make_plan(ring, step_duration=1.0))
    seq.start(0.0)
    assert seq.update(100.0) is None and seq.phase == 0     # first /clock: no burst of phases
    assert seq.update(101.0) == seq.plan.targets(1)
    assert seq.update(50.0) is None and seq.phase == 1      # backwards: restart phase


# -------------------------------------------------------------------------------- node
@pytest.fixture
def h(rclpy_context):
    harness = Harness(rclpy_context)
    yield harness
    harness.close()


class SimClock:
    def __init__(self, h: Harness) -> None:
        self.h = h
        self.ns = 0
        self.pub = h.probe.create_publisher(Clock, "/clock", 10)

    def advance(self, seconds: float, step: float = 0.05) -> None:
        for _ in range(round(seconds / step)):
            self.ns += round(step * 1e9)
            self.pub.publish(Clock(clock=Time(sec=self.ns // 10**9, nanosec=self.ns % 10**9)))
            self.h.spin_for(0.004)


def make_node(h: Harness, **params) -> GaitNode:
    params.setdefault("use_sim_time", True)
    return h.add(GaitNode(context=h.ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]))


def test_parameters_declared(h: Harness) -> None:
    node = make_node(h, autostart=False)
    for name, spec in PARAMETERS.items():
        if spec.default is not None and name != "autostart":
            assert node.get_parameter(name).value == spec.default


def test_runs_cycles_on_sim_time_and_reports_status(h: Harness) -> None:
    cmds = h.listen(TendonCommand, "/tendon_cmd")
    status = h.listen(GaitStatus, "/gait_status")
    clock = SimClock(h)
    node = make_node(h, step_duration=0.5, cycles=2, autostart=False)
    clock.advance(0.2)
    resp = h.call(Trigger, "/gait_node/start", Trigger.Request())
    assert resp.success
    assert h.call(Trigger, "/gait_node/start", Trigger.Request()).success is False   # already running
    clock.advance(5.3)
    h.spin_for(0.1)
    plan = node.plan
    assert len(cmds) == 1 + 2 * 5                         # start + 9 phase changes + release
    for k, msg in enumerate(cmds[:-1]):
        assert dict(zip(msg.names, msg.lengths, strict=True)) == plan.targets(k % 5)
    assert dict(zip(cmds[-1].names, cmds[-1].lengths, strict=True)) == plan.targets(None)
    stamps = [c.header.stamp.sec + 1e-9 * c.header.stamp.nanosec for c in cmds]
    assert all(d == pytest.approx(0.5, abs=0.051) for d in np.diff(stamps))
    running = [s for s in status if s.running]
    assert {(s.cycle, s.phase) for s in running} == {(c, p) for c in range(2) for p in range(5)}
    assert all(s.phases_per_cycle == 5 for s in status)
    assert list(running[0].contracted) == list(plan.phases[0])
    assert not status[-1].running and status[-1].cycle == 2 and list(status[-1].contracted) == []


def test_stop_releases_and_start_restarts(h: Harness) -> None:
    cmds = h.listen(TendonCommand, "/tendon_cmd")
    status = h.listen(GaitStatus, "/gait_status")
    clock = SimClock(h)
    node = make_node(h, step_duration=0.5)                 # autostart, endless
    clock.advance(1.2)
    assert node.sequencer.running and node.sequencer.phase == 2
    resp = h.call(Trigger, "/gait_node/stop", Trigger.Request())
    assert resp.success and "stopped at cycle 0, phase 2" in resp.message
    h.spin_until(lambda: status and not status[-1].running, what="stopped status")
    assert dict(zip(cmds[-1].names, cmds[-1].lengths, strict=True)) == node.plan.targets(None)
    n = len(cmds)
    clock.advance(1.0)
    assert len(cmds) == n                                  # nothing while stopped
    assert h.call(Trigger, "/gait_node/start", Trigger.Request()).success
    h.spin_until(lambda: len(cmds) == n + 1, what="restart command")
    assert dict(zip(cmds[-1].names, cmds[-1].lengths, strict=True)) == node.plan.targets(0)
    assert node.sequencer.cycle == 0 and node.sequencer.phase == 0


def test_status_is_published_at_the_status_rate(h: Harness) -> None:
    status = h.listen(GaitStatus, "/gait_status")
    clock = SimClock(h)
    make_node(h, status_rate_hz=10.0, autostart=False)
    clock.advance(1.0)
    h.spin_for(0.05)
    assert 8 <= len(status) <= 13 and not status[-1].running


def test_bad_parameters_raise(h: Harness) -> None:
    with pytest.raises(ValueError, match="pattern"):
        make_node(h, pattern=["pair1_a", "bogus"])
    with pytest.raises(ValueError, match="status_rate_hz"):
        make_node(h, status_rate_hz=0.0)
