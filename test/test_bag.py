"""Bags: trussbot_ros.offline_bag (offline writer through rosbags) and the bag_recorder node stopped by
SIGTERM / SIGINT as a subprocess. Every bag is read back with rosbags AND the mcap reader."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from trussbot_core.config import load_scenario
from trussbot_core.integrator import Simulator
from trussbot_ros import offline_bag as tbag
from trussbot_ros.conversions import pointcloud2_xyz


def read_rosbags(path: Path) -> dict[str, list]:
    from rosbags.highlevel import AnyReader

    out: dict[str, list] = {}
    with AnyReader([path], default_typestore=tbag.typestore()) as reader:
        for conn, _t, raw in reader.messages():
            out.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    return out


def read_mcap(path: Path) -> dict[str, list]:
    from mcap_ros2.reader import read_ros2_messages

    files = sorted(path.glob("*.mcap"))
    assert len(files) == 1, files
    out: dict[str, list] = {}
    for m in read_ros2_messages(str(files[0])):
        out.setdefault(m.channel.topic, []).append(m.ros_msg)
    return out


def metadata(path: Path) -> dict:
    return yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


@pytest.fixture(scope="module")
def gripper():
    return load_scenario("gripper")


# ------------------------------------------------------------------------ offline writer
def test_run_bag_writer_streams_a_run(tmp_path: Path, gripper) -> None:
    sim = Simulator(gripper)
    qs, times = [], []
    with tbag.RunBagWriter(tmp_path / "run", gripper, markers_every=2) as bag:
        bag.add_command(0.0, ["close"], [0.03])
        sim.set_tendon_lengths({"close": 0.03})
        for _ in range(5):
            sim.step()
            bag.add_step(sim)
            qs.append(sim.q.copy())
            times.append(sim.time)
    meta = metadata(tmp_path / "run")
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["message_count"] == 1 + 5 + 5 + 3
    for reader in (read_rosbags, read_mcap):
        msgs = reader(tmp_path / "run")
        assert {t: len(v) for t, v in msgs.items()} == {
            "/tendon_cmd": 1, "/truss/vertices": 5, "/tendon_state": 5, "/truss/markers": 3}
        stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in msgs["/truss/vertices"]]
        np.testing.assert_allclose(stamps, times)   # simulation time
        np.testing.assert_allclose(pointcloud2_xyz(msgs["/truss/vertices"][-1]), qs[-1], atol=1e-6)
        state = msgs["/tendon_state"][-1]
        assert list(state.names) == ["close", "open"]
        np.testing.assert_allclose(state.max_lengths, sim.tendon_max_lengths())
        np.testing.assert_allclose(state.tensions, sim.tendon_tensions())
        assert list(msgs["/tendon_cmd"][0].names) == ["close"]
        assert [m.ns for m in msgs["/truss/markers"][0].markers] == ["edges", "faces", "tendons"]


def test_interrupted_run_leaves_a_readable_bag(tmp_path: Path, gripper) -> None:
    sim = Simulator(gripper)
    with pytest.raises(KeyboardInterrupt), tbag.RunBagWriter(tmp_path / "cut", gripper) as bag:
        for k in range(10):
            sim.step()
            bag.add_step(sim)
            if k == 3:
                raise KeyboardInterrupt
    assert len(read_rosbags(tmp_path / "cut")["/truss/vertices"]) == 4
    assert len(read_mcap(tmp_path / "cut")["/truss/vertices"]) == 4


def test_write_run_bag_from_arrays(tmp_path: Path, gripper) -> None:
    q = np.stack([gripper.q0 + 0.001 * k for k in range(3)])
    path = tbag.write_run_bag(tmp_path / "arr", gripper, [0.0, 0.05, 0.1], q, markers_every=0)
    msgs = read_rosbags(path)
    assert set(msgs) == {"/truss/vertices", "/tendon_state"}
    np.testing.assert_allclose(pointcloud2_xyz(msgs["/truss/vertices"][2]), q[2], atol=1e-6)
    np.testing.assert_allclose(msgs["/tendon_state"][0].max_lengths, [t.length for t in gripper.truss.tendons])
    with pytest.raises(tbag.BagError, match="same length"):
        tbag.write_run_bag(tmp_path / "bad", gripper, [0.0], q)


def test_sqlite3_storage(tmp_path: Path, gripper) -> None:
    tbag.write_run_bag(tmp_path / "sq", gripper, [0.0], gripper.q0[None], storage="sqlite3")
    assert metadata(tmp_path / "sq")["storage_identifier"] == "sqlite3"
    assert len(read_rosbags(tmp_path / "sq")["/truss/vertices"]) == 1


def test_writer_refuses_existing_path_and_unknown_storage(tmp_path: Path, gripper) -> None:
    (tmp_path / "exists").mkdir()
    with pytest.raises(tbag.BagError, match="exists"):
        tbag.RunBagWriter(tmp_path / "exists", gripper)
    with pytest.raises(tbag.BagError, match="storage"):
        tbag.RunBagWriter(tmp_path / "new", gripper, storage="csv")


def test_typestore_matches_the_generated_messages() -> None:
    import trussbot_msgs.msg

    store = tbag.typestore()
    for name in ("TendonCommand", "TendonState", "GaitStatus", "CommandStatus"):
        _, fields = store.fielddefs[f"trussbot_msgs/msg/{name}"]
        assert [f[0] for f in fields] == list(getattr(trussbot_msgs.msg, name).get_fields_and_field_types())


# ---------------------------------------------------------------- bag_recorder subprocess
def _wait_subscribed(node, topics: list[str], timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not all(any(i.node_name == "bag_recorder" for i in node.get_subscriptions_info_by_topic(t))
                  for t in topics):
        assert time.monotonic() < deadline, "bag_recorder did not subscribe"
        time.sleep(0.05)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_recorder_stopped_by_signal_leaves_a_readable_bag(tmp_path: Path, ros_env, rclpy_context, sig) -> None:
    import rclpy
    from rclpy.duration import Duration
    from trussbot_msgs.msg import TendonCommand

    from trussbot_ros import conversions as conv

    out = tmp_path / "rec"
    proc = subprocess.Popen(
        [sys.executable, "-m", "trussbot_ros.bag_recorder", "--ros-args", "-p", f"output:={out}",
         "-p", "topics:=[/tendon_cmd,/truss/vertices,/not_published]", "-p", "discovery_period:=0.1"],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    node = rclpy.create_node("bag_test_publisher", context=rclpy_context)
    try:
        # deep writer history: reliable delivery even if the recorder process lags behind
        cmd_pub = node.create_publisher(TendonCommand, "/tendon_cmd", 100)
        from sensor_msgs.msg import PointCloud2

        cloud_pub = node.create_publisher(PointCloud2, "/truss/vertices", 100)
        _wait_subscribed(node, ["/tendon_cmd", "/truss/vertices"])
        deadline = time.monotonic() + 10.0        # graph info can precede the DDS match
        while cmd_pub.get_subscription_count() < 1 or cloud_pub.get_subscription_count() < 1:
            assert time.monotonic() < deadline, "publishers never matched the recorder"
            time.sleep(0.02)
        f = conv.RclpyMessages()
        sent = [TendonCommand(names=["a", "b"], lengths=[0.01 * k, 0.2]) for k in range(50)]
        q = np.arange(12, dtype=float).reshape(4, 3) * 0.01
        for k, msg in enumerate(sent):
            cmd_pub.publish(msg)
            if k % 10 == 0:
                cloud_pub.publish(conv.pointcloud2(f, q + k, k))
            time.sleep(0.002)
        deadline = time.monotonic() + 10.0   # all acknowledged by the recorder (reliable QoS)
        while time.monotonic() < deadline and not all(
                p.wait_for_all_acked(Duration(seconds=0.5)) for p in (cmd_pub, cloud_pub)):
            pass
        time.sleep(0.3)
        proc.send_signal(sig)
        output, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
        node.destroy_node()
    assert proc.returncode == 0, output.decode(errors="replace")
    assert b"bag closed: 55 messages on 2 topics" in output, output.decode(errors="replace")
    meta = metadata(out)
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap" and meta["message_count"] == 55
    for reader in (read_rosbags, read_mcap):
        msgs = reader(out)
        assert len(msgs["/tendon_cmd"]) == 50 and len(msgs["/truss/vertices"]) == 5
        assert [list(m.lengths) for m in msgs["/tendon_cmd"]] == [list(m.lengths) for m in sent]
        np.testing.assert_allclose(pointcloud2_xyz(msgs["/truss/vertices"][4]), q + 40, atol=1e-5)


def test_recorder_refuses_an_existing_output(tmp_path: Path, ros_env) -> None:
    (tmp_path / "exists").mkdir()
    proc = subprocess.run(
        [sys.executable, "-m", "trussbot_ros.bag_recorder", "--ros-args", "-p", f"output:={tmp_path / 'exists'}"],
        env=ros_env, capture_output=True, text=True, timeout=60, check=False, stdin=subprocess.DEVNULL)
    assert proc.returncode == 2 and "exists already" in proc.stderr


# ----------------------------------------------------------------- flushing and reindex
def _write_flushed(path: Path, n: int, flush_every: int) -> list[tuple[int, list[float]]]:
    """A bag of n TendonCommands on /tendon_cmd (stamps 1..n ms) flushed every flush_every
    messages and never closed (as a killed recorder leaves it); returns what was written."""
    from trussbot_core.bagfile import flush
    from trussbot_ros import conversions as conv

    store = tbag.typestore()
    writer = tbag.open_writer(path)
    conn = writer.add_connection("/tendon_cmd", "trussbot_msgs/msg/TendonCommand", typestore=store)
    factory = conv.RosbagsMessages(store)
    written = []
    for k in range(n):
        lengths = [0.001 * k, 0.5]
        msg = conv.tendon_command(factory, ["a", "b"], lengths, k * 1_000_000)
        writer.write(conn, (k + 1) * 1_000_000, store.serialize_cdr(msg, "trussbot_msgs/msg/TendonCommand"))
        written.append((k, lengths))
        if (k + 1) % flush_every == 0:
            assert flush(writer)
    assert not (path / "metadata.yaml").exists()
    writer.storage.bio.flush()  # what the OS has of the file when the process dies: up to the last flush
    return written


def test_reindex_rebuilds_a_bag_that_was_never_closed(tmp_path: Path) -> None:
    from trussbot_core.bagfile import BagfileError, reindex

    path = tmp_path / "killed"
    written = _write_flushed(path, 95, flush_every=20)          # 80 flushed, 15 only in memory
    (mcap_file,) = path.glob("*.mcap")
    with open(mcap_file, "ab") as f:                           # a record cut short by the kill
        f.write(b"\x06" + (1000).to_bytes(8, "little") + b"partial")
    with pytest.raises(FileNotFoundError, match="metadata"):    # unreadable as it is
        read_rosbags(path)
    result = reindex(path)
    assert result.messages == 80 and not result.was_complete and result.dropped_bytes == 16
    assert "80 messages (/tendon_cmd 80)" in result.summary()
    meta = metadata(path)
    assert meta["version"] == 9 and meta["message_count"] == 80 and meta["storage_identifier"] == "mcap"
    for reader in (read_rosbags, read_mcap):
        msgs = reader(path)["/tendon_cmd"]
        assert [list(m.lengths) for m in msgs] == [lengths for _k, lengths in written[:80]]
    assert reindex(path).was_complete                           # idempotent on a complete bag
    assert len(read_rosbags(path)["/tendon_cmd"]) == 80
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "empty.mcap").write_bytes(b"")
    with pytest.raises(BagfileError, match="empty: nothing was flushed"):
        reindex(empty)
    with pytest.raises(BagfileError, match="no such bag directory"):
        reindex(tmp_path / "nope")


def test_reindex_cli_reports_one_line_per_bag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from trussbot_core.cli import main

    _write_flushed(tmp_path / "run", 10, flush_every=5)
    assert main(["bag", "reindex", str(tmp_path / "run")]) == 0
    assert "run: rebuilt (mcap; was not closed): 10 messages (/tendon_cmd 10)" in capsys.readouterr().out
    assert main(["bag", "reindex", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("trussbot: error: ") and "no such bag directory" in err and err.count("\n") == 1


def test_recorder_killed_hard_loses_at_most_its_last_second(tmp_path: Path, ros_env, rclpy_context) -> None:
    """SIGKILL mid-run: no summary, no metadata.yaml; `trussbot bag reindex` makes it readable
    with every message received more than flush_period before the kill."""
    import rclpy
    from rclpy.duration import Duration
    from trussbot_msgs.msg import TendonCommand

    from trussbot_core.cli import main as trussbot

    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "trussbot_ros.bag_recorder", "--ros-args", "-p", f"output:={out}",
         "-p", "topics:=[/tendon_cmd]", "-p", "discovery_period:=0.1", "-p", "flush_period:=0.5"],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    node = rclpy.create_node("bag_kill_publisher", context=rclpy_context)
    try:
        pub = node.create_publisher(TendonCommand, "/tendon_cmd", 100)
        _wait_subscribed(node, ["/tendon_cmd"])
        deadline = time.monotonic() + 10.0
        while pub.get_subscription_count() < 1:
            assert time.monotonic() < deadline, "never matched the recorder"
            time.sleep(0.02)
        sent = [[0.001 * k, 0.2] for k in range(80)]
        for lengths in sent[:60]:
            pub.publish(TendonCommand(names=["a", "b"], lengths=lengths))
            time.sleep(0.005)
        assert pub.wait_for_all_acked(Duration(seconds=5.0))
        time.sleep(1.5)                                       # > flush_period: the 60 are on disk
        for lengths in sent[60:]:                             # the last moment: may be lost
            pub.publish(TendonCommand(names=["a", "b"], lengths=lengths))
        proc.kill()
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
        node.destroy_node()
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "metadata.yaml").exists()
    assert trussbot(["bag", "reindex", str(out)]) == 0
    for reader in (read_rosbags, read_mcap):
        got = [list(m.lengths) for m in reader(out)["/tendon_cmd"]]
        assert got == sent[: len(got)] and len(got) >= 60, len(got)


def test_recorder_starts_a_new_bag_when_time_goes_backwards(tmp_path: Path, rclpy_context) -> None:
    """sim_node restarted mid-recording (use_sim_time): /clock from 0 again. The first run's
    bag is closed and the second run goes into <output>_2, never interleaved."""
    from rclpy.parameter import Parameter
    from ros_harness import Harness
    from rosgraph_msgs.msg import Clock
    from trussbot_msgs.msg import TendonCommand

    from trussbot_ros.bag_recorder import BagRecorder
    from trussbot_ros.node_common import ns_to_time

    h = Harness(rclpy_context)
    out = tmp_path / "rec"
    recorder = h.add(BagRecorder(context=rclpy_context, parameter_overrides=[
        Parameter("output", value=str(out)), Parameter("topics", value=["tendon_cmd"]),
        Parameter("use_sim_time", value=True), Parameter("discovery_period", value=0.05)]))
    clock = h.probe.create_publisher(Clock, "/clock", 10)
    try:
        def run(start_s: float, tag: float) -> None:
            for k in range(5):
                clock.publish(Clock(clock=ns_to_time(round((start_s + 0.1 * k) * 1e9))))
                h.spin_for(0.05)
                h.publish("/tendon_cmd", TendonCommand(names=["a"], lengths=[tag + k]))
                h.spin_for(0.05)

        h.publish("/tendon_cmd", TendonCommand(names=["a"], lengths=[-1.0]))   # creates the topic
        h.spin_until(lambda: "/tendon_cmd" in recorder.connections, what="subscribed")
        h.spin_for(0.2)
        run(10.0, 100.0)
        run(0.5, 200.0)
    finally:
        recorder.close()
        h.close()
    second = tmp_path / "rec_2"
    assert recorder.bags == [out, second]
    first_msgs = [m.lengths[0] for m in read_rosbags(out)["/tendon_cmd"]]
    second_msgs = [m.lengths[0] for m in read_mcap(second)["/tendon_cmd"]]
    assert [v for v in first_msgs if v >= 0] == [100.0 + k for k in range(5)]
    assert second_msgs == [200.0 + k for k in range(5)]
    assert metadata(second)["message_count"] == 5


def test_reindex_an_sqlite3_bag_that_was_never_closed(tmp_path: Path) -> None:
    """SQLite storage: flush() commits; reindex rebuilds metadata.yaml from the committed rows."""
    from trussbot_core.bagfile import flush, reindex

    store = tbag.typestore()
    path = tmp_path / "sq"
    writer = tbag.open_writer(path, "sqlite3")
    conn = writer.add_connection("/tendon_cmd", "trussbot_msgs/msg/TendonCommand", typestore=store)
    from trussbot_ros import conversions as conv

    factory = conv.RosbagsMessages(store)
    for k in range(12):
        msg = conv.tendon_command(factory, ["a"], [0.01 * k], k)
        writer.write(conn, k + 1, store.serialize_cdr(msg, "trussbot_msgs/msg/TendonCommand"))
        if k == 9:
            assert flush(writer)
    writer.storage.conn.close()                                 # killed: the last 2 never committed
    result = reindex(path)
    assert (result.storage, result.messages) == ("sqlite3", 10)
    assert metadata(path)["storage_identifier"] == "sqlite3" and metadata(path)["message_count"] == 10
    assert [m.lengths[0] for m in read_rosbags(path)["/tendon_cmd"]] == pytest.approx([0.01 * k for k in range(10)])
