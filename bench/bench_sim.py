"""Simulator benchmarks: the paper's runs, a dense reference step, and cost against N.

    .venv/bin/python bench/bench_sim.py [--quick] [--max-modules 1000] [--json out.json] [--no-profile]

Prints four tables:
1. the paper's runs — gripper 2311 steps, ring 1200 steps (gait on; the everting
   ``ring-mm-gravity`` and the default ``ring`` at the paper's gravity, that one also with
   ``chord_moves: 0`` or ``friction_stick: retry`` instead of the rings' settings) — wall time
   and steps/s,
   against the paper's MATLAB timings (25 s, 196.7 s on an i7-6700) and against a
   straightforward dense reference step of the same model run in this process (vertex-space
   12N system with the edge springs, dense numpy solve, then projection); each run once with
   the default linear predictor and once with ``predictor: quadratic``;
2. per-step cost against N (chains of N modules lying on the ground, gravity, friction,
   collision and two tendons on, timed once settled: ``settle_until_steady``), with the fitted
   exponent of cost ∝ N^p;
3. what the everting ring's Newton iterations come from: its first ``ABLATION_STEPS`` steps
   with the ground's friction, the ground itself or self-collision switched off, iterations per
   step and time against the full model in the same process;
4. what a step spends its time on (cProfile of 200 ring steps, by own time; ``--no-profile``
   skips it).
Timings are wall-clock, best of a few repeats; ratios are taken within the same process.
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import io
import json
import pstats
import time
from collections.abc import Callable, Iterable, Sequence
from functools import partial
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from trussbot_core.config import Scenario, load_scenario, scenario_from_dict
from trussbot_core.forces import gravity_forces, ground_contact, tendon_forces
from trussbot_core.integrator import Simulator
from trussbot_core.rigid import project_modules
from trussbot_core.springs import spring_energy, spring_hessian

PAPER_SECONDS = {"gripper": (2311, 25.0), "ring": (1200, 196.7)}
#: The configuration each paper run uses: the ring whose gait everts (docs/ring-weight.md).
RUN_CONFIGS = {"gripper": "gripper", "ring": "ring-mm-gravity"}
#: Every timed paper run: (row label, paper run, config, parameter overrides). The ring also at
#: the paper's gravity, the default ``ring`` that ``trussbot simulate ring`` runs (preloaded band
#: joints, torque limit, a cap of 60 iterations: docs/ring-weight.md), over the same 1200 gait
#: steps, and with ``chord_moves: 0`` or ``friction_stick: retry`` (the defaults elsewhere)
#: instead of the rings' 3 and ``every_move``, for the iterations each choice saves.
TIMED_RUNS: tuple[tuple[str, str, str, dict[str, str | int]], ...] = (
    ("gripper", "gripper", RUN_CONFIGS["gripper"], {}),
    ("ring", "ring", RUN_CONFIGS["ring"], {}),
    ("ring at 1 g (`ring`)", "ring", "ring", {}),
    ("ring at 1 g, `chord_moves: 0`", "ring", "ring", {"chord_moves": 0}),
    ("ring at 1 g, `friction_stick: retry`", "ring", "ring", {"friction_stick": "retry"}),
)


class DenseReference:
    """The model stepped the straightforward way: dense vertex-space (K + H_t + H_n + b/dt) Δq = F.

    Same forces as ``Simulator`` except self-collision and friction (left out: it is a cost
    baseline for the linear algebra the paper's formulation implies, not a second simulator);
    one linear solve per step, so its cost per step is compared with ours per Newton iteration
    times the iterations we take.
    """

    def __init__(self, scenario: Scenario) -> None:
        self.sim = Simulator(scenario)  # for templates, tendons and initial state
        self.truss = scenario.truss
        self.p = scenario.params
        self.q = self.sim.q.copy()
        self.gravity = gravity_forces(self.truss.module_mass, self.p.gravity)

    def step(self) -> None:
        p, q = self.p, self.q
        _, grad = spring_energy(self.truss, q, p.k_edge, p.k_joint)
        pairs = self.truss.tendon_pairs()
        t = tendon_forces(q, pairs, self.sim.tendon_max_lengths(), p.gamma_t)
        g = ground_contact(q, p.gamma_n, p.ground_d_min, p.ground_d_max)
        force = -grad + t.forces + self.gravity + (g.forces() if p.ground else 0.0)
        h = spring_hessian(self.truss, q, p.k_edge, p.k_joint).toarray()
        h += np.eye(len(h)) * (p.drag / p.dt)
        h[2::3, 2::3] += np.diag(g.stiffness)
        for k, (a, b) in enumerate(pairs):
            if t.tensions[k] > 0:
                u = t.directions[k]
                blk = p.gamma_t * np.outer(u, u)
                for i, j, sgn in ((a, a, 1), (b, b, 1), (a, b, -1), (b, a, -1)):
                    h[3 * i : 3 * i + 3, 3 * j : 3 * j + 3] += sgn * blk
        dq = np.linalg.solve(h, force.ravel()).reshape(q.shape)
        largest = np.max(np.linalg.norm(dq, axis=1))
        if largest > p.max_step:
            dq *= p.max_step / largest
        self.q = project_modules(q + dq, self.sim._templates)


def timed(fn: Callable[[], object], repeats: int = 3) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return float(best)


def markdown_table(columns: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    """A Markdown table of ``columns`` (header cells) and ``rows`` (already formatted cells)."""
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def repeat_step(step: Callable[[], object], n: int) -> None:
    """Call ``step`` ``n`` times (a timed run of a bare step loop)."""
    for _ in range(n):
        step()


def run_fresh(runner: Callable[[Simulator, int], None], scenario: Scenario, steps: int) -> None:
    """``runner`` (``run_gait``, ``run_gripper``) on a new simulator of ``scenario``."""
    runner(Simulator(scenario), steps)


#: Newton iterations of the last ``run_gait`` / ``run_gripper`` call.
ITERATIONS: list[int] = []


def run_gait(sim: Simulator, steps: int) -> None:
    """The ring gait as the experiment runs it (``scenarios.ring_schedule``)."""
    from trussbot_core.scenarios import ring_schedule

    first = sim.scenario.gait.targets(0) if sim.scenario.gait else {}
    start = {n: max(float(v), first[n]) for n, v in zip(sim.tendon_names, sim.tendon_lengths(), strict=True) if n in first}
    schedule = ring_schedule(sim.scenario, start) if sim.scenario.gait else None
    ITERATIONS.clear()
    for k in range(steps):
        if schedule is not None:
            sim.set_tendon_lengths(schedule(k)[0])
        ITERATIONS.append(sim.step().iterations)


def run_gripper(sim: Simulator, steps: int) -> None:
    """The gripper experiment's schedule (``scenarios.gripper_schedule``)."""
    from trussbot_core.scenarios import gripper_schedule

    schedule = gripper_schedule(sim, steps)
    ITERATIONS.clear()
    for k in range(steps):
        sim.set_tendon_lengths(schedule(k)[0])
        ITERATIONS.append(sim.step().iterations)


def paper_runs(quick: bool) -> list[dict[str, float | str]]:
    """Each paper run with the default (linear) predictor, against MATLAB and the dense
    reference, and again with ``predictor: quadratic`` (same process, same dense reference)."""
    rows: list[dict[str, float | str]] = []
    for name, run, config, overrides in TIMED_RUNS:
        steps, matlab = PAPER_SECONDS[run]
        runner = run_gait if run == "ring" else run_gripper
        scenario = load_scenario(config)
        scenario = dataclasses.replace(scenario, params=scenario.params.with_overrides(**overrides))
        ref = DenseReference(scenario)
        ref_steps = 20 if quick else 60
        ref_wall = timed(partial(repeat_step, ref.step, ref_steps), repeats=1) / ref_steps * steps
        for predictor in ("linear", "quadratic"):
            variant = dataclasses.replace(scenario, params=scenario.params.with_overrides(predictor=predictor))
            wall = timed(partial(run_fresh, runner, variant, steps), repeats=1 if quick else 3)
            iterations = float(np.mean(ITERATIONS))
            rows.append(
                {
                    "run": name if predictor == "linear" else f"{name}, quadratic predictor",
                    "steps": steps,
                    "wall_s": wall,
                    "steps_per_s": steps / wall,
                    "iterations_per_step": iterations,
                    "ms_per_iteration": 1e3 * wall / (iterations * steps),
                    "matlab_s": matlab,
                    "speedup_vs_matlab": matlab / wall,
                    "dense_reference_s": ref_wall,
                    "speedup_vs_dense": ref_wall / wall,
                }
            )
    return rows


def chain_on_ground(n: int) -> Scenario:
    data = {
        "name": f"chain{n}",
        "truss": {"builder": "chain", "modules": n},
        "tendons": [
            {"name": "t0", "a": [1, 1], "b": [min(6, n - 1), 2]},
            {"name": "t1", "a": [n - 2, 2], "b": [max(n - 7, 0), 1]},
        ],
    }
    return scenario_from_dict(data, f"<chain{n}>")


#: Steps ``settle_until_steady`` allows a chain to settle.
SETTLE_MAX_STEPS = 400


def settle_until_steady(sim: Simulator, max_steps: int = SETTLE_MAX_STEPS) -> int:
    """Step until three steps in a row converge within 2 Newton iterations (the chain has
    settled and its tendons have wound), at most ``max_steps``; returns the steps taken. Timing
    a chain still folding would measure steps at the iteration cap, not the steady cost."""
    calm = 0
    for k in range(max_steps):
        calm = calm + 1 if sim.step().iterations <= 2 else 0
        if calm == 3:
            return k + 1
    return max_steps


def scaling(max_modules: int, quick: bool) -> tuple[list[dict[str, float]], float]:
    sizes = [n for n in (31, 100, 300, 1000, 2000) if n <= max_modules]
    rows = []
    for n in sizes:
        sc = chain_on_ground(n)
        sim = Simulator(sc)
        sim.set_tendon_lengths({t.name: 0.8 * t.length for t in sc.truss.tendons})
        settled = settle_until_steady(sim)
        steps = 20 if quick else max(20, int(4000 / n))
        wall = timed(partial(repeat_step, sim.step, steps), repeats=2) / steps
        rows.append({"modules": n, "settle_steps": settled, "ms_per_step": 1e3 * wall, "us_per_module_step": 1e6 * wall / n})
    steady = [r for r in rows if r["settle_steps"] < SETTLE_MAX_STEPS]  # a chain still folding is not a steady cost
    ns = np.array([r["modules"] for r in steady], float)
    ts = np.array([r["ms_per_step"] for r in steady], float)
    exponent = float(np.polyfit(np.log(ns), np.log(ts), 1)[0]) if len(ns) > 1 else float("nan")
    return rows, exponent


#: Steps of the everting ring each ``ablation`` variant runs (a third of its 1200-step cycle).
ABLATION_STEPS = 400
#: The variants of ``ablation``: a label and the model parameters it changes.
ABLATION_VARIANTS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("everything on", {}),
    ("no self-collision", {"self_collision": False}),
    ("no friction", {"friction": False}),
    ("no ground (nor friction)", {"ground": False, "friction": False}),
)


