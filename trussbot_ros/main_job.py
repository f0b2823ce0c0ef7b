"""The main job: the ring gait end to end through the ROS nodes, over DDS on this machine.

Starts ``sim_node`` (``command_source: tendon_setpoint``, publishing ``/clock``),
``actuation_node``, ``gait_node`` and ``bag_recorder`` as separate processes (all but the
simulator on ``use_sim_time``) on one ROS_DOMAIN_ID with DDS kept on this machine
(``trussbot_ros.dds_env``: by default every socket on 127.0.0.1); waits until the recorder has
subscribed to every topic; lets the ring settle;
runs the gait for ``--cycles`` cycles; stops every process with SIGINT; reads the bag back with
rosbags; prints the twist per cycle and writes a plot.

Twist: the angle of a tracked module edge to the ground plane, measured in the ring's local
cross-section — the plane spanned by the vertical and the horizontal direction from the ring's
centre to the module (``trussbot_core.experiments.ring.meridian_angle``, the core's own ring
metric), unwrapped over time; its change over a gait cycle is that cycle's twist (eversion
turns it by a full turn per cycle in the ideal layout).

    bash scripts/run-main.sh [--cycles N] [--rate-factor R] [--out DIR] ...
"""

from __future__ import annotations

import argparse
import fcntl
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from trussbot_core.experiments.ring import all_edge_angle_series, edge_angle_series

from .dds_env import DdsConfigError, dds_environment
from .dds_env import apply as dds_apply

NODES = ("sim_node", "actuation_node", "gait_node", "bag_recorder")
#: Relative names, as the nodes use them: all of them move with ``--namespace``.
RECORDED_TOPICS = ["truss/vertices", "tendon_state", "tendon_cmd", "tendon_setpoint",
                   "tendon_cmd_status", "gait_status", "truss/markers"]
#: Topics the recorder must have subscribed before the gait starts.
REQUIRED_TOPICS = ["truss/vertices", "tendon_state", "tendon_cmd", "tendon_setpoint", "gait_status"]


def in_namespace(namespace: str, name: str) -> str:
    """The absolute name of the relative ``name`` in ``namespace`` ('' or '/': the root)."""
    return f"{namespace.rstrip('/')}/{name}" if not name.startswith("/") else name
TRACKED_EDGE = (0, 0, 1)  # module, corner a, corner b


# =========================================================================== the metric
def twist_per_cycle(times: np.ndarray, angles: np.ndarray, boundaries: Sequence[float]) -> np.ndarray:
    """(C,) change of the unwrapped ``angles`` (rad) over each cycle [b_k, b_k+1] (rad),
    linearly interpolated at the ``boundaries`` (C + 1 times, s)."""
    if len(boundaries) < 2:
        return np.zeros(0)
    at = np.interp(np.asarray(boundaries, dtype=float), np.asarray(times, dtype=float), angles)
    return np.diff(at)


def cycle_boundaries(status: Sequence[tuple[float, bool, int, int]], cycles: int | None = None) -> list[float]:
    """Start time of every gait cycle and the end of the last one from /gait_status samples
    ``(t, running, cycle, phase)`` in time order: the first running sample, each first sample
    of a new cycle count, and the first stopped sample after running (``cycles`` caps)."""
    bounds: list[float] = []
    current = None
    for t, running, cycle, _phase in status:
        if running and current is None:
            bounds.append(t)
            current = cycle
        elif current is not None and (cycle != current or not running):
            bounds.append(t)
            current = cycle
            if not running:
                break
    return bounds[: cycles + 1] if cycles is not None else bounds


# =========================================================================== reading a bag
@dataclass
class RunData:
    """What the analysis needs from a bag: sim times (s), vertices (F, V, 3) m, gait status."""

    times: np.ndarray
    frames: np.ndarray
    status: list[tuple[float, bool, int, int]]
    tendon_times: np.ndarray
    tendon_names: list[str]
    max_lengths: np.ndarray
    counts: dict[str, int]


