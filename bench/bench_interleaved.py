"""Two versions of the simulator in one process, stepping the same run in turn, a chunk at a time.

    .venv/bin/python bench/bench_interleaved.py OLD [--runs ring-1g ring gripper] [--rounds 5] [--chunk 50] [--json out.json]

``bench_versions.py`` times two versions on two cores at once. On this machine the two cores'
speeds still drift apart within a round (docs/performance.md: up to 1.7× within minutes), which
hides a change of a few per cent. Here both versions live in one process: OLD's
``trussbot_core`` (and its ``config/``) is exported by ``git archive`` and imported under another
package name (its imports are relative), and the working tree's is imported as itself. Each
round builds both simulators of a run and steps them in turn, ``--chunk`` steps each, the order
swapped from chunk to chunk, so that every stretch of the machine's speed falls on both alike:
two runs of the same code come out within about 2 % of each other. A first, untimed round
compiles both versions' kernels (numba caches OLD's in its export) and checks whether the final
states and every StepInfo are equal to the bit.

A revision from before the Newton step (such as ``62191e2^``, the single linear step the
ring-eversion issue's speed targets were set against) runs its own configs of the schedules'
names, driven as its own ``bench_sim`` drove them, one linear solve a step. BLAS runs
single-threaded, as in every benchmark. ``--json`` is rewritten after every round, so an
interrupted comparison keeps the rounds it finished.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_versions

#: The package name OLD's ``trussbot_core`` is imported under.
ALIAS = "trussbot_core_old"
#: run name → (config, schedule): the paper's two runs (``bench_sim.RUN_CONFIGS``) and the ring
#: gait at the paper's gravity on the default ``ring``.
RUNS = {"ring-1g": ("ring", "ring"), "ring": ("ring-mm-gravity", "ring"), "gripper": ("gripper", "gripper")}
STEPS = {"ring": 1200, "gripper": 2311}


@dataclass(frozen=True)
class Round:
    """One round of one run: both versions' wall time (s) and Newton iterations."""

    run: str
    round: int
    old_s: float
    new_s: float
    old_iterations: int
    new_iterations: int

    @property
    def ratio(self) -> float:
        """new / old wall time."""
        return self.new_s / self.old_s


def import_alias(tree: Path, alias: str = ALIAS) -> ModuleType:
    """The ``trussbot_core`` package of the exported ``tree`` imported as ``alias`` (its modules
    import each other relatively, so they stay within the copy)."""
    package = tree / "trussbot_core"
    if not (package / "__init__.py").is_file():
        raise ValueError(f"{tree} has no trussbot_core package")
    link = tree / alias
    if not link.exists():
        link.symlink_to(package, target_is_directory=True)
    sys.path.insert(0, str(tree))
    try:
        return importlib.import_module(alias)
    finally:
        sys.path.remove(str(tree))


def linear_step_era(core: ModuleType) -> bool:
    """Whether ``core`` is from before the Newton step (its ``ring_schedule`` takes the scenario
    alone): its runs are then driven as that era's ``bench_sim`` drove them."""
    scenarios = importlib.import_module(f"{core.__name__}.scenarios")
    return len(inspect.signature(scenarios.ring_schedule).parameters) == 1


