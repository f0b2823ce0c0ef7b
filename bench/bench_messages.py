"""Benchmark: the truss's MarkerArray as rclpy message objects against CDR bytes written from its
arrays (``conversions.marker_array_cdr``), on the ring and the gripper (one process; the two are
checked to deserialise to the same message first).

Run: ``python bench/bench_messages.py [--repeat 5] [--number 50]``.

Rows per truss: building the message from objects, rclpy serialising it (what a publish does
with an object before DDS sends it), both together, and writing the bytes directly. Times are
the best of ``--repeat`` runs of ``--number`` calls; ratio = objects (build + serialise) / bytes.
No DDS is started.
"""

from __future__ import annotations

import argparse
import sys
import timeit
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_sim import markdown_table

from trussbot_core.config import load_scenario
from trussbot_core.integrator import Simulator
from trussbot_ros import conversions as conv

TRUSSES = ("ring-mm-gravity", "gripper")


def best_ms(fn: Callable[[], object], repeat: int, number: int) -> float:
    """Best time of one call of ``fn`` over ``repeat`` runs of ``number`` calls, ms."""
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e3


def rows_for(config: str, repeat: int, number: int) -> list[list[str]]:
    """The four timings of one truss a few steps into its run, as table cells."""
    from rclpy.serialization import deserialize_message, serialize_message
    from visualization_msgs.msg import MarkerArray

    sc = load_scenario(config)
    sim = Simulator(sc)
    for _ in range(3):
        sim.step()
    args = (sim.q, sc.truss.edges(), sc.truss.tendon_pairs(), sim.tendon_tensions(), 123_456_789)
    factory = conv.RclpyMessages()
    built = conv.marker_array(factory, *args)
    if deserialize_message(conv.marker_array_cdr(*args), MarkerArray) != deserialize_message(serialize_message(built), MarkerArray):
        raise SystemExit(f"{config}: the CDR bytes do not deserialise to the built message")
    build = best_ms(lambda: conv.marker_array(factory, *args), repeat, number)
    serialise = best_ms(lambda: serialize_message(built), repeat, number)
    direct = best_ms(lambda: conv.marker_array_cdr(*args), repeat, number)
    points = sum(len(m.points) for m in built.markers)
    return [[f"{config} ({points} points)", f"{build:.3f}", f"{serialise:.3f}", f"{build + serialise:.3f}", f"{direct:.3f}", f"{(build + serialise) / direct:.1f}"]]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5, help="runs per timing (best is kept)")
    ap.add_argument("--number", type=int, default=50, help="calls per run")
    args = ap.parse_args()
    if args.repeat < 1 or args.number < 1:
        ap.error(f"--repeat and --number must be >= 1, got {args.repeat} and {args.number}")
    rows = [row for config in TRUSSES for row in rows_for(config, args.repeat, args.number)]
    columns = ["MarkerArray of", "objects: build ms", "rclpy serialise ms", "objects total ms", "CDR bytes ms", "ratio"]
    print(markdown_table(columns, rows))


if __name__ == "__main__":
    main()