def read_run(bag: Path, namespace: str = "") -> RunData:
    """Vertices, gait status and tendon state of a bag (header stamps, s) of the robot in
    ``namespace``."""
    from rosbags.highlevel import AnyReader

    from trussbot_ros.offline_bag import typestore

    from .conversions import pointcloud2_xyz

    times, frames, status, t_times, maxl = [], [], [], [], []
    names: list[str] = []
    vertices, gait_status = in_namespace(namespace, "truss/vertices"), in_namespace(namespace, "gait_status")
    wanted = {vertices, gait_status, in_namespace(namespace, "tendon_state")}
    with AnyReader([Path(bag)], default_typestore=typestore()) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        conns = [c for c in reader.connections if c.topic in wanted]
        for conn, _ts, raw in reader.messages(connections=conns):
            msg: Any = reader.deserialize(raw, conn.msgtype)
            t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            if conn.topic == vertices:
                times.append(t)
                frames.append(pointcloud2_xyz(msg))
            elif conn.topic == gait_status:
                status.append((t, bool(msg.running), int(msg.cycle), int(msg.phase)))
            else:
                names = list(msg.names)
                t_times.append(t)
                maxl.append(np.array(msg.max_lengths, dtype=np.float64))
    order = np.argsort(times, kind="stable")
    return RunData(np.asarray(times)[order], np.asarray(frames)[order] if frames else np.zeros((0, 0, 3)),
                   sorted(status), np.asarray(t_times), names,
                   np.asarray(maxl) if maxl else np.zeros((0, 0)), counts)


# =========================================================================== analysis
@dataclass
class TwistResult:
    tracked_edge: tuple[int, int, int]
    boundaries: list[float]
    twist_deg: list[float]                 # per cycle, tracked edge
    mean_twist_deg: list[float]            # per cycle, mean over every module's edge a-b
    centroid_drift_m: list[float]          # per cycle, horizontal centroid displacement


def analyse(run: RunData, cycles: int | None = None, edge: tuple[int, int, int] = TRACKED_EDGE) -> TwistResult:
    bounds = cycle_boundaries(run.status, cycles)
    if len(run.times) == 0 or len(bounds) < 2:
        return TwistResult(edge, bounds, [], [], [])
    module, a, b = edge
    every = all_edge_angle_series(run.frames, (a, b))  # (S, N) each module's edge a-b
    all_modules = np.array([twist_per_cycle(run.times, every[:, m], bounds) for m in range(every.shape[1])])
    tracked = all_modules[module]
    centroid = run.frames.mean(axis=1)[:, :2]
    at = np.stack([np.interp(bounds, run.times, centroid[:, k]) for k in range(2)], axis=1)
    drift = np.linalg.norm(np.diff(at, axis=0), axis=1)
    return TwistResult(edge, [float(x) for x in bounds], np.degrees(tracked).tolist(),
                       np.degrees(all_modules.mean(axis=0)).tolist(), drift.tolist())