def stepper(core: ModuleType, run: str) -> tuple[Any, Callable[[int], Any]]:
    """A new simulator of ``run`` built by the package ``core`` and the function that takes its
    step ``k`` on the run's schedule, as that version's ``bench_sim.run_gait`` / ``run_gripper``
    drive it (a version from before the Newton step runs its own config of the schedule's name,
    as ``bench_versions.py`` runs it)."""
    config, schedule = RUNS[run]
    early = linear_step_era(core)
    scenarios = importlib.import_module(f"{core.__name__}.scenarios")
    scenario = importlib.import_module(f"{core.__name__}.config").load_scenario(schedule if early else config)
    sim = importlib.import_module(f"{core.__name__}.integrator").Simulator(scenario)
    if early and schedule == "gripper":
        close = sim.truss.tendons[0]
        commands = {0: {close.name: 0.7 * close.length}, STEPS["gripper"] // 2: {close.name: close.length}}
        lengths: Callable[[int], Mapping[str, float] | None] = commands.get
    elif early:
        gait = scenario.gait

        def lengths(k: int) -> Mapping[str, float] | None:
            return gait.targets(k // gait.steps_per_phase) if k % gait.steps_per_phase == 0 else None
    else:
        if schedule == "gripper":
            planned = scenarios.gripper_schedule(sim, STEPS["gripper"])
        else:
            first = scenario.gait.targets(0)
            start = {n: max(float(v), first[n]) for n, v in zip(sim.tendon_names, sim.tendon_lengths(), strict=True) if n in first}
            planned = scenarios.ring_schedule(scenario, start)

        def lengths(k: int) -> Mapping[str, float] | None:
            return planned(k)[0]

    def step(k: int) -> Any:
        command = lengths(k)
        if command is not None:
            sim.set_tendon_lengths(command)
        return sim.step()

    return sim, step


def interleave(cores: dict[str, ModuleType], run: str, chunk: int, record: bool) -> tuple[dict[str, float], dict[str, int], dict[str, list[str]], dict[str, Any]]:
    """Both versions' simulators of ``run`` stepped in turn, ``chunk`` steps each: per version
    its wall time (s), Newton iterations, each StepInfo's repr (with ``record``) and simulator."""
    steps = STEPS[RUNS[run][1]]
    made = {tag: stepper(core, run) for tag, core in cores.items()}
    seconds, iterations = dict.fromkeys(cores, 0.0), dict.fromkeys(cores, 0)
    infos: dict[str, list[str]] = {tag: [] for tag in cores}
    tags = list(cores)
    for c, start in enumerate(range(0, steps, chunk)):
        for tag in tags if c % 2 == 0 else tags[::-1]:
            step = made[tag][1]
            began = time.perf_counter()
            for k in range(start, min(start + chunk, steps)):
                info = step(k)
                iterations[tag] += getattr(info, "iterations", 1)  # the linear step: one solve
                if record:
                    infos[tag].append(repr(info))
            seconds[tag] += time.perf_counter() - began
    return seconds, iterations, infos, {tag: sim for tag, (sim, _) in made.items()}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", help="git revision of this repository to compare the working tree with")
    parser.add_argument("--runs", nargs="+", default=["ring-1g", "gripper"], choices=sorted(RUNS))
    parser.add_argument("--rounds", type=int, default=5, help="timed rounds (after one untimed round)")
    parser.add_argument("--chunk", type=int, default=50, help="steps a version takes before the other's turn")
    parser.add_argument("--json", type=Path, help="write every finished round here")
    args = parser.parse_args(argv)
    if args.rounds < 1 or args.chunk < 1:
        parser.error("--rounds and --chunk must be at least 1")
    import numpy as np
    from threadpoolctl import threadpool_limits

    import trussbot_core

    commit = bench_versions.resolve(args.old)
    with tempfile.TemporaryDirectory(prefix="trussbot-interleaved-") as tmp:
        cores = {"old": import_alias(bench_versions.export(commit, Path(tmp) / "old")), "new": trussbot_core}
        print(f"old {args.old} ({commit[:12]}) against the working tree, {args.chunk} steps each in turn", flush=True)
        rounds: list[Round] = []
        with threadpool_limits(1):
            for run in args.runs:
                _, iterations, infos, sims = interleave(cores, run, args.chunk, record=True)
                same = np.array_equal(sims["old"].q, sims["new"].q) and infos["old"] == infos["new"]
                print(f"{run}: untimed round, iterations {iterations['old']} / {iterations['new']}, final states and StepInfo equal: {same}", flush=True)
                for r in range(1, args.rounds + 1):
                    seconds, iterations, _, _ = interleave(cores, run, args.chunk, record=False)
                    rounds.append(Round(run, r, seconds["old"], seconds["new"], iterations["old"], iterations["new"]))
                    print(f"{run} round {r}: old {seconds['old']:.3f} s, new {seconds['new']:.3f} s, new / old {rounds[-1].ratio:.3f}", flush=True)
                    if args.json:
                        args.json.write_text(json.dumps({"old": commit, "chunk": args.chunk, "rounds": [asdict(x) for x in rounds]}, indent=1), encoding="utf-8")
                ratios = [x.ratio for x in rounds if x.run == run]
                print(f"{run}: new / old median {statistics.median(ratios):.3f} ({min(ratios):.3f}–{max(ratios):.3f}) over {len(ratios)} rounds", flush=True)


if __name__ == "__main__":
    main()
