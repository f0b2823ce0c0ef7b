"""The nodes as a new ROS user meets them: real node processes (sim_node in /robot1,
actuation_node in /robot2, both on the gripper) driven by an outside rclpy client over localhost
DDS — namespaced topics, 300 commands at 1 kHz (fuzzed: valid, invalid, huge, NaN) each answered
by a CommandStatus, a 100 kB tendon name answered with a short reason and a short log, a
wrong-type run-time parameter refused while the node keeps running, and a clean SIGINT."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ros_harness import Harness

N_BURST = 300
RATE_HZ = 1000.0


class Client(Harness):
    """The test harness on a Context of its own (an outside client, not the test's): its probe
    node is ``node``; spinning and service calls as in :class:`ros_harness.Harness`."""

    def __init__(self) -> None:
        import rclpy

        ctx = rclpy.Context()
        rclpy.init(context=ctx)
        super().__init__(ctx)
        self.node = self.probe

    def close(self) -> None:
        import rclpy

        super().close()
        rclpy.try_shutdown(context=self.ctx)


class Proc:
    def __init__(self, argv: list[str], log: Path, env: dict[str, str]) -> None:
        self.log = log
        with log.open("wb") as out:
            self.proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


@pytest.fixture(scope="module")
def robots(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    import os

    tmp = tmp_path_factory.mktemp("robots")
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    common = ["-p", "config:=gripper", "--log-level", "info"]
    sim = Proc([sys.executable, "-m", "trussbot_ros.sim_node", "--ros-args", "-r", "__ns:=/robot1", *common,
                "-p", "rate_factor:=4.0", "-p", "stats_period:=0.0"], tmp / "sim_node.log", env)
    act = Proc([sys.executable, "-m", "trussbot_ros.actuation_node", "--ros-args", "-r", "__ns:=/robot2", *common,
                "-p", "rate_hz:=20.0"], tmp / "actuation_node.log", env)
    client = Client()
    try:
        yield {"sim": sim, "act": act, "client": client}
    finally:
        client.close()
        codes = {"sim_node": sim.stop(), "actuation_node": act.stop()}
        assert codes == {"sim_node": 0, "actuation_node": 0}, (codes, sim.log.read_text()[-2000:])


def _status_box(client: Client, topic: str) -> list[Any]:
    from trussbot_msgs.msg import CommandStatus

    from trussbot_ros.node_common import COMMAND_DEPTH, reliable

    box: list[Any] = []
    client.node.create_subscription(CommandStatus, topic, box.append, reliable(COMMAND_DEPTH))
    return box


def _publisher(client: Client, topic: str) -> Any:
    from trussbot_msgs.msg import TendonCommand

    from trussbot_ros.node_common import COMMAND_DEPTH, reliable

    pub = client.node.create_publisher(TendonCommand, topic, reliable(COMMAND_DEPTH))
    client.spin_until(lambda: pub.get_subscription_count() > 0, 60.0, f"a subscriber on {topic}")
    return pub


def fuzzed_commands(n: int, seed: int = 11) -> list[tuple[list[str], list[float], bool]]:
    """(names, lengths, valid) for the gripper's tendons close/open (limits [0.02, 0.15] and
    [0.04, 0.2] m): about half valid, the rest every kind of bad input."""
    rng = np.random.default_rng(seed)
    bad_names = ["", "bogus", "close ", "x" * 5000, "ü\u0000\n", "open\u202e"]
    out = []
    for k in range(n):
        kind = k % 8
        if kind < 4:
            names = ["close", "open"][: 1 + k % 2]
            out.append((names, [float(rng.uniform(0.05, 0.14)) for _ in names], True))
        elif kind == 4:
            out.append((["close"], [float(rng.choice([math.nan, math.inf, -math.inf, -0.01, 7.0, 1e300]))], False))
        elif kind == 5:
            out.append(([bad_names[k % len(bad_names)]], [0.05], False))
        elif kind == 6:
            out.append((["close", "close"], [0.05, 0.06], False))
        else:
            out.append((["close", "open"], [0.05], False))
    return out


def burst(client: Client, pub: Any, commands: list[tuple[list[str], list[float], bool]]) -> float:
    """Publish at RATE_HZ (busy-waiting between messages); returns the achieved rate."""
    from trussbot_msgs.msg import TendonCommand

    t0 = time.perf_counter()
    for k, (names, lengths, _valid) in enumerate(commands):
        while time.perf_counter() < t0 + k / RATE_HZ:
            pass
        pub.publish(TendonCommand(names=names, lengths=lengths))
    return len(commands) / max(time.perf_counter() - t0, 1e-9)


def test_topics_move_with_the_namespace(robots: dict[str, Any]) -> None:
    client: Client = robots["client"]
    expected_pub = {"/robot1/truss/vertices", "/robot1/truss/markers", "/robot1/tendon_state",
                    "/robot1/tendon_cmd_status", "/robot2/tendon_setpoint", "/robot2/tendon_cmd_status"}

    def graph() -> set[str]:
        return {name for name, _types in client.node.get_topic_names_and_types()}

    client.spin_until(lambda: expected_pub <= graph(), 60.0, "the namespaced topics")
    topics = graph()
    assert "/clock" in topics                                   # ROS time stays global
    assert not {"/truss/vertices", "/tendon_state", "/tendon_cmd", "/tendon_cmd_status", "/tendon_setpoint"} & topics
    wanted = ("/robot1/tendon_cmd", "/robot2/tendon_cmd", "/robot2/tendon_state")
    client.spin_until(lambda: all(client.node.get_subscriptions_info_by_topic(t) for t in wanted), 30.0,
                      "the namespaced subscriptions")
    assert not client.node.get_subscriptions_info_by_topic("/tendon_cmd")
    services = {"/robot1/sim_node/reset", "/robot1/sim_node/pause", "/robot2/actuation_node/set_parameters"}
    client.spin_until(lambda: services <= {n for n, _t in client.node.get_service_names_and_types()}, 30.0,
                      "the namespaced services")


@pytest.mark.parametrize("robot", ["/robot1", "/robot2"], ids=["sim_node", "actuation_node"])
def test_every_command_of_a_1khz_fuzzed_burst_gets_a_status(robots: dict[str, Any], robot: str,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    client: Client = robots["client"]
    statuses = _status_box(client, f"{robot}/tendon_cmd_status")
    pub = _publisher(client, f"{robot}/tendon_cmd")
    client.spin_for(0.3)                                        # the status subscription matched too
    commands = fuzzed_commands(N_BURST)
    rate = burst(client, pub, commands)
    deadline = time.monotonic() + 30.0
    while len(statuses) < N_BURST and time.monotonic() < deadline:
        client.executor.spin_once(timeout_sec=0.01)
    client.spin_for(0.3)
    with capsys.disabled():
        print(f"\n{robot}: {len(statuses)} statuses for {N_BURST} commands sent at {rate:.0f} Hz")
    assert len(statuses) == N_BURST
    assert [s.accepted for s in statuses] == [valid for _n, _l, valid in commands]
    assert all(len(s.reason) <= 200 for s in statuses)
    assert robots["sim"].alive() and robots["act"].alive()


def test_no_nan_in_the_simulated_state_after_the_fuzz(robots: dict[str, Any]) -> None:
    from trussbot_msgs.msg import TendonState

    client: Client = robots["client"]
    states: list[Any] = []
    client.node.create_subscription(TendonState, "/robot1/tendon_state", states.append, 10)
    client.spin_until(lambda: len(states) > 3, 30.0, "tendon state")
    for s in states:
        assert np.all(np.isfinite(s.max_lengths)) and np.all(np.isfinite(s.lengths)) and np.all(np.isfinite(s.tensions))
        assert min(s.max_lengths) >= 0.02 and max(s.max_lengths) <= 0.2


@pytest.mark.parametrize("robot", ["/robot1", "/robot2"], ids=["sim_node", "actuation_node"])
def test_a_100kB_name_gets_a_short_reason_and_a_short_log(robots: dict[str, Any], robot: str) -> None:
    from trussbot_msgs.msg import TendonCommand

    client: Client = robots["client"]
    proc: Proc = robots["sim" if robot == "/robot1" else "act"]
    statuses = _status_box(client, f"{robot}/tendon_cmd_status")
    pub = _publisher(client, f"{robot}/tendon_cmd")
    client.spin_for(0.3)
    log_before = proc.log.stat().st_size
    huge = "n" * 100_000
    for _ in range(20):
        pub.publish(TendonCommand(names=[huge, "close"], lengths=[0.05, 0.05]))
    client.spin_until(lambda: len(statuses) >= 20, 30.0, "20 statuses")
    assert all(not s.accepted for s in statuses)
    assert all(len(s.reason) <= 200 for s in statuses), max(len(s.reason) for s in statuses)
    assert "unknown tendon" in statuses[0].reason and "100000 chars" in statuses[0].reason
    client.spin_for(0.5)
    grown = proc.log.stat().st_size - log_before
    assert grown < 2_000, grown                                 # 20 rejections: one throttled line


def test_a_string_for_rate_factor_is_refused_and_the_node_keeps_running(robots: dict[str, Any]) -> None:
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    client: Client = robots["client"]

    def set_rate(value: ParameterValue) -> Any:
        request = SetParameters.Request(parameters=[Parameter(name="rate_factor", value=value)])
        return client.call(SetParameters, "/robot1/sim_node/set_parameters", request, timeout=20.0).results[0]

    for bad in (ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="fast"),
                ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=True),
                ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=-1.0)):
        result = set_rate(bad)
        assert not result.successful and "rate_factor" in result.reason, result.reason
    assert "expected a number, got string 'fast'" in set_rate(
        ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="fast")).reason
    client.spin_for(0.5)
    assert robots["sim"].alive()
    ok = set_rate(ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=2))
    assert ok.successful, ok.reason
    read_only = client.call(SetParameters, "/robot1/sim_node/set_parameters", SetParameters.Request(parameters=[
        Parameter(name="frame_id", value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="x"))]), timeout=20.0)
    assert not read_only.results[0].successful
    assert robots["sim"].alive()