def plot(run: RunData, result: TwistResult, path: Path) -> Path:
    """Tracked-edge angle and tendon maximum lengths over simulation time, cycle boundaries."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    module, a, b = result.tracked_edge
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    if len(run.times):
        ax1.plot(run.times, np.degrees(edge_angle_series(run.frames, module, (a, b))), lw=1.4,
                 label=f"module {module} edge v{a}-v{b}")
    for t in result.boundaries:
        ax1.axvline(t, color="0.6", ls="--", lw=0.8)
        ax2.axvline(t, color="0.6", ls="--", lw=0.8)
    title = ", ".join(f"cycle {k + 1}: {v:+.1f}°" for k, v in enumerate(result.twist_deg)) or "no complete cycle"
    ax1.set(ylabel="edge angle to ground, unwrapped (°)", title=f"ring twist per gait cycle — {title}")
    ax1.legend(loc="best")
    if run.max_lengths.size:
        for k, name in enumerate(run.tendon_names):
            ax2.plot(run.tendon_times, 1e3 * run.max_lengths[:, k], lw=1.0, label=name)
        ax2.legend(ncol=5, fontsize=7, loc="upper right")
    ax2.set(xlabel="simulation time (s)", ylabel="tendon max length (mm)")
    if result.boundaries:
        pad = 0.05 * (result.boundaries[-1] - result.boundaries[0] + 1e-9)
        ax1.set_xlim(result.boundaries[0] - pad, result.boundaries[-1] + pad)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


# =========================================================================== processes
@dataclass
class JobOptions:
    cycles: int = 2
    config: str = "ring-mm-gravity"     # the ring that everts (docs/ring-weight.md)
    rate_factor: float = 5.0             # sim s per wall s; 0 = as fast as it goes
    step_duration: float = 0.0          # s of sim time per phase; 0 = config (steps_per_phase * dt)
    settle: float = 1.0                 # s of sim time before the gait starts
    publish_every: int = 1
    tendon_speed: float = 0.1           # m/s: the ring configurations' tendon_speed
    out_dir: Path = Path("out/main_job")
    timeout: float = 600.0              # s wall for the whole run
    quiet: bool = False
    namespace: str = ""                 # e.g. /robot1: every node's topics and services move there
    setpoint_timeout: float = 0.2       # sim s: sim_node holds while the setpoints are older (0: never)


@dataclass
class JobResult:
    bag: Path
    plot: Path
    twist: TwistResult
    rtf: float
    wall_s: float
    gait_wall_s: float
    counts: dict[str, int] = field(default_factory=dict)
    returncodes: dict[str, int | None] = field(default_factory=dict)


def node_commands(opts: JobOptions, bag: Path) -> dict[str, list[str]]:
    """argv of every node process."""
    py = [sys.executable, "-m"]
    ns = ["-r", f"__ns:={opts.namespace}"] if opts.namespace else []
    sim_time = [*ns, "-p", "use_sim_time:=true"]
    return {
        "sim_node": [*py, "trussbot_ros.sim_node", "--ros-args", *ns, "-p", f"config:={opts.config}",
                     "-p", f"rate_factor:={opts.rate_factor}", "-p", "command_source:=tendon_setpoint",
                     "-p", f"publish_every:={opts.publish_every}", "-p", "start_paused:=true",
                     "-p", "stats_period:=2.0", "-p", f"setpoint_timeout:={opts.setpoint_timeout}"],
        "actuation_node": [*py, "trussbot_ros.actuation_node", "--ros-args", *sim_time,
                           "-p", f"config:={opts.config}", "-p", f"tendon_speed:={opts.tendon_speed}"],
        "gait_node": [*py, "trussbot_ros.gait_node", "--ros-args", *sim_time, "-p", f"config:={opts.config}",
                      "-p", f"cycles:={opts.cycles}", "-p", f"step_duration:={opts.step_duration}",
                      "-p", "autostart:=false"],
        "bag_recorder": [*py, "trussbot_ros.bag_recorder", "--ros-args", *sim_time, "-p", f"output:={bag}",
                         "-p", f"topics:=[{','.join(RECORDED_TOPICS)}]", "-p", "discovery_period:=0.2"],
    }


def ros_env(base: dict[str, str] | None = None) -> dict[str, str]:
    """Environment of the node processes: this domain, DDS on this machine (dds_env)."""
    env = dds_environment(os.environ if base is None else base)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def start_nodes(opts: JobOptions, bag: Path, log_dir: Path) -> dict[str, subprocess.Popen[bytes]]:
    log_dir.mkdir(parents=True, exist_ok=True)
    procs: dict[str, subprocess.Popen[bytes]] = {}
    env = ros_env()
    for name, argv in node_commands(opts, bag).items():
        log = (log_dir / f"{name}.log").open("wb")
        procs[name] = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                       env=env, start_new_session=True)
        log.close()
    return procs


def stop_nodes(procs: dict[str, subprocess.Popen[bytes]], timeout: float = 15.0) -> dict[str, int | None]:
    """SIGINT in order (gait, actuation, sim, recorder last), then SIGTERM/SIGKILL stragglers."""
    order = ["gait_node", "actuation_node", "sim_node", "bag_recorder"]
    for name in order:
        proc = procs.get(name)
        if proc is None or proc.poll() is not None:
            continue
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.terminate()
            try:
                proc.wait(5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    return {name: proc.returncode for name, proc in procs.items()}


class Orchestrator:
    """The job's own rclpy node: graph checks, the gait start service, /clock and /gait_status."""

    def __init__(self, namespace: str = "") -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from trussbot_msgs.msg import GaitStatus, TendonCommand

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("main_job", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.clock: list[tuple[float, float]] = []   # (wall, sim) samples
        self.status: list[Any] = []
        self.setpoints = 0
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.node.create_subscription(Clock, "/clock", self._on_clock, qos)
        self.namespace = namespace
        self.node.create_subscription(GaitStatus, in_namespace(namespace, "gait_status"), self.status.append, 50)
        self.node.create_subscription(TendonCommand, in_namespace(namespace, "tendon_setpoint"), self._on_setpoint, 10)

    def _on_clock(self, msg: Any) -> None:
        self.clock.append((time.monotonic(), msg.clock.sec + 1e-9 * msg.clock.nanosec))

    def _on_setpoint(self, _msg: Any) -> None:
        self.setpoints += 1

    @property
    def sim_time(self) -> float:
        return self.clock[-1][1] if self.clock else 0.0

    def spin_until(self, predicate: Callable[[], bool], timeout: float, what: str,
                   procs: dict[str, subprocess.Popen[bytes]] | None = None) -> None:
        spin_until(self.executor, predicate, timeout, what, procs)

    def recorder_subscribed(self, topics: Sequence[str]) -> bool:
        return all(any(i.node_name == "bag_recorder" for i in self.node.get_subscriptions_info_by_topic(
            in_namespace(self.namespace, t))) for t in topics)

    def call(self, srv_type: Any, service: str, request: Any, timeout: float = 10.0) -> Any:
        client = self.node.create_client(srv_type, service)
        self.spin_until(client.service_is_ready, timeout, f"service {service}")
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f"answer of {service}")
        return future.result()

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def spin_until(executor: Any, predicate: Callable[[], bool], timeout: float, what: str,
               procs: dict[str, subprocess.Popen[bytes]] | None = None) -> None:
    """Spin ``executor`` until ``predicate()`` holds; TimeoutError after ``timeout`` s (wall),
    RuntimeError as soon as one of ``procs`` has exited."""
    deadline = time.monotonic() + timeout
    while not predicate():
        for name, proc in (procs or {}).items():
            if proc.poll() is not None:
                raise RuntimeError(f"{name} exited with {proc.returncode} while waiting for {what}")
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {what}")
        executor.spin_once(timeout_sec=0.05)


