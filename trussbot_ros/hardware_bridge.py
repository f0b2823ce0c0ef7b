"""``hardware_bridge``: drive the physical TrussBot's servos (Teensy + StandardFirmata) from
``tendon_setpoint`` — thin rclpy glue around :class:`trussbot_ros.servo_control.ServoController`.

Topics: subscribes ``tendon_setpoint`` (trussbot_msgs/TendonCommand: names + maximum lengths, m);
publishes ``servo_joint_states`` (sensor_msgs/JointState: tendon names, commanded spool angles,
rad) every control tick and ``/diagnostics`` (diagnostic_msgs/DiagnosticArray) every
``diagnostics_period_s`` and whenever the level changes.
Services: ``~/emergency_stop`` and ``~/reset`` (std_srvs/Trigger).
Run: ``ros2 run trussbot_ros hardware_bridge --ros-args -p port:=/dev/ttyACM0``;
``hardware_bridge estop`` / ``reset`` / ``status`` talk to a running bridge (no ros2 CLI needed).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trussbot_msgs.msg import TendonCommand

from .firmata import DEFAULT_BAUD, FirmataBoard
from .node_common import GuardedNode, Interface, Param, ParamTable, declare, run_node, usage
from .servo_calibration import (
    default_config_path,
    load_hardware_config,
)
from .servo_control import ESTOP_ACTIONS, WATCHDOG_ACTIONS, Board, ControlSettings, ServoController

DIAGNOSTIC_NAME = "hardware_bridge: servo board"

PARAMETERS: ParamTable = {
    "port": Param("string", "/dev/ttyACM0", "serial port of the Teensy running StandardFirmata", nonempty=True),
    "baud": Param("int", DEFAULT_BAUD, "serial baud rate (StandardFirmata: 57600)", "baud", positive=True),
    "calibration_file": Param("string", "", "hardware calibration YAML; empty: share/trussbot_ros/config/hardware.yaml"),
    "control_rate_hz": Param("double", 50.0, "control loop rate (slew limit applied per tick)", "Hz", positive=True),
    "watchdog_timeout_s": Param("double", 1.0, "no setpoint for this long -> watchdog_action", "s", positive=True),
    "watchdog_action": Param("string", "hold", "hold (freeze where it is) | relax (slowly to relaxed lengths)",
                             choices=WATCHDOG_ACTIONS),
    "estop_action": Param("string", "hold", "hold (stop sending; servos keep last pulse) | detach (no pulses)",
                          choices=ESTOP_ACTIONS),
    "reconnect_period_s": Param("double", 1.0, "retry period for opening the serial port", "s", positive=True),
    "diagnostics_period_s": Param("double", 1.0, "period of /diagnostics messages", "s", positive=True),
}

INTERFACES = [
    Interface("sub", "tendon_setpoint", "trussbot_msgs/TendonCommand", "reliable, depth 10",
              "setpoints (maximum lengths, m) to follow"),
    Interface("pub", "servo_joint_states", "sensor_msgs/JointState", "reliable, depth 10",
              "commanded spool angles (rad), every control tick"),
    Interface("pub", "/diagnostics", "diagnostic_msgs/DiagnosticArray", "reliable, depth 10",
              "board status every diagnostics_period_s and on every level change (global, as diagnostics are)"),
    Interface("srv", "~/emergency_stop", "std_srvs/Trigger", "", "latch the emergency stop"),
    Interface("srv", "~/reset", "std_srvs/Trigger", "", "release the emergency stop (then holds position)"),
]


class HardwareBridge(GuardedNode):
    """ROS 2 node wrapping a :class:`ServoController` (see the module docstring)."""

    def __init__(
        self,
        *,
        board_factory: Callable[[str, int], Board] | None = None,
        monotonic: Callable[[], float] = time.monotonic,
        **node_kwargs: Any,
    ) -> None:
        super().__init__("hardware_bridge", **node_kwargs)
        p = declare(self, PARAMETERS)
        self._monotonic = monotonic
        calib = str(p["calibration_file"]) or str(default_config_path())
        self.config = load_hardware_config(Path(calib).expanduser())
        self.settings = ControlSettings(
            control_rate_hz=float(p["control_rate_hz"]),
            watchdog_timeout_s=float(p["watchdog_timeout_s"]),
            watchdog_action=str(p["watchdog_action"]),
            estop_action=str(p["estop_action"]),
            reconnect_period_s=float(p["reconnect_period_s"]),
        )
        factory = board_factory or (lambda port, baud: FirmataBoard(port, baud))
        self.board = factory(str(p["port"]), int(p["baud"]))
        self.controller = ServoController(self.config, self.board, self.settings, log=self._log)
        self._diag_period = float(p["diagnostics_period_s"])
        self._last_diag = -float("inf")
        self._last_level: int | None = None

        # relative names: a namespace (-r __ns:=/robot1) or a remapping moves the whole robot;
        # /diagnostics stays global (what diagnostic aggregators listen to)
        self.joint_pub = self.create_publisher(JointState, "servo_joint_states", 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(TendonCommand, "tendon_setpoint", self._on_setpoint, 10)
        self.create_service(Trigger, "~/emergency_stop", self._on_estop)
        self.create_service(Trigger, "~/reset", self._on_reset)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.timer = self.create_timer(1.0 / self.settings.control_rate_hz, self._on_tick, clock=steady)
        self.get_logger().info(
            f"hardware_bridge: {len(self.config.tendons)} tendons from {self.config.path}, port "
            f"{p['port']} @ {p['baud']} baud, {self.settings.control_rate_hz} Hz, watchdog "
            f"{self.settings.watchdog_timeout_s} s -> {self.settings.watchdog_action}, "
            f"e-stop -> {self.settings.estop_action}, following {self.resolve_topic_name('tendon_setpoint')}")

    def _log(self, level: str, message: str) -> None:
        # one call site per severity: rclpy's logger refuses a severity change per call site
        logger = self.get_logger()
        if level == "error":
            logger.error(message)
        elif level == "warn":
            logger.warning(message)
        elif level == "debug":
            logger.debug(message)
        else:
            logger.info(message)

    # -- callbacks ----------------------------------------------------------------------------
    def _on_setpoint(self, msg: TendonCommand) -> None:
        self.controller.handle_setpoint(list(msg.names), list(msg.lengths), self._monotonic())

    def _on_estop(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        resp.success, resp.message = self.controller.emergency_stop(self._monotonic())
        self._publish_diagnostics(self._monotonic())
        return resp

    def _on_reset(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        resp.success, resp.message = self.controller.reset(self._monotonic())
        self._publish_diagnostics(self._monotonic())
        return resp

    def _on_tick(self) -> None:
        now = self._monotonic()
        self.controller.tick(now)
        js = JointState()
        js.header.stamp = self.get_clock().now().to_msg()
        js.name = list(self.controller.names)
        js.position = [float(a) for a in self.controller.angles()]
        self.joint_pub.publish(js)
        level = self.controller.status(now).level
        if level != self._last_level or now - self._last_diag >= self._diag_period:
            self._publish_diagnostics(now)

    def _publish_diagnostics(self, now: float) -> None:
        status = self.controller.status(now)
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [DiagnosticStatus(
            level=bytes([status.level]), name=DIAGNOSTIC_NAME, message=status.message,
            hardware_id=self.board.port,
            values=[KeyValue(key=k, value=v) for k, v in status.values.items()],
        )]
        self.diag_pub.publish(msg)
        self._last_diag = now
        self._last_level = status.level

    def shutdown(self) -> None:
        """Close the serial port; servos keep their last pulse on the board."""
        self.controller.shutdown()

    def close(self) -> None:
        """What ``run_node`` calls on the way out: :meth:`shutdown`."""
        self.shutdown()


def _client_node(name: str, argv: list[str]) -> tuple[Any, Node]:
    ctx = rclpy.Context()
    rclpy.init(args=argv, context=ctx)
    return ctx, rclpy.create_node(name, context=ctx)


def call_trigger(service: str, argv: list[str] | None = None, timeout_s: float = 5.0) -> tuple[bool, str]:
    """Call a std_srvs/Trigger service once; returns (success, message)."""
    from rclpy.executors import SingleThreadedExecutor

    ctx, node = _client_node("hardware_bridge_cli", argv or [])
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        client = node.create_client(Trigger, service)
        deadline = time.monotonic() + timeout_s
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                return False, f"service {service} not available (is hardware_bridge running?)"
            executor.spin_once(timeout_sec=0.05)
        future = client.call_async(Trigger.Request())
        while not future.done():
            if time.monotonic() > deadline:
                return False, f"no answer from {service} within {timeout_s} s"
            executor.spin_once(timeout_sec=0.05)
        result = future.result()
        return bool(result.success), str(result.message)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def read_status(argv: list[str] | None = None, timeout_s: float = 5.0) -> DiagnosticStatus | None:
    """Wait for one hardware_bridge status on /diagnostics (None if none arrives within
    ``timeout_s``, which covers a new participant's DDS discovery on a loaded machine: 3 s
    were once not enough with four processes on two cores)."""
    from rclpy.executors import SingleThreadedExecutor

    ctx, node = _client_node("hardware_bridge_status", argv or [])
    found: list[DiagnosticStatus] = []

    def on_diagnostics(msg: DiagnosticArray) -> None:
        found.extend(s for s in msg.status if s.name == DIAGNOSTIC_NAME)

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 10)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + timeout_s
        while not found and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        return found[-1] if found else None
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


_COMMANDS = {"estop": "emergency_stop", "reset": "reset", "status": ""}
_USAGE = """usage: hardware_bridge [--ros-args ...]        run the bridge node
       hardware_bridge estop [--node NAME]     latch the emergency stop of a running bridge
       hardware_bridge reset [--node NAME]     release it (the bridge then holds position)
       hardware_bridge status                  print the bridge's latest /diagnostics status"""


