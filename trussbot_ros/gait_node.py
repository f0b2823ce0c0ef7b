"""``gait_node``: sequences the ring's tendon pairs on ``tendon_cmd``.

A cycle is the configuration's phases in order (ring: five tendon pairs). At the start of every
phase one TendonCommand names all gait tendons: the phase's pair at its *contracted* length,
every other gait tendon at its *released* length — so each pair contracts while the previous
one releases. Each phase lasts ``step_duration`` s of the node clock (``use_sim_time:=true``:
simulation time). After ``cycles`` cycles (0 = forever) or on ``~/stop`` every gait tendon is
commanded to its released length. A clock jump (backwards, or forwards by more than two
phases — e.g. the first ``/clock`` message after start) restarts the current phase.

* publishes ``tendon_cmd`` (trussbot_msgs/TendonCommand) and ``gait_status``
  (trussbot_msgs/GaitStatus: running, completed cycles, phase, phases per cycle, the contracted
  tendons) at ``status_rate_hz`` and on every change;
* services ``~/start`` and ``~/stop`` (std_srvs/Trigger); ``start`` begins at cycle 0, phase 0.

Parameters ``pattern`` (phases, each a string of comma-separated tendon names), ``contracted``
and ``released`` (m: one value for all gait tendons or one per tendon in order of first
appearance in the pattern) default to the configuration's gait; ``step_duration`` 0 means the
gait's ``steps_per_phase`` × dt.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from typing import Any

from std_srvs.srv import Trigger
from trussbot_msgs.msg import GaitStatus, TendonCommand

from trussbot_core.gait import GaitPattern, GaitPlan, GaitSequencer

from .actuation import TendonConfig, load_tendon_config
from .node_common import GuardedNode, Interface, Param, ParamTable, declare, run_node, usage

PARAMETERS: ParamTable = {
    "config": Param("string", "ring", "configuration (name or YAML path) with the gait and tendon limits", nonempty=True),
    "step_duration": Param("double", 0.0, "duration of one phase (0: the gait's steps_per_phase x dt)", "s",
                           minimum=0.0),
    "cycles": Param("int", 0, "gait cycles to run, then release (0: forever)", minimum=0),
    "pattern": Param("string[]", None, "phases, e.g. ['pair1_a,pair1_b', ...] (default: config)"),
    "contracted": Param("double[]", None, "contracted lengths: one for all or one per tendon (default: config)", "m"),
    "released": Param("double[]", None, "released lengths: one for all or one per tendon (default: config)", "m"),
    "autostart": Param("bool", True, "start the gait when the node starts (else call ~/start)"),
    "status_rate_hz": Param("double", 10.0, "rate of gait_status", "Hz", positive=True),
}

INTERFACES = [
    Interface("pub", "tendon_cmd", "trussbot_msgs/TendonCommand", "reliable, depth 10",
              "one command naming every gait tendon at the start of each phase"),
    Interface("pub", "gait_status", "trussbot_msgs/GaitStatus", "reliable, depth 10",
              "running, completed cycles, phase, contracted tendons; at status_rate_hz and on every change"),
    Interface("srv", "~/start", "std_srvs/Trigger", "", "start at cycle 0, phase 0 (fails while running)"),
    Interface("srv", "~/stop", "std_srvs/Trigger", "", "stop and release every gait tendon"),
]


def parse_pattern(pattern: Sequence[str]) -> tuple[tuple[str, ...], ...]:
    """['a,b', 'c d'] -> (('a', 'b'), ('c', 'd')); empty phases are an error."""
    phases = tuple(tuple(n for n in item.replace(",", " ").split()) for item in pattern)
    if not phases or not all(phases):
        raise ValueError(f"parameter pattern: every phase needs at least one tendon, got {list(pattern)}")
    return phases


def _lengths(name: str, values: Sequence[float] | None, tendons: tuple[str, ...],
             default: dict[str, float] | None) -> dict[str, float]:
    if not values:
        missing = [n for n in tendons if default is None or n not in default]
        if missing:
            raise ValueError(f"parameter {name}: the configuration's gait gives no length for {missing}")
        return {n: float(default[n]) for n in tendons}  # type: ignore[index]
    if len(values) == 1:
        return dict.fromkeys(tendons, float(values[0]))
    if len(values) != len(tendons):
        raise ValueError(f"parameter {name}: {len(values)} values for {len(tendons)} tendons {list(tendons)}")
    return {n: float(v) for n, v in zip(tendons, values, strict=True)}


def make_plan(config: TendonConfig, *, pattern: Sequence[str] | None = None,
              contracted: Sequence[float] | None = None, released: Sequence[float] | None = None,
              step_duration: float = 0.0, cycles: int = 0) -> GaitPlan:
    """The gait of ``config`` with parameter overrides, validated (ValueError): the core's
    ``GaitPattern`` on a clock, sequenced by ``trussbot_core.gait.GaitSequencer``."""
    gait = config.gait
    if pattern:
        phases = parse_pattern(pattern)
    elif gait is not None:
        phases = gait.phases
    else:
        raise ValueError(f"{config.source} has no gait: set the parameter pattern")
    tendons = tuple(dict.fromkeys(n for p in phases for n in p))
    known = config.limits.index()
    unknown = [n for n in tendons if n not in known]
    if unknown:
        raise ValueError(f"parameter pattern: unknown tendon(s) {unknown}; known: {sorted(known)}")
    c = _lengths("contracted", contracted, tendons, gait.contracted if gait else None)
    r = _lengths("released", released, tendons, gait.released if gait else None)
    for label, lengths in (("contracted", c), ("released", r)):
        for n, v in lengths.items():
            lo, hi = config.limits.min_lengths[known[n]], config.limits.max_lengths[known[n]]
            if not (math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"parameter {label}: {n} = {v} m outside [{lo}, {hi}] m")
    duration = float(step_duration)
    if not duration >= 0.0:
        raise ValueError(f"parameter step_duration: must be >= 0 (0: the gait's own), got {step_duration!r}")
    if duration == 0.0:
        if gait is None:
            raise ValueError("parameter step_duration: must be > 0 (the configuration has no gait)")
        duration = gait.steps_per_phase * config.dt
    if not math.isfinite(duration):
        raise ValueError(f"parameter step_duration: must be finite, got {step_duration!r}")
    if int(cycles) < 0:
        raise ValueError(f"parameter cycles: must be >= 0, got {cycles!r}")
    steps, ramp = (gait.steps_per_phase, gait.ramp_steps) if gait is not None else (1, 1)
    return GaitPlan(GaitPattern(phases, c, r, steps, ramp), duration, int(cycles))


class GaitNode(GuardedNode):
    """See the module docstring."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("gait_node", **node_kwargs)
        p = declare(self, PARAMETERS)
        rate = float(p["status_rate_hz"])
        self.config = load_tendon_config(str(p["config"]))
        self.plan = make_plan(self.config, pattern=p["pattern"], contracted=p["contracted"],
                              released=p["released"], step_duration=float(p["step_duration"]),
                              cycles=int(p["cycles"]))
        self.sequencer = GaitSequencer(self.plan)
        # relative names: a namespace (-r __ns:=/robot1) or a remapping moves the whole robot
        self.command_pub = self.create_publisher(TendonCommand, "tendon_cmd", 10)
        self.status_pub = self.create_publisher(GaitStatus, "gait_status", 10)
        self.create_service(Trigger, "~/start", self._on_start)
        self.create_service(Trigger, "~/stop", self._on_stop)
        self._status_period = 1.0 / rate
        self._last_status = -math.inf
        self.timer = self.create_timer(min(0.02, self.plan.step_duration / 4.0), self._on_tick)
        self.get_logger().info(
            f"gait_node: {len(self.plan.phases)} phases x {self.plan.step_duration:g} s of "
            f"{list(self.plan.tendons)} from {self.config.source}, "
            f"{self.plan.cycles or 'endless'} cycles on {self.resolve_topic_name('tendon_cmd')}")
        if p["autostart"]:
            self.start()

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _command(self, targets: dict[str, float]) -> None:
        msg = TendonCommand(names=list(targets), lengths=[float(v) for v in targets.values()])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.command_pub.publish(msg)

    def publish_status(self) -> None:
        s = self.sequencer
        msg = GaitStatus(running=s.running, cycle=s.cycle, phase=s.phase,
                         phases_per_cycle=len(self.plan.phases), contracted=s.contracted_now())
        msg.header.stamp = self.get_clock().now().to_msg()
        self.status_pub.publish(msg)
        self._last_status = self._now()

    def start(self) -> None:
        self._command(self.sequencer.start(self._now()))
        self.get_logger().info("gait started")
        self.publish_status()

    def _on_tick(self) -> None:
        was_running = self.sequencer.running
        targets = self.sequencer.update(self._now())
        if targets is not None:
            self._command(targets)
            if was_running and not self.sequencer.running:
                self.get_logger().info(f"gait finished after {self.sequencer.cycle} cycles; tendons released")
            self.publish_status()
        elif self._now() - self._last_status >= self._status_period or self._now() < self._last_status:
            self.publish_status()

    def _on_start(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        if self.sequencer.running:
            resp.success, resp.message = False, f"already running (cycle {self.sequencer.cycle}, phase {self.sequencer.phase})"
            return resp
        self.start()
        resp.success, resp.message = True, f"gait started: {len(self.plan.phases)} phases x {self.plan.step_duration:g} s"
        return resp

    def _on_stop(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        was = self.sequencer.running
        self._command(self.sequencer.stop())
        self.publish_status()
        resp.success = True
        resp.message = (f"gait stopped at cycle {self.sequencer.cycle}, phase {self.sequencer.phase}; "
                        "tendons released") if was else "gait was not running; tendons released"
        self.get_logger().info(resp.message)
        return resp


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run trussbot_ros gait_node``."""
    return run_node("gait_node", GaitNode, args,
                    help_text=usage("gait_node", __doc__.split("\n\n")[0], PARAMETERS, INTERFACES))


if __name__ == "__main__":
    sys.exit(main())