def _rtf(samples: list[tuple[float, float]], t0: float, t1: float) -> float:
    inside = [(w, s) for w, s in samples if t0 <= s <= t1]
    if len(inside) < 2 or inside[-1][0] <= inside[0][0]:
        return math.nan
    return (inside[-1][1] - inside[0][1]) / (inside[-1][0] - inside[0][0])


def _gait_done(status: list[Any], cycles: int) -> bool:
    started = any(s.running for s in status)
    return started and not status[-1].running and status[-1].cycle >= cycles


def _drive(orch: Orchestrator, procs: dict[str, subprocess.Popen[bytes]], opts: JobOptions,
           say: Callable[[str], None], deadline: float) -> tuple[float, float, float]:
    """Wait for the graph, settle, run the gait. Returns (gait start sim s, end sim s, wall s)."""
    from std_srvs.srv import SetBool, Trigger

    def left() -> float:
        return max(deadline - time.monotonic(), 1.0)
    orch.spin_until(lambda: orch.recorder_subscribed(REQUIRED_TOPICS), left(),
                    "bag_recorder to subscribe to every topic (sim_node loads the ring first)", procs)
    say("all nodes up; recorder subscribed")
    orch.call(SetBool, in_namespace(opts.namespace, "sim_node/pause"), SetBool.Request(data=False), left())
    orch.spin_until(lambda: orch.sim_time >= opts.settle and orch.setpoints > 0, left(),
                    "the ring to settle and the first setpoints", procs)
    start_sim, start_wall = orch.sim_time, time.monotonic()
    response = orch.call(Trigger, in_namespace(opts.namespace, "gait_node/start"), Trigger.Request(), left())
    say(f"gait started at t = {start_sim:.2f} s: {response.message}")
    orch.spin_until(lambda: bool(orch.status) and _gait_done(orch.status, opts.cycles), left(),
                    f"{opts.cycles} gait cycles", procs)
    end_sim = orch.sim_time
    gait_wall = time.monotonic() - start_wall
    # a little more simulation so that the recorder has the end of the last cycle
    orch.spin_until(lambda: orch.sim_time >= end_sim + 0.5, left(), "the run-out", procs)
    return start_sim, end_sim, gait_wall