def _run_command(user: list[str], argv: list[str]) -> int:
    command = user[0]
    node_name = "hardware_bridge"
    if "--node" in user:
        i = user.index("--node")
        if i + 1 >= len(user):
            print(_USAGE, file=sys.stderr)
            return 2
        node_name = user[i + 1].strip("/")
    if command == "status":
        status = read_status(argv)
        if status is None:
            print("no hardware_bridge status on /diagnostics (is it running?)", file=sys.stderr)
            return 1
        level = {0: "OK", 1: "WARN", 2: "ERROR"}.get(status.level[0], str(status.level[0]))
        print(f"{level}: {status.message}")
        for kv in status.values:
            print(f"  {kv.key}: {kv.value}")
        return 0 if status.level[0] == 0 else 1
    ok, message = call_trigger(f"/{node_name}/{_COMMANDS[command]}", argv)
    print(message, file=sys.stdout if ok else sys.stderr)
    return 0 if ok else 1


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run trussbot_ros hardware_bridge`` (see ``_USAGE``)."""
    argv = list(sys.argv[1:] if args is None else args)
    if "--help" in argv or "-h" in argv:
        print(_USAGE + "\n\n" + usage("hardware_bridge", __doc__.split("\n\n")[0], PARAMETERS, INTERFACES))
        return 0
    try:
        user = remove_ros_args(args=["hardware_bridge", *argv])[1:]
    except RuntimeError:  # bad ROS arguments: run_node reports them in one line
        return run_node("hardware_bridge", HardwareBridge, argv)
    if user and user[0] in _COMMANDS:
        return _run_command(user, argv)
    if user:
        print(f"hardware_bridge: unknown argument {user[0]!r}\n{_USAGE}", file=sys.stderr)
        return 2
    return run_node("hardware_bridge", HardwareBridge, argv)


if __name__ == "__main__":
    sys.exit(main())
