"""sim_node in-process (a Context per test): topics, parameters, services, the in-process
actuation stage (bad /tendon_cmd rejected while it keeps running), following /tendon_setpoint,
divergence handling, real-time pacing; and the ring's achievable real-time factor."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
from rclpy.parameter import Parameter
from ros_harness import Harness
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2
from std_srvs.srv import SetBool, Trigger
from trussbot_msgs.msg import CommandStatus, TendonCommand, TendonState
from visualization_msgs.msg import MarkerArray

from trussbot_core.config import config_dir, load_scenario
from trussbot_core.integrator import SimulationDiverged
from trussbot_ros.conversions import pointcloud2_xyz
from trussbot_ros.sim_node import PARAMETERS, SimNode


@pytest.fixture(scope="module")
def gripper():
    return load_scenario("gripper")


@pytest.fixture
def h(rclpy_context):
    harness = Harness(rclpy_context)
    yield harness
    harness.close()


def make_node(h: Harness, scenario=None, **params) -> SimNode:
    """A SimNode on the test's executor. The default rate factor (4, gripper: 80 steps/s) keeps
    each timer callback to about one step, so the probe (same single-threaded executor, one
    message per subscription per wait cycle) sees every message."""
    params.setdefault("rate_factor", 4.0)
    params.setdefault("stats_period", 0.0)
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return h.add(SimNode(scenario=scenario, context=h.ctx, parameter_overrides=overrides))


def listen_all(h: Harness) -> dict[str, list]:
    return {"vertices": h.listen(PointCloud2, "/truss/vertices"), "markers": h.listen(MarkerArray, "/truss/markers"),
            "state": h.listen(TendonState, "/tendon_state"), "status": h.listen(CommandStatus, "/tendon_cmd_status"),
            "clock": h.listen(Clock, "/clock", best_effort=True)}


def t_of(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


# ------------------------------------------------------------------------------- topics
def test_publishes_vertices_markers_state_and_clock(h: Harness, gripper) -> None:
    box = listen_all(h)
    node = make_node(h, gripper)
    h.spin_until(lambda: len(box["vertices"]) > 5 and box["markers"] and len(box["clock"]) > 5, what="topics")
    cloud = box["vertices"][-1]
    assert cloud.header.frame_id == "world" and cloud.width == 4 * gripper.truss.n_modules
    assert pointcloud2_xyz(cloud).shape == (32, 3)
    state = box["state"][-1]
    assert list(state.names) == ["close", "open"]
    assert len(state.max_lengths) == len(state.lengths) == len(state.tensions) == 2
    assert [m.ns for m in box["markers"][-1].markers] == ["edges", "faces", "tendons"]
    clocks = [t_of(c.clock) for c in box["clock"]]
    assert np.all(np.diff(clocks) > 0)
    steps = np.diff(clocks) / gripper.params.dt
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)  # whole steps of dt
    assert node.clock_steps >= 5


def test_parameters_declared_with_defaults(h: Harness, gripper) -> None:
    node = make_node(h, gripper)
    for name, spec in PARAMETERS.items():
        assert node.has_parameter(name)
        if name not in ("rate_factor", "stats_period"):
            assert node.get_parameter(name).value == spec.default
    assert node.get_parameter("command_source").value == "tendon_cmd"


def test_config_parameter_accepts_a_name_and_a_yaml_path(h: Harness) -> None:
    node = make_node(h, config="gripper")
    assert node.scenario.name == "gripper"
    path = Path(config_dir()) / "two_chain.yaml"
    node2 = make_node(h, config=str(path))
    assert node2.scenario.truss.n_modules == 10


@pytest.mark.parametrize(("name", "value", "reason"), [
    ("command_source", "bogus", "not one of"), ("publish_every", 0, ">= 1"), ("out_of_range", "maybe", "not one of"),
    ("tendon_speed", -1.0, ">= 0"), ("frame_id", "", "must not be empty"), ("rate_factor", True, "expected a number"),
    ("publish_every", 2.5, "expected an integer"), ("start_paused", "yes", "expected true or false"),
    ("rate_factor", "fast", "expected a number"), ("tension_scale", 0.0, "> 0"), ("marker_rate_hz", math.inf, "finite")])
def test_bad_parameters_raise(h: Harness, gripper, name: str, value, reason: str) -> None:
    with pytest.raises(ValueError, match=f"parameter {name}: .*{reason}"):
        make_node(h, gripper, **{name: value})


def test_ints_are_accepted_for_doubles(h: Harness, gripper) -> None:
    node = make_node(h, gripper, rate_factor=2, tension_scale=3)
    assert node.rate_factor == 2.0 and isinstance(node.p["tension_scale"], float)


def test_wrong_type_at_run_time_is_refused_and_the_node_keeps_stepping(h: Harness, gripper) -> None:
    node = make_node(h, gripper, rate_factor=4.0)
    results = node.set_parameters([Parameter("rate_factor", value="fast")])
    assert not results[0].successful and "expected a number, got string 'fast'" in results[0].reason
    assert not node.set_parameters([Parameter("rate_factor", value=-2.0)])[0].successful
    assert node.rate_factor == 4.0 and node.get_parameter("rate_factor").value == 4.0
    steps = node.clock_steps
    h.spin_until(lambda: node.clock_steps > steps + 3, what="still stepping")
    assert node.set_parameters([Parameter("rate_factor", value=2)])[0].successful
    assert node.rate_factor == 2.0


def test_an_exception_in_a_callback_does_not_end_the_node(h: Harness, gripper, monkeypatch) -> None:
    box = listen_all(h)
    node = make_node(h, gripper)

    def broken(*_args) -> None:
        raise RuntimeError("boom")

    monkeypatch.setattr(node.stage, "command", broken)       # the /tendon_cmd callback raises
    h.publish("/tendon_cmd", TendonCommand(names=["close"], lengths=[0.05]))
    h.spin_for(0.3)                                           # the executor survives it
    monkeypatch.undo()
    steps = node.clock_steps
    h.spin_until(lambda: node.clock_steps > steps + 2, what="still stepping")
    h.publish("/tendon_cmd", TendonCommand(names=["close"], lengths=[0.05]))
    h.spin_until(lambda: box["status"], what="a status after the failure")
    assert box["status"][-1].accepted


def test_publish_every_and_marker_rate(h: Harness, gripper) -> None:
    box = listen_all(h)
    node = make_node(h, gripper, publish_every=5, marker_rate_hz=0.0)
    h.spin_until(lambda: node.clock_steps >= 50, what="50 steps")
    h.spin_for(0.2)
    node.paused = True
    stamps = [round(t_of(m.header.stamp) / gripper.params.dt) for m in box["vertices"]]
    assert stamps[0] == 0 and all(s % 5 == 0 for s in stamps)
    assert len(box["markers"]) == len(box["vertices"])      # marker_rate_hz 0: with every publish


# -------------------------------------------------------------------- commands (stage)
def test_tendon_cmd_moves_the_truss(h: Harness, gripper) -> None:
    box = listen_all(h)
    node = make_node(h, gripper, tendon_speed=0.2)
    h.spin_until(lambda: len(box["vertices"]) > 2, what="first state")
    q_before = pointcloud2_xyz(box["vertices"][-1])
    h.publish("/tendon_cmd", TendonCommand(names=["close"], lengths=[0.03]))
    h.spin_until(lambda: box["status"], what="status")
    assert box["status"][0].accepted and list(box["status"][0].names) == ["close"]
    h.spin_until(lambda: box["state"][-1].max_lengths[0] == pytest.approx(0.03), what="ramp to 0.03")
    ramp = [m.max_lengths[0] for m in box["state"]]
    dl = np.abs(np.diff(ramp))
    assert dl.max() <= 0.2 * gripper.params.dt + 1e-9        # ramped at tendon_speed (sim time)
    h.spin_until(lambda: node.sim.tendon_tensions()[0] > 0, what="tendon taut")
    h.spin_for(0.3)
    moved = np.abs(pointcloud2_xyz(box["vertices"][-1]) - q_before).max()
    assert moved > 1e-3, moved


BAD_COMMANDS = [
    ("nan", ["close"], [math.nan], "non-finite"),
    ("inf", ["close", "open"], [0.05, math.inf], "non-finite"),
    ("negative", ["close"], [-0.05], "negative"),
    ("unknown", ["close", "bogus"], [0.05, 0.05], "unknown tendon"),
    ("mismatch", ["close", "open"], [0.05], "size mismatch"),
    ("empty", [], [], "empty command"),
    ("out_of_range", ["open"], [5.0], "out of range"),
]


def test_bad_commands_rejected_node_keeps_running(h: Harness, gripper) -> None:
    box = listen_all(h)
    node = make_node(h, gripper)
    h.spin_until(lambda: node.clock_steps > 2, what="running")
    initial = node.sim.tendon_max_lengths()
    for k, (_label, names, lengths, _fragment) in enumerate(BAD_COMMANDS):
        h.publish("/tendon_cmd", TendonCommand(names=names, lengths=lengths))
        h.spin_until(lambda k=k: len(box["status"]) > k, what=f"status {k}")
    for status, (label, _n, _l, fragment) in zip(box["status"], BAD_COMMANDS, strict=True):
        assert not status.accepted, label
        assert fragment in status.reason, (label, status.reason)
    steps = node.clock_steps
    h.spin_for(0.2)
    assert node.clock_steps > steps                          # still stepping
    np.testing.assert_array_equal(node.sim.tendon_max_lengths(), initial)
    h.publish("/tendon_cmd", TendonCommand(names=["open"], lengths=[0.1]))
    h.spin_until(lambda: len(box["status"]) > len(BAD_COMMANDS), what="good status")
    assert box["status"][-1].accepted and box["status"][-1].reason == ""
    h.spin_until(lambda: node.sim.tendon_max_lengths()[1] == pytest.approx(0.1), what="good command applied")
    assert (node.stage.accepted, node.stage.rejected) == (1, len(BAD_COMMANDS))


def test_out_of_range_clamp_mode(h: Harness, gripper) -> None:
    box = listen_all(h)
    node = make_node(h, gripper, out_of_range="clamp", tendon_speed=0.0)
    h.publish("/tendon_cmd", TendonCommand(names=["open"], lengths=[5.0]))
    h.spin_until(lambda: box["status"], what="status")
    assert box["status"][0].accepted and "clamped" in box["status"][0].reason
    h.spin_until(lambda: node.sim.tendon_max_lengths()[1] == pytest.approx(0.2), what="clamped to max")


def test_follows_tendon_setpoint_when_configured(h: Harness, gripper) -> None:
    box = listen_all(h)
    node = make_node(h, gripper, command_source="tendon_setpoint")
    assert node.count_subscribers("/tendon_cmd") == 0 or not any(
        i.node_name == "sim_node" for i in node.get_subscriptions_info_by_topic("/tendon_cmd"))
    h.publish("/tendon_setpoint", TendonCommand(names=["close"], lengths=[0.04]))
    h.spin_until(lambda: node.sim.tendon_max_lengths()[0] == pytest.approx(0.04), what="setpoint applied")
    h.publish("/tendon_setpoint", TendonCommand(names=["close"], lengths=[math.nan]))   # ignored
    h.publish("/tendon_setpoint", TendonCommand(names=["close"], lengths=[1.0]))        # clipped
    h.spin_until(lambda: node.sim.tendon_max_lengths()[0] == pytest.approx(0.15), what="clipped")
    assert box["status"] == []


def _setpoint(length: float, stamp_ns: int) -> TendonCommand:
    msg = TendonCommand(names=["close"], lengths=[length])
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    return msg


def test_setpoint_timeout_holds_the_run_while_the_setpoints_are_old(h: Harness, gripper, monkeypatch) -> None:
    dt_ns = round(gripper.params.dt * 1e9)
    timeout_ns = 10 * dt_ns
    node = make_node(h, gripper, command_source="tendon_setpoint", setpoint_timeout=timeout_ns * 1e-9)
    received: list[int] = []                                   # the simulation clock at each receipt
    apply = node.sim.set_tendon_lengths                        # what _on_setpoint calls with each setpoint
    monkeypatch.setattr(node.sim, "set_tendon_lengths", lambda lengths: (received.append(node.clock_ns), apply(lengths)))
    h.spin_until(lambda: node.clock_steps > 2, what="running before any setpoint (nothing to wait for)")
    h.publish("/tendon_setpoint", _setpoint(0.1, 0))           # unstamped: never holds, connects
    h.spin_until(lambda: bool(received), what="the first setpoint")
    stamp = node.clock_ns
    h.publish("/tendon_setpoint", _setpoint(0.1, stamp))
    h.spin_until(lambda: node.waiting_for_setpoint(), what="the hold")
    held = node.clock_steps
    h.spin_for(0.3)                                            # 24 steps at rate factor 4
    assert node.clock_steps == held
    # it held at the first step past stamp + timeout (or at once, had the setpoint come later)
    expected = max(stamp + timeout_ns, received[-1])
    assert expected < node.clock_ns <= expected + dt_ns
    h.publish("/tendon_setpoint", _setpoint(0.09, node.clock_ns))   # a fresh setpoint releases it
    h.spin_until(lambda: node.clock_steps >= held + 3, what="resumed")
    assert node.sim.tendon_max_lengths()[0] <= 0.1


def test_setpoint_stamps_that_are_not_sim_time_never_hold(h: Harness, gripper) -> None:
    node = make_node(h, gripper, command_source="tendon_setpoint", setpoint_timeout=2 * gripper.params.dt)
    h.spin_until(lambda: node.clock_steps > 2, what="running")
    wall_ns = time.time_ns()                                   # a source on wall time
    h.publish("/tendon_setpoint", _setpoint(0.1, wall_ns))
    h.publish("/tendon_setpoint", _setpoint(0.1, 0))           # unstamped
    h.spin_until(lambda: node.sim.tendon_max_lengths()[0] == pytest.approx(0.1), what="setpoint applied")
    steps = node.clock_steps
    h.spin_until(lambda: node.clock_steps > steps + 10, what="running on, never held")
    assert not node.waiting_for_setpoint()


# ------------------------------------------------------------------------------ services
def test_pause_and_resume(h: Harness, gripper) -> None:
    node = make_node(h, gripper)
    h.spin_until(lambda: node.clock_steps > 3, what="running")
    resp = h.call(SetBool, "/sim_node/pause", SetBool.Request(data=True))
    assert resp.success and "paused" in resp.message
    steps = node.clock_steps
    h.spin_for(0.3)
    assert node.clock_steps == steps
    resp = h.call(SetBool, "/sim_node/pause", SetBool.Request(data=False))
    assert resp.success and "running" in resp.message
    h.spin_until(lambda: node.clock_steps > steps + 3, what="resumed")


def test_start_paused(h: Harness, gripper) -> None:
    box = listen_all(h)
    node = make_node(h, gripper, start_paused=True)
    h.spin_until(lambda: box["state"], what="state while paused")
    h.spin_for(0.2)
    assert node.clock_steps == 0 and node.paused


def test_reset_restores_the_initial_state(h: Harness, gripper) -> None:
    box = listen_all(h)
    node = make_node(h, gripper, tendon_speed=0.0)
    h.spin_until(lambda: node.clock_steps > 1, what="running")
    h.publish("/tendon_cmd", TendonCommand(names=["close"], lengths=[0.03]))
    h.spin_until(lambda: node.sim.tendon_tensions()[0] > 0 and node.clock_steps > 20, what="contracted")
    node.paused = True
    clock_before = node.clock_ns
    resp = h.call(Trigger, "/sim_node/reset", Trigger.Request())
    assert resp.success and "reset" in resp.message
    assert node.sim.steps == 0 and node.sim.time == 0.0
    np.testing.assert_allclose(node.sim.tendon_max_lengths(), [t.length for t in gripper.truss.tendons])
    assert node.clock_ns == clock_before                       # /clock never runs backwards
    initial = [t.length for t in gripper.truss.tendons]
    h.spin_until(lambda: np.allclose(box["state"][-1].max_lengths, initial), what="state after reset")


def test_divergence_pauses_and_reset_recovers(h: Harness, gripper, monkeypatch) -> None:
    node = make_node(h, gripper)
    h.spin_until(lambda: node.clock_steps > 1, what="running")

    def explode() -> None:
        raise SimulationDiverged("step 3: non-finite vertex positions")

    monkeypatch.setattr(node.sim, "step", explode)
    h.spin_until(lambda: node.paused, what="pause after divergence")
    assert "non-finite" in node.diverged
    h.spin_for(0.2)                                            # node keeps spinning
    monkeypatch.undo()
    resp = h.call(Trigger, "/sim_node/reset", Trigger.Request())
    assert resp.success and "resumed" in resp.message and not node.paused
    steps = node.clock_steps
    h.spin_until(lambda: node.clock_steps > steps + 2, what="running again")


# ------------------------------------------------------------------------------ timing
def test_rate_factor_paces_simulation_time(h: Harness, gripper) -> None:
    node = make_node(h, gripper, rate_factor=2.0)
    h.spin_until(lambda: node.clock_steps > 0, what="first step")
    s0, w0 = node.clock_steps, time.monotonic()
    h.spin_for(1.5)
    rtf = (node.clock_steps - s0) * gripper.params.dt / (time.monotonic() - w0)
    assert 1.6 < rtf < 2.2, rtf


def test_rate_factor_can_change_at_runtime(h: Harness, gripper) -> None:
    node = make_node(h, gripper, rate_factor=1.0)
    node.set_parameters([Parameter("rate_factor", value=4.0)])
    assert node.rate_factor == 4.0
    h.spin_for(0.2)
    s0, w0 = node.clock_steps, time.monotonic()
    h.spin_for(1.0)
    rtf = (node.clock_steps - s0) * gripper.params.dt / (time.monotonic() - w0)
    assert 3.0 < rtf < 4.4, rtf


def test_ring_real_time_factor_and_publish_share(h: Harness, capsys) -> None:
    """The 31-module ring as fast as it goes, once settled (its first step at 1 g takes the
    iteration cap): achievable RTF >> 1; publishing (vertices, tendon state and clock every
    step, markers at 10 Hz) no more than the step and a few ms. Best of up to three 2 s stats periods
    after the first: on a 2-core machine shared with other jobs the DDS threads' wake-ups land
    in the publish time of a single period."""
    ring = load_scenario("ring")
    node = make_node(h, ring, stats_period=2.0, rate_factor=0.0)
    listen_all(h)                                               # subscribers make publish real
    h.spin_until(lambda: bool(node.last_stats), timeout=30.0, what="the first stats period")
    periods: list[dict[str, float]] = [node.last_stats]         # the settling period: not measured
    for _ in range(3):
        h.spin_until(lambda: bool(node.last_stats) and node.last_stats is not (periods[-1] if periods else None),
                     timeout=30.0, what="a stats period")
        periods.append(node.last_stats)
        if periods[-1]["publish_ms"] < 0.5 * periods[-1]["step_ms"]:
            break
    periods = periods[1:]
    stats = min(periods, key=lambda s: s["publish_ms"] / s["step_ms"])
    with capsys.disabled():
        print(f"\nring31 sim_node: RTF {stats['rtf']:.1f}, achievable {stats['achievable_rtf']:.1f}, step "
              f"{stats['step_ms']:.2f} ms, publish {stats['publish_ms']:.2f} ms per step ({stats['steps']:.0f} steps; "
              f"best of {len(periods)} periods)")
    assert stats["achievable_rtf"] > 2.0
    assert stats["rtf"] > 1.0  # unthrottled, it runs ahead of real time
    # at rest a step reuses its factorization (~2 ms): publishing then costs about as much as
    # stepping, so it is bounded against the step plus a fixed share, not a fraction of it
    assert stats["publish_ms"] < stats["step_ms"] + 5.0


# ------------------------------------------------------------------------ shipped config
REPO = Path(__file__).resolve().parents[1]


def test_params_file_example_is_accepted(h: Harness, gripper) -> None:
    """config/sim_node.yaml through --params-file: every key is a declared parameter."""
    import yaml

    path = REPO / "config" / "sim_node.yaml"
    values = yaml.safe_load(path.read_text())["sim_node"]["ros__parameters"]
    assert set(values) <= set(PARAMETERS)
    node = h.add(SimNode(scenario=gripper, context=h.ctx, cli_args=["--ros-args", "--params-file", str(path)]))
    for name, value in values.items():
        assert node.get_parameter(name).value == value, name


def test_rviz_config_shows_the_nodes_topics_in_world() -> None:
    import yaml

    rviz = yaml.safe_load((REPO / "config" / "trussbot.rviz").read_text())
    manager = rviz["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == "world"
    topics = {d["Class"]: d["Topic"]["Value"] for d in manager["Displays"] if "Topic" in d}
    assert topics == {"rviz_default_plugins/MarkerArray": "/truss/markers",
                      "rviz_default_plugins/PointCloud2": "/truss/vertices"}
    namespaces = next(d for d in manager["Displays"] if d["Class"].endswith("MarkerArray"))["Namespaces"]
    assert set(namespaces) == {"edges", "faces", "tendons"}


def test_sim_node_process_alone_follows_tendon_cmd(h: Harness, ros_env) -> None:
    """The entry point as its own process (params file + overrides), over localhost DDS: a
    TendonCommand on /tendon_cmd moves the truss; SIGINT ends it cleanly."""
    import signal
    import subprocess
    import sys

    state = h.listen(TendonState, "/tendon_state")
    proc = subprocess.Popen(
        [sys.executable, "-m", "trussbot_ros.sim_node", "--ros-args", "--params-file",
         str(REPO / "config" / "sim_node.yaml"), "-p", "config:=gripper", "-p", "rate_factor:=4.0"],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    try:
        h.spin_until(lambda: len(state) > 3, timeout=60.0, what="sim_node process state")
        h.publish("/tendon_cmd", TendonCommand(names=["close"], lengths=[0.03]))
        h.spin_until(lambda: state[-1].max_lengths[0] == pytest.approx(0.03), timeout=20.0, what="contraction")
        h.spin_until(lambda: state[-1].tensions[0] > 0.0, timeout=20.0, what="tendon taut")
        proc.send_signal(signal.SIGINT)
        output, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, output.decode(errors="replace")
    assert b"gripper" in output
