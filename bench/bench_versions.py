"""Two versions of the simulator timed side by side, one on each core, round after round.

    .venv/bin/python bench/bench_versions.py OLD [NEW] [--rounds 3] [--runs gripper ring] [--steps N] [--json out.json]

OLD and NEW are git revisions of this repository (NEW: the working tree if left out). The
machine's speed drifts by up to a third from one minute to the next (docs/performance.md), so
two versions timed one after the other say little about a change of 10 %; run at the same
time, each on a core of its own, both see the same machine. Each revision is exported
(``git archive``) to a temporary folder; per version and run a worker process (this script
with ``--worker``, the version's own ``trussbot_core`` and ``bench/bench_sim.py`` first on its
path, BLAS single-threaded) steps the paper's run (``bench_sim.RUN_CONFIGS``) through its
schedule once untimed (numba compiles, or loads from its cache, each kernel at its first call),
then a new simulator the same way, timed. A revision from before the Newton step (such as
``62191e2^``, the single linear step the ring-eversion issue's speed targets were set against)
runs its own configs of the runs' names, one linear solve a step. Before the rounds, one worker per version fills its
kernel cache; each round starts both versions' workers together and swaps their cores.

Prints per run and round the two wall times, new / old, both versions' Newton iterations and
whether their final states are equal to the bit (the check that a change which should not
change the trajectories does not). ``--json`` is rewritten after every round, so an
interrupted comparison keeps the rounds it finished. The two cores' speeds still drift apart
within a round; for a change of a few per cent, ``bench_interleaved.py`` (both versions in one
process, in turn) is the finer ruler.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from types import ModuleType

# Nothing of trussbot_core is imported here: a worker must import the version it times, not this one.
REPO = Path(__file__).resolve().parent.parent
RUNS = ("gripper", "ring")
#: Runs timed on request only (``--runs``), each a paper run's schedule with a config of its own:
#: "ring-1g" is the ring gait on the default ``ring`` (the paper's gravity, preloaded band joints).
EXTRA_RUNS = {"ring-1g": ("ring", "ring")}
#: What a worker takes from a version's bench/bench_sim.py. Versions from before the Newton step
#: (before 62191e2, the single linear step the ring-eversion issue timed) have no
#: ``RUN_CONFIGS`` (each run is the config of its name) and no ``ITERATIONS`` (one solve a step).
WORKER_NEEDS = ("PAPER_SECONDS", "run_gait", "run_gripper")
#: Environment of every worker: one BLAS thread, as the benchmarks run.
SINGLE_THREADED = {name: "1" for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}


@dataclass(frozen=True)
class Timing:
    """One worker's result: wall time (s) of the run's steps, its Newton iterations in all and a
    SHA-256 of its final vertex positions (float64 bytes)."""

    wall_s: float
    iterations: int
    state: str


@dataclass(frozen=True)
class Round:
    """Both versions' :class:`Timing` of one run in one round."""

    run: str
    round: int
    old: Timing
    new: Timing

    @property
    def ratio(self) -> float:
        """new / old wall time."""
        return self.new.wall_s / self.old.wall_s


def resolve(revision: str, repo: Path = REPO) -> str:
    """The full commit hash of ``revision`` in ``repo``; ValueError naming it if it is none."""
    done = subprocess.run(["git", "-C", str(repo), "rev-parse", "--verify", "--quiet", f"{revision}^{{commit}}"], capture_output=True, text=True)
    if done.returncode != 0:
        raise ValueError(f"{revision!r} is not a commit of {repo}")
    return done.stdout.strip()


