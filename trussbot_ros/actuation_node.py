"""``actuation_node``: owns ``/tendon_cmd``; validates every command and ramps the accepted ones
into the steady stream of ``/tendon_setpoint`` that ``sim_node`` (``command_source:
tendon_setpoint``) and ``hardware_bridge`` follow.

* subscribes ``/tendon_cmd`` (trussbot_msgs/TendonCommand): a bad command (empty, size mismatch,
  unknown/duplicate names, NaN/inf, negative, outside the configured limits) is rejected as a
  whole with a logged reason; nothing else changes and the node keeps running;
* publishes ``/tendon_cmd_status`` (trussbot_msgs/CommandStatus) for every command, and
  ``/tendon_setpoint`` (TendonCommand) at ``rate_hz`` — always, also when nothing changes, so a
  follower's watchdog (hardware_bridge: 1 s) sees a live stream;
* subscribes ``/tendon_state`` (optional, ``state_topic``) only to seed start values: a tendon
  whose configuration gives no initial ``length`` starts at the simulator's current maximum
  length, else at its first commanded target. Unknown setpoints are not published.

Limits (min/max length) come from the configuration's tendons; the ramp runs on the node clock
(``use_sim_time:=true`` makes it follow ``/clock``).
"""

from __future__ import annotations

import math
import sys
from typing import Any

from rclpy.node import Node
from trussbot_msgs.msg import CommandStatus, TendonCommand, TendonState

from .actuation import ActuationStage, load_tendon_config
from .node_common import ParamTable, declare, run_node

PARAMETERS: ParamTable = {
    "config": ("ring", "configuration (name or YAML path) whose tendons and limits apply"),
    "rate_hz": (20.0, "rate of /tendon_setpoint, Hz (node clock)"),
    "max_speed": (0.1, "maximum tendon length speed of the setpoints, m/s (0: jump)"),
    "out_of_range": ("reject", "reject | clamp commands outside a tendon's [min, max] length"),
    "command_topic": ("/tendon_cmd", "commands in (TendonCommand)"),
    "setpoint_topic": ("/tendon_setpoint", "setpoints out (TendonCommand)"),
    "status_topic": ("/tendon_cmd_status", "one CommandStatus per command"),
    "state_topic": ("/tendon_state", "TendonState used to seed unknown start values ('' = off)"),
}


class ActuationNode(Node):
    """See the module docstring."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("actuation_node", **node_kwargs)
        p = declare(self, PARAMETERS)
        rate = float(p["rate_hz"])
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"parameter rate_hz: must be > 0, got {p['rate_hz']!r}")
        if p["out_of_range"] not in ("reject", "clamp"):
            raise ValueError(f"parameter out_of_range: {p['out_of_range']!r} not in ['reject', 'clamp']")
        speed = float(p["max_speed"])
        if not (math.isfinite(speed) and speed >= 0):
            raise ValueError(f"parameter max_speed: must be >= 0, got {p['max_speed']!r}")
        self.config = load_tendon_config(str(p["config"]))
        self.stage = ActuationStage(self.config.limits, speed, clamp=p["out_of_range"] == "clamp")
        self.period = 1.0 / rate
        self.command_topic = str(p["command_topic"])
        self._last_tick_ns: int | None = None
        self.setpoint_pub = self.create_publisher(TendonCommand, str(p["setpoint_topic"]), 10)
        self.status_pub = self.create_publisher(CommandStatus, str(p["status_topic"]), 10)
        self.create_subscription(TendonCommand, str(p["command_topic"]), self._on_command, 10)
        if p["state_topic"]:
            self.create_subscription(TendonState, str(p["state_topic"]), self._on_state, 10)
        self.timer = self.create_timer(self.period, self._on_tick)
        unknown = self.stage.unknown()
        self.get_logger().info(
            f"actuation_node: {len(self.config.limits)} tendons from {self.config.source}, "
            f"{rate:g} Hz setpoints on {p['setpoint_topic']}, max speed {speed:g} m/s, "
            f"out-of-range commands: {p['out_of_range']}"
            + (f"; start values of {len(unknown)} tendons from {p['state_topic']} or the first command"
               if unknown else ""))

    def _on_command(self, msg: TendonCommand) -> None:
        result = self.stage.command(list(msg.names), list(msg.lengths))
        if not result.accepted:
            self.get_logger().warning(f"{self.command_topic} rejected: {result.reason}")
        elif result.reason:
            self.get_logger().warning(f"{self.command_topic} {result.reason}")
        status = CommandStatus(accepted=result.accepted, reason=result.reason, names=list(result.names))
        status.header.stamp = self.get_clock().now().to_msg()
        self.status_pub.publish(status)

    def _on_state(self, msg: TendonState) -> None:
        if self.stage.unknown():
            seeded = self.stage.seed(list(msg.names), list(msg.max_lengths))
            if seeded:
                self.get_logger().info(f"start values from {len(seeded)} simulated tendons")

    def _on_tick(self) -> None:
        stamp = self.get_clock().now()
        now = stamp.nanoseconds
        dt = self.period if self._last_tick_ns is None else (now - self._last_tick_ns) * 1e-9
        self._last_tick_ns = now
        # a late tick ramps for the time that really passed (bounded: a stalled clock or
        # process must not turn into one big jump)
        self.stage.advance(min(max(dt, 0.0), max(1.0, 5.0 * self.period)))
        names, values = self.stage.setpoints()
        if not names:
            return
        msg = TendonCommand(names=names, lengths=values)
        msg.header.stamp = stamp.to_msg()  # the time the ramp was advanced to, not the publish time
        self.setpoint_pub.publish(msg)


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run trussbot_ros actuation_node``."""
    return run_node("actuation_node", ActuationNode, args)


if __name__ == "__main__":
    sys.exit(main())
