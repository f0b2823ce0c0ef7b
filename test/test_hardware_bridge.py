"""hardware_bridge: the control logic against the pty board emulator (simulated time), then the
rclpy node in-process (a fresh Context per test; skipped when rclpy/trussbot_msgs are missing)."""

from __future__ import annotations

import copy
import itertools
import math
import os
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from firmata_emulator import BoardState, FirmataEmulator

from trussbot_ros.firmata import FirmataBoard
from trussbot_ros.servo_calibration import HardwareConfig, parse_hardware_config
from trussbot_ros.servo_control import (
    ERROR,
    OK,
    WARN,
    ControlSettings,
    LinkState,
    ServoController,
)

R = 0.00315  # spool radius, m
CONFIG: dict[str, Any] = {
    "defaults": {
        "spool_diameter_m": 0.0063, "direction": -1, "pulse_min_us": 1000, "pulse_max_us": 2000,
        "angle_min_rad": -0.7854, "angle_max_rad": 0.7854, "max_length_rate_m_s": 0.005,
        "relax_length_rate_m_s": 0.001,
    },
    "tendons": [
        {"name": "pair1_a", "pin": 2, "length_at_zero_m": 0.1},
        {"name": "pair1_b", "pin": 3, "length_at_zero_m": 0.1, "relaxed_length_m": 0.1},
        {"name": "pair2_a", "pin": 20, "length_at_zero_m": 0.1, "direction": 1},
    ],
}
DT = 0.02  # control period at 50 Hz, s


def make_config(**defaults: Any) -> HardwareConfig:
    data = copy.deepcopy(CONFIG)
    data["defaults"].update(defaults)
    return parse_hardware_config(data)


class Rig:
    """Controller + FirmataBoard + emulator, ticked with simulated time."""

    def __init__(self, tmp_path: Path, config: HardwareConfig | None = None, **settings: Any) -> None:
        self.emu = FirmataEmulator(tmp_path / "ttyACM0").start()
        self.logs: list[tuple[str, str]] = []
        settings.setdefault("reconnect_period_s", 0.1)
        self.ctl = ServoController(
            config or make_config(), FirmataBoard(str(self.emu.link_path)), ControlSettings(**settings),
            log=lambda level, msg: self.logs.append((level, msg)),
        )
        self.t = 100.0

    def tick(self, n: int = 1) -> None:
        for _ in range(n):
            self.t += DT
            self.ctl.tick(self.t)

    def until(self, predicate, real_timeout: float = 3.0) -> None:
        """Tick (simulated time) until ``predicate()``; bytes travel through the pty meanwhile."""
        deadline = time.monotonic() + real_timeout
        while not predicate():
            assert time.monotonic() < deadline, f"timed out; logs: {self.logs[-5:]}"
            self.tick()
            time.sleep(0.002)

    def ready(self) -> None:
        self.until(lambda: self.ctl.link is LinkState.READY)

    def setpoint(self, **lengths: float):
        return self.ctl.handle_setpoint(list(lengths), list(lengths.values()), self.t)

    def board_pulses(self, pulses: dict[int, int]) -> None:
        assert self.emu.wait_for(lambda e: all(e.state.pulses.get(p) == v for p, v in pulses.items())), \
            self.emu.snapshot()[0].pulses

    def drain(self) -> None:
        """Wait until the emulator has received every byte the board wrote."""
        written = self.ctl.board.bytes_written
        assert self.emu.wait_for(lambda e: e.bytes_received >= written)

    def clear_log(self) -> None:
        self.drain()
        self.emu.clear_log()

    def close(self) -> None:
        self.ctl.shutdown()
        self.emu.stop()


@pytest.fixture
def rig(tmp_path: Path):
    r = Rig(tmp_path)
    yield r
    r.close()


