"""trussbot optimize benchmark: evaluations per second on 1 and 2 Dask workers, the cost of one
evaluation, Dask's overhead per task, and the estimate for a 64-worker cluster.

    .venv/bin/python bench/bench_optimize.py [--evals 8] [--steps 40] [--objective gripper-opening] [--json out.json]

Measured in one process, in this order:
1. the cost of one evaluation in-process (``evaluate.evaluate``, no Dask), best and mean of
   ``--evals`` candidates drawn like the search's first generation;
2. Dask's overhead per task: a no-op task taking the scattered problem, on a 1-worker
   LocalCluster, submitted one at a time (round trip: what a worker waits between two
   evaluations at worst) and all at once (the scheduler's throughput);
3. evaluations per second on LocalClusters of 1 and 2 workers (the same ``--evals``
   candidates, submitted at once), and the ratio to the in-process rate;
4. the estimate for 64 workers: 64 / (evaluation + round trip), capped by the scheduler's
   throughput — and what a generation of λ candidates uses of them (⌈λ/64⌉ rounds).
Timings are wall-clock on a shared machine: ratios within the run are what carry over.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import numpy as np

from trussbot_core.optimize.evaluate import Candidate, Problem, dask_client, evaluate
from trussbot_core.optimize.objectives import EvalSettings
from trussbot_core.optimize.search import SearchSettings, make_problem

CONFIG = {"gripper-opening": "gripper", "two-chain-hardware": "two-chain", "ring-twist": "ring-mm-gravity"}


def noop(problem: Problem, k: int) -> int:
    """A task that does nothing with the scattered problem (measures Dask alone)."""
    return k


def candidates(problem: Problem, n: int, seed: int = 0) -> list[Candidate]:
    rng = np.random.default_rng(seed)
    start = problem.space.start()
    return [Candidate(k, np.clip(start + 0.25 * rng.standard_normal(len(start)), 0.0, 1.0), None) for k in range(n)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objective", default="gripper-opening", choices=sorted(CONFIG))
    ap.add_argument("--evals", type=int, default=8)
    ap.add_argument("--steps", type=int, default=40, help="simulation steps per evaluation (gripper total)")
    ap.add_argument("--cycles", type=int, default=None)
    ap.add_argument("--noop-tasks", type=int, default=200)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    settings = SearchSettings(config=CONFIG[args.objective], objective=args.objective, eval=EvalSettings(steps=args.steps, cycles=args.cycles))
    problem = make_problem(settings)
    cands = candidates(problem, args.evals)
    report: dict[str, object] = {"objective": args.objective, "steps": args.steps, "evals": args.evals, "load_avg_start": os.getloadavg()[0]}

    evaluate(problem, cands[0])  # warm: imports, caches
    times = []
    for c in cands:
        o = evaluate(problem, c)
        times.append(o.wall_time_s)
        assert not o.error, o.error
    t_eval = float(np.mean(times))
    report["in_process_eval_s"] = {"mean": t_eval, "best": float(np.min(times))}
    print(f"1. one evaluation in-process ({args.objective}, {args.steps} steps): mean {t_eval:.3f} s, best {min(times):.3f} s ({1 / t_eval:.2f} evals/s)")

    with dask_client(workers=1) as client:
        shared = client.scatter(problem, broadcast=True)
        client.submit(noop, shared, -1, pure=False).result()
        t0 = time.perf_counter()
        for k in range(args.noop_tasks // 4):
            client.submit(noop, shared, k, pure=False).result()
        round_trip = (time.perf_counter() - t0) / (args.noop_tasks // 4)
        t0 = time.perf_counter()
        client.gather([client.submit(noop, shared, k, pure=False) for k in range(args.noop_tasks)])
        per_task = (time.perf_counter() - t0) / args.noop_tasks
    report["dask_round_trip_s"] = round_trip
    report["dask_per_task_batch_s"] = per_task
    print(f"2. Dask per task: round trip {1e3 * round_trip:.2f} ms (one at a time), {1e3 * per_task:.2f} ms batched ({1 / per_task:.0f} tasks/s)")

    rates = {}
    for workers in (1, 2):
        with dask_client(workers=workers) as client:
            shared = client.scatter(problem, broadcast=True)
            client.gather([client.submit(evaluate, shared, cands[k % len(cands)], pure=False) for k in range(workers)])  # warm every worker
            t0 = time.perf_counter()
            outs = client.gather([client.submit(evaluate, shared, c, pure=False) for c in cands])
            wall = time.perf_counter() - t0
            assert all(not o.error for o in outs), [o.error for o in outs]
        rates[workers] = args.evals / wall
        print(f"3. {workers} worker(s): {args.evals} evaluations in {wall:.2f} s = {rates[workers]:.2f} evals/s "
              f"({rates[workers] * t_eval:.2f}x the in-process rate)")
    report["evals_per_s"] = rates

    w = 64
    ideal = w / (t_eval + round_trip)
    capped = min(ideal, 1.0 / per_task)
    report["estimate_64_workers_evals_per_s"] = capped
    print(f"4. 64 workers: 64 / ({t_eval:.3f} s + {1e3 * round_trip:.2f} ms) = {ideal:.1f} evals/s; scheduler cap {1 / per_task:.0f} tasks/s -> {capped:.1f} evals/s")
    for lam in (7, 13, 64, 128):
        rounds = math.ceil(lam / w)
        print(f"   a generation of {lam:>3} candidates: {rounds} round(s), {lam / (rounds * w):.0%} of the workers busy, {lam / (rounds * (t_eval + round_trip)):.1f} evals/s")
    report["load_avg_end"] = os.getloadavg()[0]
    print(f"load average {report['load_avg_start']:.1f} at the start, {report['load_avg_end']:.1f} at the end (2 cores)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=1)


if __name__ == "__main__":
    main()