def ablation(quick: bool) -> list[dict[str, float | str]]:
    """Iterations per step and cost of the everting ring's gait with one kind of term off."""
    base = load_scenario(RUN_CONFIGS["ring"])
    steps = ABLATION_STEPS // 2 if quick else ABLATION_STEPS
    rows: list[dict[str, float | str]] = []
    for label, changes in ABLATION_VARIANTS:
        scenario = dataclasses.replace(base, params=base.params.with_overrides(**changes))
        wall = timed(partial(run_fresh, run_gait, scenario, steps), repeats=1)
        iterations = np.array(ITERATIONS)
        rows.append(
            {
                "variant": label,
                "steps": steps,
                "iterations_per_step": float(iterations.mean()),
                "steps_at_cap": int(np.count_nonzero(iterations >= scenario.params.newton_max_iter)),
                "ms_per_iteration": 1e3 * wall / iterations.sum(),
                "wall_s": wall,
            }
        )
    full = float(rows[0]["wall_s"])
    for row in rows:
        row["time_vs_full"] = float(row["wall_s"]) / full
    return rows


def profile_ring(steps: int = 200) -> str:
    sim = Simulator(load_scenario("ring"))
    prof = cProfile.Profile()
    prof.enable()
    run_gait(sim, steps)
    prof.disable()
    out = io.StringIO()
    pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(12)
    return out.getvalue()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer repeats and steps")
    ap.add_argument("--max-modules", type=int, default=1000)
    ap.add_argument("--json", help="also write the tables to this file")
    ap.add_argument("--no-profile", action="store_true", help="skip the profile of the ring step")
    args = ap.parse_args()
    with threadpool_limits(1, user_api="blas"):
        rows = paper_runs(args.quick)
        paper_columns = ["run", "steps", "wall s", "steps/s", "Newton iterations / step", "ms / iteration",
                         "MATLAB s (i7-6700)", "× MATLAB", "dense reference s", "× dense"]
        print(markdown_table(paper_columns, (
            [str(r["run"]), str(r["steps"]), f"{r['wall_s']:.2f}", f"{r['steps_per_s']:.0f}", f"{r['iterations_per_step']:.1f}",
             f"{r['ms_per_iteration']:.3f}", str(r["matlab_s"]), f"{r['speedup_vs_matlab']:.0f}",
             f"{r['dense_reference_s']:.1f}", f"{r['speedup_vs_dense']:.1f}"]
            for r in rows)))
        scale, exponent = scaling(args.max_modules, args.quick)
        print("\n" + markdown_table(["modules", "settling steps", "ms / step", "µs / (module·step)"], (
            [str(s["modules"]), str(s["settle_steps"]), f"{s['ms_per_step']:.2f}", f"{s['us_per_module_step']:.1f}"] for s in scale)))
        print(f"\nfitted cost ∝ N^{exponent:.2f} (over the chains that settled within {SETTLE_MAX_STEPS} steps)")
        terms = ablation(args.quick)
        ablation_columns = ["ring-mm-gravity gait", "steps", "Newton iterations / step", "steps at the cap", "ms / iteration",
                            "wall s", "× everything on"]
        print("\n" + markdown_table(ablation_columns, (
            [str(t["variant"]), str(t["steps"]), f"{t['iterations_per_step']:.2f}", str(t["steps_at_cap"]),
             f"{t['ms_per_iteration']:.2f}", f"{t['wall_s']:.1f}", f"{t['time_vs_full']:.2f}"]
            for t in terms)))
        if not args.no_profile:
            print(profile_ring())
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"paper_runs": rows, "scaling": scale, "exponent": exponent, "ablation": terms}, fh, indent=2)


if __name__ == "__main__":
    main()