def test_initialisation_sequence_bytes(rig: Rig) -> None:
    rig.ready()
    # start-up pose: relaxed lengths (pair1_a, pair2_a: fully paid out; pair1_b: 0.1 m)
    assert rig.emu.wait_for(lambda e: len(e.messages) >= 11)
    state, messages, raw, errors = rig.emu.snapshot()
    assert errors == []
    assert raw == bytes.fromhex(
        "F9 F0 79 F7"                                    # REPORT_VERSION, REPORT_FIRMWARE queries
        "F4 02 04 F0 70 02 68 07 50 0F F7 E2 68 07"     # pin 2: servo, 1000..2000 µs, 1000 µs
        "F4 03 04 F0 70 03 68 07 50 0F F7 E3 5C 0B"     # pin 3: servo, 1000..2000 µs, 1500 µs
        "F4 14 04 F0 70 14 68 07 50 0F F7 F0 6F 14 50 0F F7"  # pin 20: ..., 2000 µs (EXT_ANALOG)
    )
    assert messages[:4] == [("report_version",), ("report_firmware",), ("set_pin_mode", 2, 4),
                            ("servo_config", 2, 1000, 2000)]
    assert state.pin_modes == {2: 4, 3: 4, 20: 4}
    assert state.pulses == {2: 1000, 3: 1500, 20: 2000}
    rig.until(lambda: rig.ctl.firmware != "")
    assert rig.ctl.firmware == "StandardFirmata.ino 2.5"
    assert rig.ctl.status(rig.t).level == OK


def test_exact_position_bytes_for_setpoints(tmp_path: Path) -> None:
    rig = Rig(tmp_path, make_config(max_length_rate_m_s=1.0))
    try:
        rig.ready()
        rig.tick(60)  # past the first refresh
        rig.clear_log()
        res = rig.setpoint(pair1_a=0.099, pair1_b=0.1, pair2_a=0.101)
        assert res.accepted and res.clamped == []
        rig.tick()
        # 0.099 m, direction -1: +0.31746 rad -> 1702 µs = 0x6A6 -> LSB 0x26, MSB 0x0D
        # pair1_b unchanged (1500 µs) is not resent; pin 20 (direction +1) also 1702 µs
        expected = bytes.fromhex("E2 26 0D F0 6F 14 26 0D F7")
        assert rig.emu.wait_for(lambda e: len(e.raw) >= len(expected))
        assert rig.emu.snapshot()[2] == expected
        assert rig.ctl.angles() == pytest.approx([0.001 / R, 0.0, 0.001 / R])
        rig.board_pulses({2: 1702, 3: 1500, 20: 1702})
    finally:
        rig.close()


def test_out_of_reach_is_clamped_and_warned(tmp_path: Path) -> None:
    rig = Rig(tmp_path, make_config(max_length_rate_m_s=1.0))
    try:
        rig.ready()
        res = rig.setpoint(pair1_a=0.05, pair2_a=0.5)
        assert res.accepted and res.clamped == ["pair1_a", "pair2_a"]
        rig.setpoint(pair1_a=0.05)  # same warning again at once: throttled
        warns = [m for lv, m in rig.logs if lv == "warn" and "beyond reach" in m]
        assert len(warns) == 2 and "pair1_a" in warns[0] and "clamped" in warns[0]
        rig.tick(3)
        rig.board_pulses({2: 2000, 20: 2000})  # the calibrated limits, not beyond
        _, messages, _, errors = rig.emu.snapshot()
        assert errors == []
        assert all(1000 <= m[2] <= 2000 for m in messages if m[0] in ("analog", "extended_analog"))
        assert rig.ctl.counters["clamped"] == 3
    finally:
        rig.close()


@pytest.mark.parametrize(
    ("names", "lengths", "why"),
    [
        (["nope"], [0.1], "unknown"),
        (["pair1_a"], [math.nan], "not finite"),
        (["pair1_a"], [math.inf], "not finite"),
        (["pair1_a", "pair1_b"], [0.1], "2 names but 1 lengths"),
        ([], [], "empty"),
        (["pair1_a", "pair1_a"], [0.1, 0.1], "duplicate"),
    ],
)
def test_bad_setpoints_are_rejected(rig: Rig, names: list[str], lengths: list[float], why: str) -> None:
    rig.ready()
    before = rig.ctl.target.copy()
    res = rig.ctl.handle_setpoint(names, lengths, rig.t)
    assert not res.accepted and why in res.reason
    assert (rig.ctl.target == before).all()
    assert rig.ctl.counters["rejected"] == 1
    rig.tick(5)
    assert rig.ctl.link is LinkState.READY


def test_slew_limit_over_several_ticks(rig: Rig) -> None:
    rig.ready()
    start = rig.ctl.lengths[0]  # 0.1 + 0.7854 R, fully paid out
    rig.setpoint(pair1_a=0.098)
    seen = []
    for _ in range(10):
        rig.tick()
        seen.append(rig.ctl.lengths[0])
    steps = [a - b for a, b in zip([start, *seen[:-1]], seen, strict=True)]
    assert steps == pytest.approx([0.005 * DT] * 10)  # 5 mm/s * 20 ms = 0.1 mm per tick
    rig.tick(100)
    assert rig.ctl.lengths[0] == pytest.approx(0.098)
    expected = rig.ctl.tendons[0].length_to_pulse_us(0.098)
    rig.board_pulses({2: expected})
    _, messages, _, _ = rig.emu.snapshot()
    values = [m[2] for m in messages if m[0] == "analog" and m[1] == 2]
    assert values == sorted(values) and len(set(values)) > 10  # a ramp, not a jump
    assert max(b - a for a, b in itertools.pairwise(values)) <= 21  # ≤ 0.1 mm per tick


