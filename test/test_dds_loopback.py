"""Issue 15: the project's ROS processes bind only loopback, measured from their sockets.

The main job's nodes (sim_node, actuation_node, gait_node, bag_recorder) are started as the
scripts start them -- the console scripts in the venv's bin/, with the environment that
``scripts/env.sh`` exports -- and every UDP/TCP socket they hold is read from /proc
(test/sockets.py). With the default ``TRUSSBOT_DDS=loopback`` none may be bound to anything
but 127.0.0.1, and a client on this machine still receives every topic. The same node in mode
``localhost`` (ROS's LOCALHOST range, no profile) is the control: it does bind 0.0.0.0, so the
check can fail and it is the profile that makes the difference.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from trussbot_ros import dds_env
from trussbot_ros.proc_sockets import BoundSocket, bound_sockets, non_loopback, process_tree_sockets

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
PROFILE = ROOT / "config" / "dds_localhost.xml"


def scripts_env(base: dict[str, str], **extra: str) -> dict[str, str]:
    """The environment ``source scripts/env.sh`` leaves, started from a user's shell ``base``
    that has none of the DDS variables set the project's way (LOCALHOST, no profile)."""
    shell = {k: v for k, v in base.items() if k not in dds_env.MANAGED}
    shell["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    shell.update(extra)
    out = subprocess.run(["bash", "-c", "source scripts/env.sh >/dev/null && env -0"], cwd=ROOT, env=shell,
                         capture_output=True, timeout=300, check=True).stdout
    env = dict(item.split("=", 1) for item in out.decode().split("\0") if "=" in item)
    env["PYTHONUNBUFFERED"] = "1"
    return env


@pytest.fixture
def start(tmp_path: Path) -> Iterator[Callable[..., subprocess.Popen[bytes]]]:
    procs: list[subprocess.Popen[bytes]] = []

    def _start(name: str, args: list[str], env: dict[str, str]) -> subprocess.Popen[bytes]:
        log = (tmp_path / f"{name}.log").open("wb")
        proc = subprocess.Popen([str(BIN / name), "--ros-args", *args], stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env=env, start_new_session=True)
        log.close()
        procs.append(proc)
        return proc

    yield _start
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    for proc in procs:
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _spin_until(executor: Any, predicate: Callable[[], bool], timeout: float, what: str,
                procs: dict[str, subprocess.Popen[bytes]], logs: Path) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        for name, proc in procs.items():
            if proc.poll() is not None:
                log = (logs / f"{name}.log").read_text(errors="replace")[-2000:]
                pytest.fail(f"{name} exited with {proc.returncode} while waiting for {what}:\n{log}")
        assert time.monotonic() < deadline, f"timed out after {timeout} s waiting for {what}"
        executor.spin_once(timeout_sec=0.05)


def test_scripts_env_selects_the_loopback_profile(ros_env: dict[str, str]) -> None:
    env = scripts_env(ros_env)
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(PROFILE)
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"
    assert "ROS_STATIC_PEERS" not in env
    lan = scripts_env(ros_env, TRUSSBOT_DDS="localhost")
    assert "FASTRTPS_DEFAULT_PROFILES_FILE" not in lan and lan["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


def test_main_job_nodes_bind_only_loopback_and_serve_every_topic(
        ros_env: dict[str, str], rclpy_context: Any, start: Callable[..., subprocess.Popen[bytes]],
        tmp_path: Path) -> None:
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import PointCloud2
    from trussbot_msgs.msg import CommandStatus, GaitStatus, TendonCommand, TendonState
    from visualization_msgs.msg import MarkerArray

    env = scripts_env(ros_env)
    assert env["ROS_DOMAIN_ID"] == ros_env["ROS_DOMAIN_ID"]
    bag = tmp_path / "bag"
    procs = {
        "sim_node": start("sim_node", ["-p", "config:=ring", "-p", "rate_factor:=2.0",
                                       "-p", "command_source:=tendon_setpoint", "-p", "stats_period:=0.0"], env),
        "actuation_node": start("actuation_node", ["-p", "config:=ring"], env),
        "gait_node": start("gait_node", ["-p", "config:=ring", "-p", "step_duration:=0.5"], env),
        "bag_recorder": start("bag_recorder", ["-p", f"output:={bag}", "-p", "discovery_period:=0.2",
                                               "-p", "topics:=[/truss/vertices,/tendon_state,/tendon_cmd]"], env),
    }

    # the outside client: an rclpy node in this process (same loopback profile, from conftest)
    probe = Node("dds_probe", context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(probe)
    topics = {"/truss/vertices": PointCloud2, "/truss/markers": MarkerArray, "/tendon_state": TendonState,
              "/clock": Clock, "/tendon_setpoint": TendonCommand, "/tendon_cmd_status": CommandStatus,
              "/tendon_cmd": TendonCommand, "/gait_status": GaitStatus}
    got: dict[str, int] = dict.fromkeys(topics, 0)

    def counter(topic: str) -> Callable[[Any], None]:
        def cb(_msg: Any) -> None:
            got[topic] += 1
        return cb

    for topic, msg_type in topics.items():
        probe.create_subscription(msg_type, topic, counter(topic), 10)
    try:
        _spin_until(executor, lambda: all(got.values()), 90.0,
                    f"every topic (missing: {[t for t, n in got.items() if not n]})", procs, tmp_path)
        # the recorder subscribes once it sees each topic's publisher (every 0.2 s): wait until the
        # graph shows its three subscriptions, then for 40 more vertex states (1 s of the sim at
        # 2x real time) so that the sim's writer has matched its reader and it has recorded some
        recorded = ("/truss/vertices", "/tendon_state", "/tendon_cmd")
        _spin_until(executor, lambda: all(any(i.node_name == "bag_recorder" for i in probe.get_subscriptions_info_by_topic(t))
                                          for t in recorded), 60.0, "bag_recorder to subscribe", procs, tmp_path)
        seen = got["/truss/vertices"]
        _spin_until(executor, lambda: got["/truss/vertices"] >= seen + 40, 60.0, "40 more vertex states", procs, tmp_path)
        sockets = {name: process_tree_sockets(proc.pid) for name, proc in procs.items()}
        sockets["test process (probe)"] = bound_sockets(os.getpid())
    finally:
        executor.shutdown()
        probe.destroy_node()

    report = "\n".join(f"  {name}: {', '.join(map(str, s))}" for name, s in sockets.items())
    print(f"\nsockets with TRUSSBOT_DDS=loopback:\n{report}")
    for name, s in sockets.items():
        assert any(x.proto == "udp" for x in s), f"{name}: no UDP socket found at all (reader broken?)"
        assert not non_loopback(s), f"{name} binds beyond loopback: {[str(x) for x in non_loopback(s)]}"

    for proc in procs.values():
        proc.send_signal(signal.SIGINT)
    for name, proc in procs.items():
        assert proc.wait(timeout=30) == 0, f"{name} exit code {proc.returncode}"
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts.get("/truss/vertices", 0) > 0 and counts.get("/tendon_cmd", 0) > 0, counts


def test_control_localhost_range_without_profile_binds_all_interfaces(
        ros_env: dict[str, str], start: Callable[..., subprocess.Popen[bytes]], tmp_path: Path) -> None:
    """What the profile fixes: ROS's LOCALHOST range alone leaves sockets on 0.0.0.0."""
    env = scripts_env(ros_env, TRUSSBOT_DDS="localhost")
    proc = start("sim_node", ["-p", "start_paused:=true", "-p", "stats_period:=0.0"], env)
    deadline = time.monotonic() + 60
    sockets: list[BoundSocket] = []
    while time.monotonic() < deadline and len(sockets) < 4:
        assert proc.poll() is None, (tmp_path / "sim_node.log").read_text()
        time.sleep(0.5)
        sockets = process_tree_sockets(proc.pid)
    print(f"\nsim_node sockets with TRUSSBOT_DDS=localhost: {', '.join(map(str, sockets))}")
    assert any(s.address == "0.0.0.0" for s in non_loopback(sockets)), [str(s) for s in sockets]


def test_bad_dds_settings_are_one_line_errors(ros_env: dict[str, str], tmp_path: Path) -> None:
    base = {k: v for k, v in ros_env.items() if k not in dds_env.MANAGED}
    broken = tmp_path / "broken.xml"
    broken.write_text("<dds><profiles>")
    cases = {"TRUSSBOT_DDS": ("wan", "TRUSSBOT_DDS='wan': allowed loopback | localhost | lan"),
             "TRUSSBOT_DDS_PROFILE": (str(tmp_path / "none.xml"), "no such file"),
             "RMW_IMPLEMENTATION": ("rmw_cyclonedds_cpp", "needs Fast DDS")}
    for var, (value, message) in cases.items():
        r = subprocess.run([sys.executable, "-m", "trussbot_ros.dds_env"], env={**base, var: value},
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and message in r.stderr and len(r.stderr.strip().splitlines()) == 1, (var, r.stderr)
    with pytest.raises(dds_env.DdsConfigError, match="not readable XML"):
        dds_env.dds_environment({"TRUSSBOT_DDS_PROFILE": str(broken)})
    no_default = tmp_path / "plain.xml"
    no_default.write_text('<dds><profiles><participant profile_name="x"/></profiles></dds>')
    with pytest.raises(dds_env.DdsConfigError, match="is_default_profile"):
        dds_env.dds_environment({"TRUSSBOT_DDS_PROFILE": str(no_default)})
    # Fast DDS's own parser is stricter than XML: it ignores this profile (and would fall back to
    # multicast on every interface); and a profile without the interface list binds 0.0.0.0
    text = PROFILE.read_text()
    empty = tmp_path / "empty_list.xml"
    empty.write_text(text.replace("<initialPeersList>", "<metatrafficMulticastLocatorList/>\n<initialPeersList>"))
    with pytest.raises(dds_env.DdsConfigError, match=r"Fast DDS does not load it: .*metatrafficMulticastLocatorList"):
        dds_env.verify_profile(empty)
    open_udp = tmp_path / "no_whitelist.xml"
    start, end = text.index("<interfaceWhiteList>"), text.index("</interfaceWhiteList>") + len("</interfaceWhiteList>")
    open_udp.write_text(text[:start] + text[end:])
    with pytest.raises(dds_env.DdsConfigError, match=r"still binds beyond loopback: udp 0\.0\.0\.0:"):
        dds_env.verify_profile(open_udp)
    dds_env.verify_profile(PROFILE)  # the shipped one passes
    # OFF (in-process tests) is kept; lan drops the project's profile
    assert dds_env.dds_environment({"ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF"})["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "OFF"
    lan = dds_env.dds_environment({"TRUSSBOT_DDS": "lan", "FASTRTPS_DEFAULT_PROFILES_FILE": str(PROFILE),
                                   "ROS_STATIC_PEERS": "peer.invalid"})
    assert lan["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET" and "FASTRTPS_DEFAULT_PROFILES_FILE" not in lan
    assert "ROS_STATIC_PEERS" not in lan