def run_job(opts: JobOptions) -> JobResult:
    """Run the main job (see the module docstring) in the current ROS_DOMAIN_ID."""
    say: Callable[[str], None] = (lambda _m: None) if opts.quiet else (lambda m: print(f"[main_job] {m}", flush=True))
    out = Path(opts.out_dir)
    bag = out / "bag"
    if bag.exists():
        shutil.rmtree(bag)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    deadline = t0 + opts.timeout
    say(f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')} discovery={ros_env()['ROS_AUTOMATIC_DISCOVERY_RANGE']}; "
        f"starting {', '.join(NODES)} (logs in {out / 'logs'})")
    procs = start_nodes(opts, bag, out / "logs")
    orch: Orchestrator | None = None
    try:
        orch = Orchestrator(opts.namespace)
        start_sim, end_sim, gait_wall = _drive(orch, procs, opts, say, deadline)
        rtf = _rtf(orch.clock, start_sim, end_sim)
    finally:
        if orch is not None:
            orch.close()
        codes = stop_nodes(procs)
    say(f"nodes stopped (exit codes {codes}); reading {bag}")
    run = read_run(bag, opts.namespace)
    twist = analyse(run, opts.cycles)
    png = plot(run, twist, out / "twist.png")
    result = JobResult(bag, png, twist, rtf, time.monotonic() - t0, gait_wall, run.counts, codes)
    (out / "summary.json").write_text(json.dumps(asdict(result), default=str, indent=2))
    return result


def report(result: JobResult) -> str:
    module, a, b = result.twist.tracked_edge
    lines = [f"twist per gait cycle (module {module} edge v{a}-v{b}, angle to the ground plane, unwrapped):"]
    for k, deg in enumerate(result.twist.twist_deg):
        lines.append(f"  cycle {k + 1}: {deg:+8.2f} deg   (mean over all modules {result.twist.mean_twist_deg[k]:+8.2f} deg,"
                     f" centroid drift {1e3 * result.twist.centroid_drift_m[k]:.1f} mm)")
    if not result.twist.twist_deg:
        lines.append("  no complete gait cycle in the bag")
    else:
        lines.append(f"  total: {sum(result.twist.twist_deg):+.2f} deg over {len(result.twist.twist_deg)} cycles")
    lines += [(f"real-time factor during the gait: {result.rtf:.2f}; gait {result.gait_wall_s:.1f} s wall, "
              f"job {result.wall_s:.1f} s wall"),
              f"bag: {result.bag} ({sum(result.counts.values())} messages: "
              + ", ".join(f"{t} {n}" for t, n in sorted(result.counts.items())) + ")",
              f"plot: {result.plot}"]
    return "\n".join(lines)


# =========================================================================== entry point
_domain_lock: IO[str] | None = None