def test_slew_limit_survives_a_stalled_loop(tmp_path: Path) -> None:
    rig = Rig(tmp_path, watchdog_timeout_s=100.0)
    rig.ready()
    rig.setpoint(pair1_a=0.098)
    before = rig.ctl.lengths[0]
    rig.t += 5.0  # executor stalled for 5 s: the step is capped at 2.5 periods
    rig.ctl.tick(rig.t)
    assert before - rig.ctl.lengths[0] == pytest.approx(0.005 * 2.5 * DT)
    rig.close()


def test_watchdog_hold(tmp_path: Path) -> None:
    rig = Rig(tmp_path, watchdog_timeout_s=0.5, watchdog_action="hold")
    try:
        rig.ready()
        rig.setpoint(pair1_a=0.098)
        rig.tick(20)  # 0.4 s: still following
        assert not rig.ctl.watchdog_tripped
        mid = rig.ctl.lengths[0]
        rig.tick(10)  # past 0.5 s without setpoints
        assert rig.ctl.watchdog_tripped
        held = rig.ctl.lengths.copy()
        assert mid > held[0] > 0.098  # stopped midway
        rig.tick(50)
        assert (rig.ctl.lengths == held).all()
        assert rig.ctl.status(rig.t).level == WARN
        assert any("watchdog" in m for _, m in rig.logs)
        rig.setpoint(pair1_a=0.098)  # setpoints resume: follow again
        assert not rig.ctl.watchdog_tripped
        rig.tick(5)
        assert rig.ctl.lengths[0] < held[0]
    finally:
        rig.close()


def test_watchdog_relax(tmp_path: Path) -> None:
    rig = Rig(tmp_path, make_config(max_length_rate_m_s=1.0), watchdog_timeout_s=0.2,
              watchdog_action="relax")
    try:
        rig.ready()
        rig.setpoint(pair1_a=0.098, pair1_b=0.098, pair2_a=0.098)
        rig.tick(5)
        assert rig.ctl.lengths == pytest.approx([0.098] * 3)
        rig.tick(10)
        assert rig.ctl.watchdog_tripped
        before = rig.ctl.lengths.copy()
        rig.tick()
        assert rig.ctl.lengths - before == pytest.approx([0.001 * DT] * 3)  # relax rate, slowly
        rig.tick(400)
        relaxed = [t.relaxed_length for t in rig.ctl.tendons]
        assert rig.ctl.lengths == pytest.approx(relaxed)
        pulses = {t.pin: t.length_to_pulse_us(t.relaxed_length) for t in rig.ctl.tendons}
        rig.board_pulses(pulses)
    finally:
        rig.close()


@pytest.mark.parametrize("action", ["hold", "detach"])
def test_emergency_stop_latches_until_reset(tmp_path: Path, action: str) -> None:
    rig = Rig(tmp_path, estop_action=action)
    try:
        rig.ready()
        rig.setpoint(pair1_a=0.098)
        rig.tick(5)
        ok, msg = rig.ctl.emergency_stop(rig.t)
        assert ok and "latched" in msg
        frozen = rig.ctl.lengths.copy()
        rig.tick()
        if action == "detach":
            assert rig.emu.wait_for(lambda e: all(e.state.pin_modes.get(p) == 0 for p in (2, 3, 20)))
            assert rig.emu.snapshot()[0].pulses == {}
        rig.clear_log()
        res = rig.setpoint(pair1_a=0.0975)
        assert not res.accepted and "emergency stop" in res.reason
        rig.tick(100)  # also beyond watchdog and refresh periods
        time.sleep(0.05)
        assert rig.emu.snapshot()[1] == []  # nothing at all was sent while latched
        assert (rig.ctl.lengths == frozen).all()
        assert rig.ctl.status(rig.t).level == WARN
        assert rig.ctl.emergency_stop(rig.t)[0]  # idempotent
        ok, msg = rig.ctl.reset(rig.t)
        assert ok and "reset" in msg
        rig.tick(20)
        assert (rig.ctl.lengths == frozen).all()  # holds until a new setpoint
        if action == "detach":  # re-attached at the frozen position
            rig.board_pulses({t.pin: t.length_to_pulse_us(float(length))
                              for t, length in zip(rig.ctl.tendons, frozen, strict=True)})
        rig.setpoint(pair1_a=0.0975)
        rig.tick(5)
        assert rig.ctl.lengths[0] < frozen[0]
        assert rig.ctl.status(rig.t).level == OK
        assert rig.ctl.reset(rig.t) == (True, "emergency stop was not latched")
    finally:
        rig.close()


