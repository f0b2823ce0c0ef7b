"""sim_node's real-time factor on the ring, against the bare simulator in the same process.

    .venv/bin/python bench/bench_sim_node.py [--quick] [--json out.json]

The target (the ring-eversion issue): sim_node keeps >= 10x real time on the ring. Two rows:

1. **the default ring (1 g) at rest**: ``sim_node`` in this process (rate factor 0, as fast as
   it goes) publishing vertices, tendon state and /clock every step and markers at 10 Hz to a
   probe node on the same executor that counts them; measured after ``--settle`` s of
   simulation time. Baseline: the same ``Simulator`` object stepped bare, as many steps, right
   after;
2. **the everting ring-mm-gravity during its gait**: the main job (sim_node, actuation_node,
   gait_node and bag_recorder as four processes over DDS on this machine, rate factor 0), its
   real-time factor during the gait from /clock. Baseline: the core run of as many gait steps
   (``bench_sim.run_gait``) in this process.

Every DDS socket stays on 127.0.0.1 (``trussbot_ros.dds_env``) in a ROS_DOMAIN_ID of its own.
Wall-clock timings; the ratio node / core is the share of the simulator's speed the node keeps.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

from threadpoolctl import threadpool_limits

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_sim import markdown_table, run_gait

from trussbot_core.config import load_scenario
from trussbot_core.integrator import Simulator

#: The real-time factor sim_node is to keep on the ring.
TARGET_RTF = 10.0


def counter(counts: Counter[str], topic: str) -> Callable[[object], None]:
    """A subscription callback that counts the messages of ``topic`` in ``counts``."""

    def count(_message: object) -> None:
        counts.update([topic])

    return count


def ring_at_rest(settle_s: float, measure_s: float) -> dict[str, float | str]:
    """Row 1: sim_node on the settled 1 g ring in this process, then the bare simulator."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import PointCloud2
    from trussbot_msgs.msg import TendonState
    from visualization_msgs.msg import MarkerArray

    from trussbot_ros.main_job import spin_until
    from trussbot_ros.sim_node import SimNode, StepStats

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = SimNode(context=ctx, parameter_overrides=[
            Parameter("config", value="ring"), Parameter("rate_factor", value=0.0),
            Parameter("stats_period", value=0.0)])
        probe = rclpy.create_node("bench_probe", context=ctx)
        counts: Counter[str] = Counter()
        for msg_type, topic in ((PointCloud2, "truss/vertices"), (TendonState, "tendon_state"),
                                (MarkerArray, "truss/markers"), (Clock, "/clock")):
            probe.create_subscription(msg_type, topic, counter(counts, topic), 100)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        executor.add_node(probe)
        spin_until(executor, lambda: node.clock_ns * 1e-9 >= settle_s, 600.0, "the ring to settle")
        node.stats = StepStats(wall_start=time.monotonic())
        start_steps, start_wall = node.clock_steps, time.monotonic()
        spin_until(executor, lambda: time.monotonic() - start_wall >= measure_s, measure_s + 60.0, "the measurement")
        stats = node.stats.summary(time.monotonic())
        steps = node.clock_steps - start_steps
        t0 = time.perf_counter()
        for _ in range(steps):
            node.sim.step()
        core_wall = time.perf_counter() - t0
        dt = node.dt
        executor.shutdown()
        node.destroy_node()
        probe.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    core_rtf = steps * dt / core_wall
    return {"run": "ring (1 g) at rest, sim_node in-process", "steps": steps, "node_rtf": stats["rtf"],
            "step_ms": stats["step_ms"], "publish_ms": stats["publish_ms"], "core_rtf": core_rtf,
            "node_share": stats["rtf"] / core_rtf, "messages": sum(counts.values())}


def everting_gait(cycles: int) -> dict[str, float | str]:
    """Row 2: the main job's real-time factor during the gait, then the core run of the gait."""
    from trussbot_ros import main_job as mj

    with tempfile.TemporaryDirectory(prefix="bench_sim_node_") as out:
        opts = mj.JobOptions(cycles=cycles, rate_factor=0.0, out_dir=Path(out), quiet=True, timeout=900.0)
        result = mj.run_job(opts)
    scenario = load_scenario(opts.config)
    gait = scenario.gait
    assert gait is not None
    steps = cycles * len(gait.phases) * gait.steps_per_phase
    sim = Simulator(scenario)
    t0 = time.perf_counter()
    run_gait(sim, steps)
    core_rtf = steps * scenario.params.dt / (time.perf_counter() - t0)
    return {"run": f"{opts.config} gait ({cycles} cycle{'s' if cycles > 1 else ''}), main job",
            "steps": steps, "node_rtf": result.rtf, "step_ms": float("nan"), "publish_ms": float("nan"),
            "core_rtf": core_rtf, "node_share": result.rtf / core_rtf,
            "twist_deg": result.twist.twist_deg[0] if result.twist.twist_deg else float("nan")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="shorter measurement, one gait cycle")
    ap.add_argument("--settle", type=float, default=30.0, help="s of simulation time before row 1 is measured")
    ap.add_argument("--json", help="also write the rows to this file")
    args = ap.parse_args()
    if not args.settle >= 0.0:
        ap.error(f"--settle must be >= 0 s, got {args.settle}")

    from trussbot_ros import dds_env
    from trussbot_ros.main_job import claim_domain_id

    os.environ["ROS_DOMAIN_ID"] = str(claim_domain_id())
    dds_env.apply(os.environ)
    with threadpool_limits(1, user_api="blas"):
        rows = [ring_at_rest(args.settle, 4.0 if args.quick else 10.0), everting_gait(1 if args.quick else 2)]
    columns = ["run", "steps", "sim_node RTF", "step ms", "publish ms", "bare simulator RTF", "node / bare", "target"]
    print(markdown_table(columns, (
        [str(r["run"]), str(r["steps"]), f"{r['node_rtf']:.2f}",
         *(("–", "–") if "twist_deg" in r else (f"{r['step_ms']:.2f}", f"{r['publish_ms']:.2f}")),
         f"{r['core_rtf']:.2f}", f"{r['node_share']:.2f}", f">= {TARGET_RTF:g}"]
        for r in rows)))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