def claim_domain_id() -> int:
    """TRUSSBOT_ROS_DOMAIN_ID, else a ROS_DOMAIN_ID (1..101) no other live process claimed in
    $TMPDIR/trussbot-ros-domains (the scheme of test/conftest.py), held while this runs."""
    global _domain_lock
    if os.environ.get("TRUSSBOT_ROS_DOMAIN_ID"):
        return int(os.environ["TRUSSBOT_ROS_DOMAIN_ID"])
    lock_dir = Path(tempfile.gettempdir()) / "trussbot-ros-domains"
    lock_dir.mkdir(exist_ok=True)
    for k in range(101):
        domain = 1 + (os.getpid() + k) % 101
        f = (lock_dir / f"{domain}.lock").open("w")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        _domain_lock = f
        return domain
    raise RuntimeError(f"no free ROS_DOMAIN_ID in {lock_dir}")


def parse_args(argv: Sequence[str] | None) -> JobOptions:
    d = JobOptions()
    ap = argparse.ArgumentParser(prog="run-main.sh", description=__doc__.split("\n\n")[0])
    ap.add_argument("--cycles", type=int, default=d.cycles, help="gait cycles (default %(default)s)")
    ap.add_argument("--config", default=d.config, help="configuration with a gait (default %(default)s)")
    ap.add_argument("--rate-factor", type=float, default=d.rate_factor,
                    help="sim_node rate factor, 0 = as fast as possible (default %(default)s)")
    ap.add_argument("--step-duration", type=float, default=d.step_duration,
                    help="s of simulation time per gait phase, 0 = the config's (default)")
    ap.add_argument("--settle", type=float, default=d.settle, help="s of sim time before the gait (default %(default)s)")
    ap.add_argument("--publish-every", type=int, default=d.publish_every, help="sim steps per published state")
    ap.add_argument("--tendon-speed", type=float, default=d.tendon_speed, help="actuation ramp speed, m/s")
    ap.add_argument("--out", type=Path, default=d.out_dir, help="output directory (default %(default)s)")
    ap.add_argument("--timeout", type=float, default=d.timeout, help="s wall for the whole run")
    ap.add_argument("--namespace", default=d.namespace, metavar="NS",
                    help="run the robot's nodes in this namespace (e.g. /robot1; default: the root)")
    ap.add_argument("--setpoint-timeout", type=float, default=d.setpoint_timeout,
                    help=("s of sim time: sim_node holds while actuation_node's newest setpoint is older, so a "
                          "starved process delays the run instead of the tendons (0: never; default %(default)s)"))
    a = ap.parse_args(argv)
    if a.cycles < 1:
        ap.error("--cycles must be >= 1")
    if a.namespace and not a.namespace.startswith("/"):
        ap.error("--namespace must be absolute (e.g. /robot1)")
    from .actuation_node import PARAMETERS as ACTUATION_PARAMETERS  # the job runs it at its default rate

    shortest = 2.0 / float(ACTUATION_PARAMETERS["rate_hz"].default)
    if not (a.setpoint_timeout == 0.0 or a.setpoint_timeout >= shortest):
        # shorter: the simulator would hold before actuation_node's clock reaches its next tick
        ap.error(f"--setpoint-timeout must be 0 (never hold) or >= {shortest:g} s (two actuation_node "
                 f"periods), got {a.setpoint_timeout}")
    return JobOptions(a.cycles, a.config, a.rate_factor, a.step_duration, a.settle, a.publish_every,
                      a.tendon_speed, a.out, a.timeout, namespace=a.namespace.rstrip("/"),
                      setpoint_timeout=a.setpoint_timeout)


def main(argv: Sequence[str] | None = None) -> int:
    opts = parse_args(argv)
    os.environ["ROS_DOMAIN_ID"] = str(claim_domain_id())
    try:
        dds_apply(os.environ)
    except DdsConfigError as exc:
        print(f"[main_job] {exc}", file=sys.stderr)
        return 2
    try:
        result = run_job(opts)
    except (TimeoutError, RuntimeError) as exc:
        print(f"[main_job] failed: {exc} (see {opts.out_dir / 'logs'})", file=sys.stderr)
        return 1
    print(report(result), flush=True)
    return 0 if result.twist.twist_deg else 1


if __name__ == "__main__":
    sys.exit(main())