@pytest.mark.parametrize("reboot", [True, False])
def test_unplug_and_replug(tmp_path: Path, reboot: bool) -> None:
    rig = Rig(tmp_path, watchdog_timeout_s=100.0)
    try:
        rig.ready()
        rig.setpoint(pair1_a=0.098)
        rig.tick(10)
        assert rig.ctl.status(rig.t).level == OK
        rig.drain()
        sent_before = rig.ctl.board.bytes_written
        rig.emu.unplug()
        rig.until(lambda: rig.ctl.link is LinkState.DISCONNECTED)
        frozen = rig.ctl.lengths.copy()
        status = rig.ctl.status(rig.t)
        assert status.level == ERROR and "disconnected" in status.message
        assert any(lv == "error" and "serial link lost" in m for lv, m in rig.logs)
        rig.tick(30)  # retries fail quietly; state frozen while disconnected
        assert (rig.ctl.lengths == frozen).all()
        assert rig.ctl.status(rig.t).level == ERROR
        rig.emu.clear_log()
        rig.emu.replug(reboot=reboot)
        rig.ready()
        assert rig.ctl.status(rig.t).level == OK
        assert rig.ctl.counters["disconnects"] == 1 and rig.ctl.counters["connects"] == 2
        # re-initialised: pin modes, servo ranges, then the frozen position first of all
        written = rig.ctl.board.bytes_written - sent_before
        assert rig.emu.wait_for(lambda e: len(e.raw) >= written)
        state, messages, _, errors = rig.emu.snapshot()
        assert messages[:2] == [("report_version",), ("report_firmware",)]
        first: dict[int, int] = {}
        for m in messages:
            if m[0] in ("analog", "extended_analog"):
                first.setdefault(m[1], m[2])
        assert first == {t.pin: t.length_to_pulse_us(float(length))
                         for t, length in zip(rig.ctl.tendons, frozen, strict=True)}
        assert state.servo_configs == {2: (1000, 2000), 3: (1000, 2000), 20: (1000, 2000)}
        assert errors == []
        rig.tick(200)  # and resumes slewing toward the setpoint
        assert rig.ctl.lengths[0] == pytest.approx(0.098)
    finally:
        rig.close()


def test_board_restart_while_connected_reinitialises(rig: Rig) -> None:
    rig.ready()
    rig.tick(5)
    with rig.emu._lock:
        rig.emu.state = BoardState()  # the board rebooted: forgets every servo
    rig.emu.send(bytes.fromhex("F9 02 05"))  # and announces itself, as StandardFirmata does
    rig.until(lambda: len(rig.emu.snapshot()[0].servo_configs) == 3)
    assert any("board restarted" in m for _, m in rig.logs)


def test_silent_board_is_an_error_and_gets_no_servo_bytes(tmp_path: Path) -> None:
    rig = Rig(tmp_path, version_timeout_s=0.5)
    rig.emu.answer_queries = False
    try:
        rig.tick(5)
        assert rig.ctl.link is LinkState.WAITING
        assert rig.ctl.status(rig.t).level == WARN
        rig.tick(30)
        assert rig.ctl.status(rig.t).level == ERROR
        time.sleep(0.05)
        _, messages, _, _ = rig.emu.snapshot()
        assert {m[0] for m in messages} <= {"report_version", "report_firmware"}
        assert messages.count(("report_version",)) >= 2  # queried again
    finally:
        rig.close()


def test_settings_are_validated() -> None:
    with pytest.raises(ValueError, match="watchdog_action"):
        ControlSettings(watchdog_action="explode")
    with pytest.raises(ValueError, match="estop_action"):
        ControlSettings(estop_action="nope")
    with pytest.raises(ValueError, match="control_rate_hz"):
        ControlSettings(control_rate_hz=0)


# ---------------------------------------------------------------------------------------------
# The rclpy node, in-process.
# ---------------------------------------------------------------------------------------------

