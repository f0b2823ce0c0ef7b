"""``sim_node``: the TrussBot simulator (trussbot_core) as a ROS 2 node.

Runs the configuration named by ``config`` at ``rate_factor`` × real time (one step of the
scenario's dt per dt / rate_factor of wall time; 0 = as fast as it can) and publishes, stamped
with simulation time:

* ``truss/vertices`` sensor_msgs/PointCloud2 (float32 x, y, z per vertex, frame ``world``) and
  ``tendon_state`` trussbot_msgs/TendonState every ``publish_every`` steps;
* ``truss/markers`` visualization_msgs/MarkerArray (edges, faces, tendons coloured by tension)
  at most ``marker_rate_hz`` per wall second;
* ``/clock`` rosgraph_msgs/Clock every step (``publish_clock``), so nodes with
  ``use_sim_time:=true`` follow simulation time (it never runs backwards, also not on reset);
* ``tendon_cmd_status`` trussbot_msgs/CommandStatus for every ``tendon_cmd`` it validates.

Topic names are relative (``-r __ns:=/robot1`` moves them all); ``/clock`` stays global.
Commands (``command_source``): ``tendon_cmd`` (default) hosts the actuation stage in-process —
``tendon_cmd`` is validated and ramped at ``tendon_speed`` exactly as ``actuation_node`` does, in
simulation time — so ``sim_node`` alone follows ``tendon_cmd``; ``tendon_setpoint`` follows the
already ramped ``tendon_setpoint`` of a running ``actuation_node``. With ``setpoint_timeout``
> 0 the simulation holds while the newest setpoint's stamp (simulation time: the source runs
with ``use_sim_time:=true``) lies more than that behind its clock, so a starved or stalled
source delays the run instead of leaving the truss on old lengths.

Services: ``~/reset`` (std_srvs/Trigger: initial state, tendons at their initial lengths) and
``~/pause`` (std_srvs/SetBool: true pauses, false resumes). A step that raises
``SimulationDiverged`` is logged and pauses the simulation; ``~/reset`` recovers. The measured
real-time factor and the step / publish times are logged every ``stats_period`` s.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from typing import Any

from rclpy.clock import Clock, ClockType
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import PointCloud2
from std_srvs.srv import SetBool, Trigger
from trussbot_msgs.msg import CommandStatus, TendonCommand, TendonState
from visualization_msgs.msg import MarkerArray

from trussbot_core.config import Scenario, load_scenario
from trussbot_core.integrator import SimulationDiverged, Simulator
from trussbot_core.params import TGY_1370A_TENDON_SPEED

from . import conversions as conv
from .actuation import ActuationStage, CommandResult, TendonLimits, validate_command
from .node_common import (
    COMMAND_DEPTH,
    GuardedNode,
    Interface,
    Param,
    Parameters,
    ParamTable,
    Throttle,
    declare,
    ns_to_time,
    reliable,
    run_node,
    usage,
)

COMMAND_SOURCES = ("tendon_cmd", "tendon_setpoint")
OUT_OF_RANGE = ("reject", "clamp")
#: Longest a timer callback keeps stepping before it yields to the executor, s (wall). Short:
#: a single-threaded executor takes one message per subscription per wait cycle.
TICK_BUDGET = 0.01
#: Falling behind the wall-clock schedule by more than this (s, wall) drops the backlog.
MAX_LAG = 0.5
#: History depth of the per-step publishers.
QUEUE_DEPTH = 100

PARAMETERS: ParamTable = {
    "config": Param("string", "ring", "configuration: gripper | two-chain | ring | path to a YAML file",
                    nonempty=True),
    "rate_factor": Param("double", 1.0, "simulated s per wall s (1 = real time, >1 faster; 0 = as fast as possible)",
                         minimum=0.0, dynamic=True),
    "command_source": Param("string", "tendon_cmd", ("tendon_cmd: validate + ramp tendon_cmd in-process; "
                                                     "tendon_setpoint: follow tendon_setpoint (actuation_node)"),
                            choices=COMMAND_SOURCES),
    "setpoint_timeout": Param("double", 0.0, ("command_source tendon_setpoint: hold while the newest setpoint is "
                                              "stamped more than this behind the simulation clock (0: never hold)"),
                              "s", minimum=0.0),
    "publish_every": Param("int", 1, "publish truss/vertices and tendon_state every N steps", "steps", minimum=1),
    "marker_rate_hz": Param("double", 10.0, "maximum rate of truss/markers per wall second (0: with every publish)",
                            "Hz", minimum=0.0),
    "tendon_speed": Param("double", round(TGY_1370A_TENDON_SPEED, 4), "in-process stage: maximum tendon length speed (default: the TGY-1370A servo on its 6.3 mm spool; 0: jump)", "m/s", minimum=0.0),
    "out_of_range": Param("string", "reject", "in-process stage: reject or clamp commands outside the tendon limits",
                          choices=OUT_OF_RANGE),
    "publish_clock": Param("bool", True, "publish /clock (simulation time) every step"),
    "frame_id": Param("string", conv.FRAME_ID, "frame of the vertices and markers", nonempty=True),
    "tension_scale": Param("double", 2.0, "tendon tension drawn full red in the markers", "N", positive=True),
    "start_paused": Param("bool", False, "start paused (resume with ~/pause false)"),
    "stats_period": Param("double", 5.0, "wall s between real-time-factor log lines (0: never)", "s", minimum=0.0),
}

INTERFACES = [
    Interface("pub", "truss/vertices", "sensor_msgs/PointCloud2", f"reliable, depth {QUEUE_DEPTH}",
              "one float32 x, y, z point per vertex (m), every publish_every steps"),
    Interface("pub", "truss/markers", "visualization_msgs/MarkerArray", "reliable, depth 10",
              "edges, faces, tendons coloured by tension; at most marker_rate_hz"),
    Interface("pub", "tendon_state", "trussbot_msgs/TendonState", f"reliable, depth {QUEUE_DEPTH}",
              "maximum and actual lengths (m), tensions (N) of every tendon"),
    Interface("pub", "/clock", "rosgraph_msgs/Clock", f"reliable, depth {QUEUE_DEPTH}",
              "simulation time, every step (publish_clock); global, as ROS time requires"),
    Interface("pub", "tendon_cmd_status", "trussbot_msgs/CommandStatus", f"reliable, depth {COMMAND_DEPTH}",
              "one per tendon_cmd command (command_source tendon_cmd)"),
    Interface("sub", "tendon_cmd", "trussbot_msgs/TendonCommand", f"reliable, depth {COMMAND_DEPTH}",
              "commands: names + maximum lengths (m) (command_source tendon_cmd)"),
    Interface("sub", "tendon_setpoint", "trussbot_msgs/TendonCommand", "reliable, depth 1",
              "ramped setpoints of actuation_node (command_source tendon_setpoint)"),
    Interface("srv", "~/reset", "std_srvs/Trigger", "", "initial state, tendons at their initial lengths"),
    Interface("srv", "~/pause", "std_srvs/SetBool", "", "true pauses, false resumes"),
]

@dataclass
class StepStats:
    """Accumulated timings since the last stats line (wall s)."""

    steps: int = 0
    step_s: float = 0.0
    publish_s: float = 0.0
    sim_s: float = 0.0
    wall_start: float = 0.0

    def add(self, step_s: float, publish_s: float, dt: float) -> None:
        self.steps += 1
        self.step_s += step_s
        self.publish_s += publish_s
        self.sim_s += dt

    def summary(self, wall_now: float) -> dict[str, float]:
        wall = max(wall_now - self.wall_start, 1e-9)
        n = max(self.steps, 1)
        per_step = (self.step_s + self.publish_s) / n
        return {"rtf": self.sim_s / wall, "step_ms": 1e3 * self.step_s / n,
                "publish_ms": 1e3 * self.publish_s / n, "steps": float(self.steps),
                "achievable_rtf": (self.sim_s / self.steps) / per_step if self.steps and per_step > 0 else math.nan}


class SimNode(GuardedNode):
    """The simulator node (see the module docstring). ``scenario`` overrides ``config``."""

    def __init__(self, *, scenario: Scenario | None = None, **node_kwargs: Any) -> None:
        super().__init__("sim_node", **node_kwargs)
        p = declare(self, PARAMETERS)
        self.p = p
        self.scenario = scenario if scenario is not None else load_scenario(str(p["config"]))
        self.sim = Simulator(self.scenario)
        self.dt = float(self.scenario.params.dt)
        self.rate_factor = float(p["rate_factor"])
        self.publish_every = int(p["publish_every"])
        self.frame_id = str(p["frame_id"])
        self.command_source = str(p["command_source"])
        self.setpoint_timeout_ns = round(float(p["setpoint_timeout"]) * 1e9)
        self._setpoint_stamp_ns: int | None = None
        self.limits = TendonLimits.from_tendons(self.scenario.truss.tendons)
        self.stage = ActuationStage(self.limits, float(p["tendon_speed"]), clamp=p["out_of_range"] == "clamp")
        self.messages = conv.RclpyMessages()
        self._edges = self.scenario.truss.edges()
        self._tendon_pairs = self.scenario.truss.tendon_pairs()
        self.clock_steps = 0
        self.paused = bool(p["start_paused"])
        self.diverged = ""
        self.stats = StepStats(wall_start=time.monotonic())
        self.last_stats: dict[str, float] = {}
        self._last_marker = -math.inf
        self._last_idle_publish = -math.inf
        self._anchor(time.monotonic())
        self._create_interfaces(p)
        p.on_change("rate_factor", self._set_rate_factor)
        self._warn = Throttle(lambda m: self.get_logger().warning(m), period=1.0)
        self.publish_state(markers=True)
        self.get_logger().info(
            f"sim_node: {self.scenario.name} ({self.scenario.truss.n_modules} modules, "
            f"{len(self.limits)} tendons, dt {self.dt} s) from {self.scenario.source}; rate factor "
            f"{self.rate_factor or 'max'}, following {self.resolve_topic_name(self.command_source)}"
            + (" (in-process actuation stage)" if self.command_source == "tendon_cmd" else "")
            + (", paused" if self.paused else ""))

    # -- set-up -----------------------------------------------------------------------------
    def _create_interfaces(self, p: Parameters) -> None:
        # relative names: a namespace (-r __ns:=/robot1) or a remapping moves the whole robot;
        # deep queues: one timer callback may step (and publish) many times in a row
        self.vertices_pub = self.create_publisher(PointCloud2, "truss/vertices", QUEUE_DEPTH)
        self.markers_pub = self.create_publisher(MarkerArray, "truss/markers", 10)
        self.state_pub = self.create_publisher(TendonState, "tendon_state", QUEUE_DEPTH)
        self.clock_pub = self.create_publisher(ClockMsg, "/clock", QUEUE_DEPTH) if p["publish_clock"] else None
        self.status_pub = None
        if self.command_source == "tendon_cmd":
            # every command gets its status: a burst is queued, not overwritten (docs/ros-nodes.md)
            self.status_pub = self.create_publisher(CommandStatus, "tendon_cmd_status", reliable(COMMAND_DEPTH))
            self.create_subscription(TendonCommand, "tendon_cmd", self._on_command, reliable(COMMAND_DEPTH))
        else:
            # only the newest setpoint matters: depth 1 never lets a backlog delay it
            self.create_subscription(TendonCommand, "tendon_setpoint", self._on_setpoint, 1)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_service(SetBool, "~/pause", self._on_pause)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.timer = self.create_timer(self._tick_period(), self._on_tick, clock=steady)
        self._stats_period = float(p["stats_period"])
        self._marker_period = 1.0 / float(p["marker_rate_hz"]) if float(p["marker_rate_hz"]) > 0 else 0.0

    def _tick_period(self) -> float:
        if self.rate_factor <= 0.0:
            return 0.001
        return min(max(self.dt / self.rate_factor / 2.0, 0.001), 0.02)

    def _set_rate_factor(self, value: float) -> None:
        """A checked run-time change of rate_factor (a double >= 0)."""
        self.rate_factor = value
        self._anchor(time.monotonic())
        self.timer.timer_period_ns = int(self._tick_period() * 1e9)

    # -- time -------------------------------------------------------------------------------
    @property
    def clock_ns(self) -> int:
        """Simulation time since the node started (not reset by ~/reset), ns."""
        return round(self.clock_steps * self.dt * 1e9)

    def _anchor(self, wall: float) -> None:
        self._anchor_wall = wall
        self._anchor_steps = self.clock_steps

    def _steps_due(self, wall: float) -> float:
        """Steps the wall-clock schedule asks for beyond those done (inf: unlimited rate)."""
        if self.rate_factor <= 0.0:
            return math.inf
        due = (wall - self._anchor_wall) * self.rate_factor / self.dt
        return self._anchor_steps + due - self.clock_steps

    def waiting_for_setpoint(self) -> bool:
        """True while ``setpoint_timeout`` holds the run: the newest setpoint is stamped too far
        behind the simulation clock (never before the first stamped setpoint)."""
        stamp = self._setpoint_stamp_ns
        return (self.setpoint_timeout_ns > 0 and stamp is not None
                and self.clock_ns - stamp > self.setpoint_timeout_ns)

    # -- the loop ---------------------------------------------------------------------------
    def _on_tick(self) -> None:
        self._warn.flush()
        wall = time.monotonic()
        if self.waiting_for_setpoint() and not self.paused:
            self._anchor(wall)  # resume on schedule, without a burst of the held steps
            self._warn("held", f"waiting for tendon_setpoint: the newest is stamped "
                       f"{(self._setpoint_stamp_ns or 0) * 1e-9:.3f} s, the simulation is at {self.clock_ns * 1e-9:.3f} s")
        elif self.paused:
            self._anchor(wall)
            if wall - self._last_idle_publish >= 1.0:
                self.publish_state(markers=True)
                self._last_idle_publish = wall
        else:
            end = wall + TICK_BUDGET
            while (not self.paused and self._steps_due(wall) >= 1.0 and wall < end
                   and not self.waiting_for_setpoint()):
                self.step_once()
                wall = time.monotonic()
            if self.rate_factor > 0 and self._steps_due(wall) > MAX_LAG * self.rate_factor / self.dt:
                self._anchor(wall)  # cannot keep up: drop the backlog instead of bursting
        self._maybe_log_stats(wall)

    def step_once(self) -> bool:
        """Ramp, step, publish; False (and paused) if the step diverged."""
        t0 = time.perf_counter()
        if self.command_source == "tendon_cmd":
            self.stage.advance(self.dt)
            names, values = self.stage.setpoints()
            self.sim.set_tendon_lengths(dict(zip(names, values, strict=True)))
        try:
            self.sim.step()
        except SimulationDiverged as exc:
            self.diverged = str(exc)
            self.paused = True
            self.get_logger().error(f"simulation diverged, paused (call ~/reset): {exc}")
            return False
        self.clock_steps += 1
        t1 = time.perf_counter()
        if self.clock_pub is not None:
            self.clock_pub.publish(ClockMsg(clock=ns_to_time(self.clock_ns)))
        if self.clock_steps % self.publish_every == 0:
            wall = time.monotonic()
            markers = wall - self._last_marker >= self._marker_period
            self.publish_state(markers=markers)
            if markers:
                self._last_marker = wall
        self.stats.add(t1 - t0, time.perf_counter() - t1, self.dt)
        return True

    def publish_state(self, markers: bool = True) -> None:
        """Publish truss/vertices, tendon_state and (``markers``) truss/markers now."""
        ns, f, sim = self.clock_ns, self.messages, self.sim
        self.vertices_pub.publish(conv.pointcloud2(f, sim.q, ns, self.frame_id))
        tensions = sim.tendon_tensions()
        self.state_pub.publish(conv.tendon_state(
            f, sim.tendon_names, sim.tendon_max_lengths(), sim.tendon_lengths(), tensions, ns, self.frame_id))
        if markers:
            # serialised from the arrays (conversions.marker_array_cdr), not a message object
            # per point
            self.markers_pub.publish(conv.marker_array_cdr(
                sim.q, self._edges, self._tendon_pairs, tensions, ns, frame_id=self.frame_id,
                tension_scale=float(self.p["tension_scale"])))

    def _maybe_log_stats(self, wall: float) -> None:
        if self._stats_period <= 0 or wall - self.stats.wall_start < self._stats_period:
            return
        s = self.stats.summary(wall)
        self.last_stats = s
        if s["steps"] > 0:
            target = f"{self.rate_factor:g}" if self.rate_factor > 0 else "max"
            self.get_logger().info(
                f"real-time factor {s['rtf']:.2f} (target {target}); step {s['step_ms']:.2f} ms, "
                f"publish {s['publish_ms']:.2f} ms per step; achievable ~{s['achievable_rtf']:.1f}x; "
                f"t = {self.clock_ns * 1e-9:.2f} s")
        self.stats = StepStats(wall_start=wall)

    # -- callbacks --------------------------------------------------------------------------
    def _on_command(self, msg: TendonCommand) -> None:
        result = self.stage.command(list(msg.names), list(msg.lengths))
        self._report(result)

    def _report(self, result: CommandResult) -> None:
        if not result.accepted:
            self._warn("rejected", f"tendon_cmd rejected: {result.reason}")
        elif result.reason:
            self._warn("clamped", f"tendon_cmd {result.reason}")
        if self.status_pub is not None:
            status = CommandStatus(accepted=result.accepted, reason=result.reason, names=list(result.names))
            status.header.stamp = ns_to_time(self.clock_ns)
            self.status_pub.publish(status)

    def _on_setpoint(self, msg: TendonCommand) -> None:
        result = validate_command(list(msg.names), list(msg.lengths), self.limits, clamp=True)
        if not result.accepted:
            self._warn("setpoint", f"tendon_setpoint ignored: {result.reason}")
            return
        self.sim.set_tendon_lengths(result.targets)
        self._note_setpoint_stamp(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)

    def _note_setpoint_stamp(self, stamp_ns: int) -> None:
        """Keep the newest setpoint stamp for ``setpoint_timeout``; an unstamped one (0) or one
        ahead of the simulation clock (a source on wall time) is not simulation time: warned
        about, and it never holds the run."""
        if self.setpoint_timeout_ns <= 0:
            return
        if stamp_ns <= 0:
            self._warn("stamp", "tendon_setpoint unstamped (0): setpoint_timeout ignores it")
            return
        if stamp_ns > self.clock_ns + self.setpoint_timeout_ns:
            self._warn("stamp", f"tendon_setpoint stamped {stamp_ns * 1e-9:.3f} s, ahead of the simulation "
                       f"({self.clock_ns * 1e-9:.3f} s): is its source on use_sim_time? (setpoint_timeout ignores it)")
            return
        self._setpoint_stamp_ns = max(stamp_ns, self._setpoint_stamp_ns or 0)

    def _on_reset(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        self.sim.reset()
        self.stage.reset()
        resumed = bool(self.diverged)
        if resumed:
            self.paused = False
        self.diverged = ""
        self._anchor(time.monotonic())
        self.publish_state(markers=True)
        resp.success = True
        resp.message = f"reset {self.scenario.name} to its initial state" + (" and resumed" if resumed else "")
        self.get_logger().info(resp.message)
        return resp

    def _on_pause(self, req: SetBool.Request, resp: SetBool.Response) -> SetBool.Response:
        self.paused = bool(req.data)
        self._anchor(time.monotonic())
        t = self.clock_ns * 1e-9
        resp.success = True
        resp.message = f"paused at t = {t:.3f} s" if self.paused else f"running from t = {t:.3f} s"
        if not self.paused and self.diverged:
            resp.message += f" (the state diverged before: {self.diverged}; ~/reset recovers)"
        self.get_logger().info(resp.message)
        return resp


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run trussbot_ros sim_node``."""
    return run_node("sim_node", SimNode, args, help_text=usage("sim_node", __doc__.split("\n\n")[0], PARAMETERS,
                                                                INTERFACES))


if __name__ == "__main__":
    sys.exit(main())