def export(commit: str, into: Path, repo: Path = REPO) -> Path:
    """The tree of ``commit`` written below ``into`` (a fresh folder), by ``git archive``."""
    into.mkdir(parents=True)
    archive = into.with_suffix(".tar")
    with archive.open("wb") as out:
        subprocess.run(["git", "-C", str(repo), "archive", "--format=tar", commit], stdout=out, check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(into, filter="data")
    archive.unlink()
    if not (into / "bench" / "bench_sim.py").is_file():
        raise ValueError(f"commit {commit[:12]} has no bench/bench_sim.py to time")
    return into


def cores() -> list[int] | None:
    """Two CPUs to pin the workers to, or None where this machine cannot pin or has one."""
    if not hasattr(os, "sched_getaffinity"):
        return None
    allowed = sorted(os.sched_getaffinity(0))
    return allowed[:2] if len(allowed) >= 2 else None


def start_worker(tree: Path, run: str, steps: int | None, cpu: int | None, warm_only: bool = False) -> subprocess.Popen[str]:
    """A worker process timing ``run`` with the version in ``tree`` (on ``cpu`` if given)."""
    command = [sys.executable, str(Path(__file__).resolve()), "--worker", run, "--tree", str(tree)]
    if steps is not None:
        command += ["--steps", str(steps)]
    if cpu is not None:
        command += ["--cpu", str(cpu)]
    if warm_only:
        command.append("--warm-only")
    env = {**os.environ, **SINGLE_THREADED, "PYTHONPATH": str(tree)}
    return subprocess.Popen(command, cwd=tree, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(worker: subprocess.Popen[str], label: str) -> Timing | None:
    """The worker's :class:`Timing` (None for a warm-up); RuntimeError with its stderr if it failed."""
    out, err = worker.communicate()
    if worker.returncode != 0:
        raise RuntimeError(f"the {label} worker failed (exit {worker.returncode}):\n{err.strip()}")
    line = out.strip().splitlines()[-1] if out.strip() else ""
    return Timing(**json.loads(line)) if line.startswith("{") else None


def both(workers: tuple[subprocess.Popen[str], subprocess.Popen[str]], what: str) -> tuple[Timing | None, Timing | None]:
    """The old and new ``workers``' results (:func:`finish`); a failed or interrupted pair leaves
    no worker behind."""
    try:
        return finish(workers[0], f"old {what}"), finish(workers[1], f"new {what}")
    finally:
        for w in workers:
            if w.poll() is None:
                w.kill()
                w.wait()


def run_config(bench_sim: ModuleType, run: str) -> str:
    """The config a version's ``bench_sim`` runs ``run`` with: its ``RUN_CONFIGS`` entry, or
    the run's own name in versions from before the Newton step, which had none."""
    configs: dict[str, str] = getattr(bench_sim, "RUN_CONFIGS", {})
    return configs.get(run, run)


def run_plan(bench_sim: ModuleType, run: str) -> tuple[str, str]:
    """(the paper run whose schedule and step count ``run`` takes, its config) in a version's
    ``bench_sim``: an :data:`EXTRA_RUNS` entry as it is, else the run with :func:`run_config`."""
    return EXTRA_RUNS.get(run, (run, run_config(bench_sim, run)))


def iterations_taken(bench_sim: ModuleType, steps: int) -> int:
    """Newton iterations of a version's last run (its ``ITERATIONS``), or ``steps`` for a
    version from before the Newton step: one linear solve a step."""
    counts: list[int] | None = getattr(bench_sim, "ITERATIONS", None)
    return steps if counts is None else int(sum(counts))


def worker(run: str, tree: Path, steps: int | None, cpu: int | None, warm_only: bool) -> None:
    """Time ``run`` with the ``trussbot_core`` and ``bench_sim`` of ``tree``; print a Timing as JSON."""
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
    sys.path[:0] = [str(tree / "bench"), str(tree)]
    import bench_sim

    import trussbot_core
    from trussbot_core.config import load_scenario
    from trussbot_core.integrator import Simulator

    if not Path(trussbot_core.__file__).resolve().is_relative_to(tree.resolve()):
        raise RuntimeError(f"trussbot_core came from {trussbot_core.__file__}, not from {tree}")
    missing = [name for name in WORKER_NEEDS if not hasattr(bench_sim, name)]
    if missing:
        raise RuntimeError(f"its bench/bench_sim.py has no {', '.join(missing)}: the revision is older than this comparison can time")
    paper_run, config = run_plan(bench_sim, run)
    runner = bench_sim.run_gait if paper_run == "ring" else bench_sim.run_gripper
    count = steps if steps is not None else bench_sim.PAPER_SECONDS[paper_run][0]
    scenario = load_scenario(config)
    runner(Simulator(scenario), count)  # untimed: numba compiles or loads each kernel at its first call
    if warm_only:
        return
    sim = Simulator(scenario)
    start = time.perf_counter()
    runner(sim, count)
    wall = time.perf_counter() - start
    state = hashlib.sha256(sim.q.astype("<f8").tobytes()).hexdigest()
    print(json.dumps(asdict(Timing(wall, iterations_taken(bench_sim, count), state))))


def compare(old: Path, new: Path, runs: list[str], rounds: int, steps: int | None, json_path: Path | None) -> list[Round]:
    """Every round of every run, both versions at once; ``json_path`` rewritten after each."""
    pins = cores()
    for run in runs:  # both versions' kernels compiled to their caches first, untimed
        both((start_worker(old, run, steps, None, warm_only=True), start_worker(new, run, steps, None, warm_only=True)), "warm-up")
    results: list[Round] = []
    for k in range(rounds):
        for run in runs:
            cpu_old, cpu_new = (None, None) if pins is None else (pins[k % 2], pins[(k + 1) % 2])
            old_timing, new_timing = both((start_worker(old, run, steps, cpu_old), start_worker(new, run, steps, cpu_new)), run)
            if old_timing is None or new_timing is None:
                raise RuntimeError(f"a {run} worker printed no timing")
            results.append(Round(run, k + 1, old_timing, new_timing))
            print(row(results[-1]), flush=True)
            if json_path is not None:
                write_json(json_path, results)
    return results


def row(r: Round) -> str:
    """One Markdown table row of a round."""
    same = "yes" if r.old.state == r.new.state else "no"
    return f"| {r.run} | {r.round} | {r.old.wall_s:.2f} | {r.new.wall_s:.2f} | {r.ratio:.2f} | {r.old.iterations} / {r.new.iterations} | {same} |"


def summary(results: list[Round]) -> list[str]:
    """Per run: the range of new / old over the rounds and whether every final state agreed."""
    lines = []
    for run in dict.fromkeys(r.run for r in results):
        ratios = [r.ratio for r in results if r.run == run]
        same = all(r.old.state == r.new.state for r in results if r.run == run)
        lines.append(f"{run}: new / old {min(ratios):.2f}–{max(ratios):.2f} over {len(ratios)} rounds; final states {'equal to the bit' if same else 'differ'}")
    return lines


def write_json(path: Path, results: list[Round]) -> None:
    """The rounds so far as JSON, replacing ``path`` atomically."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps([{**asdict(r), "ratio": r.ratio} for r in results], indent=2), encoding="utf-8")
    os.replace(tmp, path)


def positive_rounds(text: str) -> int:
    """argparse type: a round count 1…50."""
    value = int(text)
    if not 1 <= value <= 50:
        raise argparse.ArgumentTypeError(f"--rounds must be 1…50, got {value}")
    return value


def positive_steps(text: str) -> int:
    """argparse type: a step count ≥ 1."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"--steps must be ≥ 1, got {value}")
    return value


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("old", nargs="?", help="the baseline revision (a commit, tag or branch)")
    ap.add_argument("new", nargs="?", help="the revision to compare (default: the working tree)")
    ap.add_argument("--rounds", type=positive_rounds, default=3)
    ap.add_argument("--runs", nargs="+", choices=[*RUNS, *EXTRA_RUNS], default=list(RUNS), help="default: gripper ring; ring-1g: the default 1 g ring")
    ap.add_argument("--steps", type=positive_steps, help="steps per run (default: the paper's, 2311 and 1200)")
    ap.add_argument("--json", type=Path, help="also write the rounds to this file (rewritten after each)")
    ap.add_argument("--worker", choices=[*RUNS, *EXTRA_RUNS], help=argparse.SUPPRESS)
    ap.add_argument("--tree", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--cpu", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--warm-only", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        try:
            worker(args.worker, args.tree, args.steps, args.cpu, args.warm_only)
        except RuntimeError as exc:
            sys.exit(str(exc))
        return
    if args.old is None:
        ap.error("give the baseline revision OLD")
    try:
        old_commit = resolve(args.old)
        new_commit = resolve(args.new) if args.new else None
    except ValueError as exc:
        ap.error(str(exc))
    with tempfile.TemporaryDirectory(prefix="trussbot-versions-") as tmp:
        try:
            old_tree = export(old_commit, Path(tmp) / "old")
            new_tree = export(new_commit, Path(tmp) / "new") if new_commit else REPO
        except ValueError as exc:
            ap.error(str(exc))
        print(f"old {args.old} ({old_commit[:12]}) against new {args.new or 'working tree'}" + (f" ({new_commit[:12]})" if new_commit else ""))
        print("\n| run | round | old s | new s | new / old | iterations old / new | same final state |\n|---|---|---|---|---|---|---|", flush=True)
        try:
            results = compare(old_tree, new_tree, args.runs, args.rounds, args.steps, args.json)
        except RuntimeError as exc:
            ap.exit(1, f"bench_versions: {exc}\n")
    print("\n" + "\n".join(summary(results)))


if __name__ == "__main__":
    main()