def _ros():
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")
    os.environ.setdefault("ROS_DOMAIN_ID", str(os.getpid() % 100))
    rclpy = pytest.importorskip("rclpy")
    pytest.importorskip("trussbot_msgs.msg")
    return rclpy


class NodeRig:
    """HardwareBridge + a test node in one executor with its own Context."""

    def __init__(self, tmp_path: Path, **params: Any) -> None:
        rclpy = _ros()
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from sensor_msgs.msg import JointState
        from std_srvs.srv import Trigger
        from trussbot_msgs.msg import TendonCommand

        from trussbot_ros.hardware_bridge import HardwareBridge

        self.rclpy = rclpy
        self.TendonCommand, self.Trigger = TendonCommand, Trigger
        self.emu = FirmataEmulator(tmp_path / "ttyACM0").start()
        calib = tmp_path / "hardware.yaml"
        calib.write_text(yaml.safe_dump(CONFIG))
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        overrides = {"port": str(self.emu.link_path), "calibration_file": str(calib),
                     "reconnect_period_s": 0.1, **params}
        try:
            self.node = HardwareBridge(
                context=self.ctx,
                parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()],
            )
        except Exception:
            rclpy.shutdown(context=self.ctx)
            self.emu.stop()
            raise
        self.peer = rclpy.create_node("hw_test_peer", context=self.ctx)
        self.joints: list = []
        self.diags: list = []
        self.peer.create_subscription(JointState, "/servo_joint_states", self.joints.append, 10)
        self.peer.create_subscription(DiagnosticArray, "/diagnostics", self.diags.append, 10)
        self.pub = self.peer.create_publisher(TendonCommand, "/tendon_setpoint", 10)
        self.estop = self.peer.create_client(Trigger, "/hardware_bridge/emergency_stop")
        self.reset = self.peer.create_client(Trigger, "/hardware_bridge/reset")
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.executor.add_node(self.peer)

    def spin_until(self, predicate, timeout: float = 3.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return predicate()

    def publish(self, names: list[str], lengths: list[float]) -> None:
        msg = self.TendonCommand()
        msg.names, msg.lengths = names, lengths
        self.pub.publish(msg)

    def call(self, client) -> Any:
        assert self.spin_until(lambda: client.service_is_ready())
        future = client.call_async(self.Trigger.Request())
        assert self.spin_until(future.done)
        return future.result()

    def last_level(self) -> int | None:
        return self.diags[-1].status[0].level[0] if self.diags else None

    def close(self) -> None:
        self.executor.shutdown()
        self.node.shutdown()
        self.node.destroy_node()
        self.peer.destroy_node()
        self.rclpy.shutdown(context=self.ctx)
        self.emu.stop()


@pytest.fixture
def node_rig(tmp_path: Path):
    r = NodeRig(tmp_path, watchdog_timeout_s=30.0)
    yield r
    r.close()


def test_node_follows_setpoints_and_publishes_joint_states(node_rig: NodeRig) -> None:
    r = node_rig
    assert r.spin_until(lambda: r.node.controller.link is LinkState.READY)
    assert r.spin_until(lambda: r.last_level() == OK)
    r.publish(["pair1_a"], [0.0995])
    target = r.node.config.tendons[0].length_to_pulse_us(0.0995)
    assert r.spin_until(lambda: r.emu.snapshot()[0].pulses.get(2) == target, timeout=4.0)
    expected = 0.0005 / R
    assert r.spin_until(lambda: abs(r.joints[-1].position[0] - expected) < 1e-6)
    js = r.joints[-1]
    assert list(js.name) == ["pair1_a", "pair1_b", "pair2_a"]
    assert js.position[0] == pytest.approx(0.0005 / R, abs=1e-6)
    diag = r.diags[-1].status[0]
    assert diag.hardware_id == str(r.emu.link_path)
    assert {kv.key for kv in diag.values} >= {"port", "link", "firmware", "emergency_stop"}


def test_node_rejects_bad_messages_and_keeps_running(node_rig: NodeRig) -> None:
    r = node_rig
    assert r.spin_until(lambda: r.node.controller.link is LinkState.READY)
    r.publish(["pair1_a"], [math.nan])
    r.publish(["ghost"], [0.1])
    r.publish(["pair1_a", "pair1_b"], [0.1])
    assert r.spin_until(lambda: r.node.controller.counters["rejected"] == 3)
    r.publish(["pair1_b"], [0.0999])
    assert r.spin_until(lambda: r.node.controller.counters["setpoints"] == 1)
    assert r.emu.snapshot()[3] == []


def test_node_emergency_stop_and_reset_services(node_rig: NodeRig) -> None:
    r = node_rig
    assert r.spin_until(lambda: r.node.controller.link is LinkState.READY)
    resp = r.call(r.estop)
    assert resp.success and "latched" in resp.message
    assert r.spin_until(lambda: r.last_level() == WARN)
    written = r.node.board.bytes_written
    assert r.emu.wait_for(lambda e: e.bytes_received >= written)
    r.emu.clear_log()
    r.publish(["pair1_a"], [0.098])
    r.spin_until(lambda: False, timeout=0.3)
    assert [m for m in r.emu.snapshot()[1] if m[0] in ("analog", "extended_analog")] == []
    resp = r.call(r.reset)
    assert resp.success
    r.publish(["pair1_a"], [0.098])
    assert r.spin_until(lambda: any(m[0] == "analog" for m in r.emu.snapshot()[1]))
    assert r.spin_until(lambda: r.last_level() == OK)


def test_node_survives_unplug_with_diagnostics(node_rig: NodeRig) -> None:
    r = node_rig
    assert r.spin_until(lambda: r.last_level() == OK)
    r.emu.unplug()
    assert r.spin_until(lambda: r.last_level() == ERROR)
    assert "disconnected" in r.diags[-1].status[0].message
    r.spin_until(lambda: False, timeout=0.3)  # keeps running, retrying
    assert r.last_level() == ERROR
    r.emu.replug()
    assert r.spin_until(lambda: r.last_level() == OK)
    assert r.spin_until(lambda: len(r.emu.snapshot()[0].servo_configs) == 3)


def test_node_bad_parameter_fails_clearly(tmp_path: Path) -> None:
    _ros()
    with pytest.raises(ValueError, match="watchdog_action"):
        NodeRig(tmp_path, watchdog_action="explode")


def test_main_reports_a_bad_calibration_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _ros()
    from trussbot_ros.hardware_bridge import main

    missing = tmp_path / "missing.yaml"
    assert main(["--ros-args", "-p", f"calibration_file:={missing}"]) == 2
    assert "missing.yaml" in capsys.readouterr().err


def test_entry_point_process_drives_the_board_and_stops_on_sigint(tmp_path: Path) -> None:
    """`hardware_bridge --ros-args -p port:=...` as a process, as a person would run it."""
    import signal
    import subprocess
    import sys

    rclpy = _ros()
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor

    emu = FirmataEmulator(tmp_path / "ttyACM0").start()
    calib = tmp_path / "hardware.yaml"
    calib.write_text(yaml.safe_dump(CONFIG))
    root = Path(__file__).resolve().parent.parent
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen(
        [sys.executable, "-m", "trussbot_ros.hardware_bridge", "--ros-args",
         "-p", f"port:={emu.link_path}", "-p", f"calibration_file:={calib}"],
        env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("hw_entry_peer", context=ctx)
    diags: list = []
    node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        assert emu.wait_for(lambda e: len(e.state.servo_configs) == 3, timeout=15.0), proc.poll()
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not any(d.status[0].level[0] == OK for d in diags):
            executor.spin_once(timeout_sec=0.05)
        assert any(d.status[0].level[0] == OK for d in diags)
        assert emu.snapshot()[0].pulses == {2: 1000, 3: 1500, 20: 2000}
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=10.0)
        assert proc.returncode == 0, out
        assert "board ready" in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        emu.stop()


def test_cli_estop_reset_status_talk_to_a_running_bridge(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import threading

    r = NodeRig(tmp_path, watchdog_timeout_s=30.0, diagnostics_period_s=0.1)
    from trussbot_ros.hardware_bridge import main

    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            r.executor.spin_once(timeout_sec=0.02)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 3.0
        while r.node.controller.link is not LinkState.READY and time.monotonic() < deadline:
            time.sleep(0.01)
        assert main(["status"]) == 0
        assert "OK: connected" in capsys.readouterr().out
        assert main(["estop"]) == 0
        assert "latched" in capsys.readouterr().out
        assert r.node.controller.estopped
        assert main(["status"]) == 1  # WARN while latched
        assert "emergency stop latched" in capsys.readouterr().out
        assert main(["reset"]) == 0
        assert not r.node.controller.estopped
        assert main(["bogus"]) == 2
    finally:
        stop.set()
        thread.join(timeout=2.0)
        r.close()
