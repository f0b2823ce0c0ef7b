"""``actuation_node``: validates every ``tendon_cmd`` and ramps the accepted ones into the steady
stream of ``tendon_setpoint`` that ``sim_node`` (``command_source: tendon_setpoint``) and
``hardware_bridge`` follow.

* subscribes ``tendon_cmd`` (trussbot_msgs/TendonCommand): a bad command (empty, size mismatch,
  unknown/duplicate names, NaN/inf, negative, outside the configured limits) is rejected as a
  whole with a logged reason; nothing else changes and the node keeps running;
* publishes ``tendon_cmd_status`` (trussbot_msgs/CommandStatus) for every command, and
  ``tendon_setpoint`` (TendonCommand) at ``rate_hz`` — always, also when nothing changes, so a
  follower's watchdog (hardware_bridge: 1 s) sees a live stream;
* subscribes ``tendon_state`` (``seed_from_state``) only to seed start values: a tendon
  whose configuration gives no initial ``length`` starts at the simulator's current maximum
  length, else at its first commanded target. Unknown setpoints are not published.

Limits (min/max length) come from the configuration's tendons; the ramp runs on the node clock
(``use_sim_time:=true`` makes it follow ``/clock``).
"""

from __future__ import annotations

import sys
from typing import Any

from trussbot_msgs.msg import CommandStatus, TendonCommand, TendonState

from trussbot_core.params import TGY_1370A_TENDON_SPEED

from .actuation import ActuationStage, load_tendon_config
from .node_common import (
    COMMAND_DEPTH,
    GuardedNode,
    Interface,
    Param,
    ParamTable,
    Throttle,
    declare,
    reliable,
    run_node,
    usage,
)

PARAMETERS: ParamTable = {
    "config": Param("string", "ring", "configuration (name or YAML path) whose tendons and limits apply", nonempty=True),
    "rate_hz": Param("double", 20.0, "rate of tendon_setpoint (node clock)", "Hz", positive=True),
    "tendon_speed": Param("double", round(TGY_1370A_TENDON_SPEED, 4), "maximum tendon length speed of the setpoints (default: the TGY-1370A servo on its 6.3 mm spool; 0: jump)", "m/s", minimum=0.0),
    "out_of_range": Param("string", "reject", "reject or clamp commands outside a tendon's [min, max] length",
                          choices=("reject", "clamp")),
    "seed_from_state": Param("bool", True, "take unknown start values from tendon_state (the simulator)"),
}

INTERFACES = [
    Interface("sub", "tendon_cmd", "trussbot_msgs/TendonCommand", f"reliable, depth {COMMAND_DEPTH}",
              "commands: names + maximum lengths (m)"),
    Interface("pub", "tendon_cmd_status", "trussbot_msgs/CommandStatus", f"reliable, depth {COMMAND_DEPTH}",
              "one per command: accepted, reason (<= 200 characters), names"),
    Interface("pub", "tendon_setpoint", "trussbot_msgs/TendonCommand", "reliable, depth 10",
              "ramped setpoints (m) at rate_hz, also when nothing changes"),
    Interface("sub", "tendon_state", "trussbot_msgs/TendonState", "reliable, depth 10",
              "start values of tendons the configuration gives none (seed_from_state)"),
]


class ActuationNode(GuardedNode):
    """See the module docstring."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("actuation_node", **node_kwargs)
        p = declare(self, PARAMETERS)
        rate, speed = float(p["rate_hz"]), float(p["tendon_speed"])
        self.config = load_tendon_config(str(p["config"]))
        self.stage = ActuationStage(self.config.limits, speed, clamp=p["out_of_range"] == "clamp")
        self.period = 1.0 / rate
        self._last_tick_ns: int | None = None
        self._warn = Throttle(lambda m: self.get_logger().warning(m), period=1.0)
        # relative names: a namespace (-r __ns:=/robot1) or a remapping moves the whole robot
        self.setpoint_pub = self.create_publisher(TendonCommand, "tendon_setpoint", 10)
        # every command gets its status: a burst is queued, not overwritten (docs/ros-nodes.md)
        self.status_pub = self.create_publisher(CommandStatus, "tendon_cmd_status", reliable(COMMAND_DEPTH))
        self.create_subscription(TendonCommand, "tendon_cmd", self._on_command, reliable(COMMAND_DEPTH))
        if p["seed_from_state"]:
            self.create_subscription(TendonState, "tendon_state", self._on_state, 10)
        self.timer = self.create_timer(self.period, self._on_tick)
        unknown = self.stage.unknown()
        self.get_logger().info(
            f"actuation_node: {len(self.config.limits)} tendons from {self.config.source}, "
            f"{rate:g} Hz setpoints on {self.resolve_topic_name('tendon_setpoint')}, max speed {speed:g} m/s, "
            f"out-of-range commands: {p['out_of_range']}"
            + (f"; start values of {len(unknown)} tendons from "
               f"{self.resolve_topic_name('tendon_state') if p['seed_from_state'] else '(off)'} or the first command"
               if unknown else ""))

    def _on_command(self, msg: TendonCommand) -> None:
        result = self.stage.command(list(msg.names), list(msg.lengths))
        if not result.accepted:
            self._warn("rejected", f"tendon_cmd rejected: {result.reason}")
        elif result.reason:
            self._warn("clamped", f"tendon_cmd {result.reason}")
        status = CommandStatus(accepted=result.accepted, reason=result.reason, names=list(result.names))
        status.header.stamp = self.get_clock().now().to_msg()
        self.status_pub.publish(status)

    def _on_state(self, msg: TendonState) -> None:
        if self.stage.unknown():
            seeded = self.stage.seed(list(msg.names), list(msg.max_lengths))
            if seeded:
                self.get_logger().info(f"start values from {len(seeded)} simulated tendons")

    def _on_tick(self) -> None:
        self._warn.flush()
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
    return run_node("actuation_node", ActuationNode, args,
                    help_text=usage("actuation_node", __doc__.split("\n\n")[0], PARAMETERS, INTERFACES))


if __name__ == "__main__":
    sys.exit(main())
