"""``hardware_bridge``: drive the physical TrussBot's servos (Teensy + StandardFirmata) from
``/tendon_setpoint`` — thin rclpy glue around :class:`trussbot_ros.servo_control.ServoController`.

Topics: subscribes ``setpoint_topic`` (trussbot_msgs/TendonCommand: names + maximum lengths, m);
publishes ``joint_state_topic`` (sensor_msgs/JointState: tendon names, commanded spool angles,
rad) every control tick and ``/diagnostics`` (diagnostic_msgs/DiagnosticArray) every
``diagnostics_period_s`` and whenever the level changes.
Services: ``~/emergency_stop`` and ``~/reset`` (std_srvs/Trigger).
Run: ``ros2 run trussbot_ros hardware_bridge --ros-args -p port:=/dev/ttyACM0``.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trussbot_msgs.msg import TendonCommand

from .firmata import DEFAULT_BAUD, FirmataBoard
from .servo_calibration import (
    CalibrationError,
    default_config_path,
    load_hardware_config,
)
from .servo_control import Board, ControlSettings, ServoController

DIAGNOSTIC_NAME = "hardware_bridge: servo board"

# name: (default, description)
PARAMETERS: dict[str, tuple[Any, str]] = {
    "port": ("/dev/ttyACM0", "serial port of the Teensy running StandardFirmata"),
    "baud": (DEFAULT_BAUD, "serial baud rate (StandardFirmata: 57600)"),
    "calibration_file": ("", "hardware calibration YAML; empty: share/trussbot_ros/config/hardware.yaml"),
    "control_rate_hz": (50.0, "control loop rate, Hz (slew limit applied per tick)"),
    "watchdog_timeout_s": (1.0, "no setpoint for this long (s) -> watchdog_action"),
    "watchdog_action": ("hold", "hold (freeze where it is) | relax (slowly to relaxed lengths)"),
    "estop_action": ("hold", "hold (stop sending; servos keep last pulse) | detach (no pulses)"),
    "reconnect_period_s": (1.0, "retry period (s) for opening the serial port"),
    "diagnostics_period_s": (1.0, "period (s) of /diagnostics messages"),
    "setpoint_topic": ("/tendon_setpoint", "TendonCommand setpoints to follow"),
    "joint_state_topic": ("/servo_joint_states", "JointState of commanded spool angles"),
}


class HardwareBridge(Node):
    """ROS 2 node wrapping a :class:`ServoController` (see the module docstring)."""

    def __init__(
        self,
        *,
        board_factory: Callable[[str, int], Board] | None = None,
        monotonic: Callable[[], float] = time.monotonic,
        **node_kwargs: Any,
    ) -> None:
        super().__init__("hardware_bridge", **node_kwargs)
        for name, (default, description) in PARAMETERS.items():
            numeric = isinstance(default, (int, float)) and not isinstance(default, bool)
            self.declare_parameter(
                name, default,
                ParameterDescriptor(description=description, read_only=True, dynamic_typing=numeric),
            )
        p = {name: self.get_parameter(name).value for name in PARAMETERS}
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

        self.joint_pub = self.create_publisher(JointState, str(p["joint_state_topic"]), 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(TendonCommand, str(p["setpoint_topic"]), self._on_setpoint, 10)
        self.create_service(Trigger, "~/emergency_stop", self._on_estop)
        self.create_service(Trigger, "~/reset", self._on_reset)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.timer = self.create_timer(1.0 / self.settings.control_rate_hz, self._on_tick, clock=steady)
        self.get_logger().info(
            f"hardware_bridge: {len(self.config.tendons)} tendons from {self.config.path}, port "
            f"{p['port']} @ {p['baud']} baud, {self.settings.control_rate_hz} Hz, watchdog "
            f"{self.settings.watchdog_timeout_s} s -> {self.settings.watchdog_action}, "
            f"e-stop -> {self.settings.estop_action}, following {p['setpoint_topic']}")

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


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run trussbot_ros hardware_bridge``."""
    rclpy.init(args=args)
    node: HardwareBridge | None = None
    try:
        node = HardwareBridge()
        rclpy.spin(node)
    except (CalibrationError, ValueError) as exc:
        print(f"hardware_bridge: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.shutdown()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
