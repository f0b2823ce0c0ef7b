"""``trussbot optimize``: the subcommand's arguments, their validation and the run.

::

    trussbot optimize CONFIG --objective NAME --budget EVALS --out DIR [--workers K]
                      [--scheduler ADDRESS] [--seed S] [--resume] [--popsize L] [--sigma0 S]
                      [--cycles C] [--steps S] [--settle-steps S] [--timeout SECONDS] [--no-progress]

Exit codes: 0 budget spent (or CMA-ES converged), 1 interrupted (SIGTERM / Ctrl-C; the last
generation's checkpoint allows ``--resume``), 2 usage, configuration or connection errors.
"""

from __future__ import annotations

import argparse
import re
import signal
import sys
from pathlib import Path
from typing import Any

from ..config import ConfigError
from ..simulate_cli import output_dir_problem, positive_int, usage_error
from .objectives import OBJECTIVES, EvalSettings
from .search import CHECKPOINT, SearchError, SearchSettings, run_search

#: A scheduler address: protocol://host:port (tcp, tls, ws, wss, inproc, ucx).
SCHEDULER_RE = re.compile(r"^(tcp|tls|ws|wss|ucx)://[^\s/:]+(:\d{1,5})$|^inproc://\S+$")
MAX_LOCAL_WORKERS = 256


class Interrupted(Exception):
    """SIGTERM during a search."""


def _nonnegative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {value}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text!r}")
    return value


def _workers(text: str) -> int:
    value = positive_int(text)
    if value > MAX_LOCAL_WORKERS:
        raise argparse.ArgumentTypeError(f"must be in [1, {MAX_LOCAL_WORKERS}] (local worker processes), got {value}")
    return value


def _popsize(text: str) -> int:
    value = positive_int(text)
    if value < 2:
        raise argparse.ArgumentTypeError(f"must be >= 2, got {value}")
    return value


def _scheduler(text: str) -> str:
    if not SCHEDULER_RE.match(text):
        raise argparse.ArgumentTypeError(f"must be a scheduler address like tcp://HOST:8786, got {text!r}")
    return text


def _sigma0(text: str) -> float:
    value = _positive_float(text)
    if value > 1.0:
        raise argparse.ArgumentTypeError(f"must be in (0, 1] (a step in the unit cube of the parameters), got {value}")
    return value


def add_optimize_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Declare ``optimize`` on an argparse ``subparsers`` object; sets ``func=run_optimize``."""
    p: argparse.ArgumentParser = subparsers.add_parser("optimize", help="CMA-ES over gait / model parameters on a Dask cluster (docs/optimize.md)")
    p.add_argument("config", metavar="CONFIG", help="gripper | two-chain | ring | ring-mm-gravity | PATH.yaml")
    p.add_argument("--objective", required=True, choices=sorted(OBJECTIVES), help="what to optimise (docs/optimize.md)")
    p.add_argument("--budget", required=True, type=positive_int, metavar="EVALS", help="evaluations in total (a resumed run counts those done)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory: best.yaml, history.csv/json, convergence.png, checkpoint.pkl")
    p.add_argument("--workers", type=_workers, default=None, metavar="K", help="LocalCluster worker processes (default 1; not with --scheduler)")
    p.add_argument("--scheduler", type=_scheduler, default=None, metavar="ADDRESS", help="use the Dask cluster of this scheduler (tcp://HOST:PORT)")
    p.add_argument("--seed", type=_nonnegative_int, default=0, metavar="S", help="random seed (default 0)")
    p.add_argument("--resume", action="store_true", help="continue the search checkpointed in DIR (same arguments; --budget may grow)")
    p.add_argument("--popsize", type=_popsize, default=None, metavar="L", help="CMA-ES population per generation (default 4 + 3 ln n)")
    p.add_argument("--sigma0", type=_sigma0, default=0.25, metavar="S", help="initial CMA-ES step in the unit cube (default 0.25)")
    p.add_argument("--cycles", type=positive_int, default=None, metavar="C", help="ring cycles per evaluation (default 2: the first is left out of the consistent twist)")
    p.add_argument("--steps", type=positive_int, default=None, metavar="S", help="steps per evaluation, as simulate --steps (gripper total, two-chain actuation)")
    p.add_argument("--settle-steps", type=positive_int, default=None, metavar="S", help="two-chain: settling steps at most (default 1500)")
    p.add_argument("--timeout", type=_positive_float, default=900.0, metavar="SECONDS", help="wall time of one evaluation at most (default 900)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_optimize)
    return p


def _error(message: str) -> int:
    return usage_error("optimize", message)


def run_optimize(args: argparse.Namespace) -> int:
    """Run ``trussbot optimize`` for parsed ``args``; returns the exit code."""
    from .evaluate import dask_client
    from .search import make_problem

    if args.scheduler is not None and args.workers is not None:
        return _error("--workers sets the size of the local cluster; with --scheduler the cluster's own workers are used")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        return _error(f"--out {out}: exists and is not a directory")
    if args.resume and not (out / CHECKPOINT).is_file():
        return _error(f"--resume: {out} holds no {CHECKPOINT}")
    if not args.resume and (out / CHECKPOINT).exists():
        return _error(f"--out {out}: holds a search already; pass --resume to continue it or choose a new directory")
    settings = SearchSettings(
        config=args.config,
        objective=args.objective,
        seed=args.seed,
        popsize=args.popsize,
        sigma0=args.sigma0,
        eval=EvalSettings(cycles=args.cycles, steps=args.steps, settle_steps=args.settle_steps, timeout_s=args.timeout),
    )
    try:
        make_problem(settings)  # the configuration is checked before any cluster starts
    except (ConfigError, SearchError) as exc:
        return _error(str(exc))
    except ValueError as exc:
        return _error(f"{args.config}: {exc}")
    if (problem := output_dir_problem(out)) is not None:
        return _error(f"--out {out}: {problem}")

    def on_sigterm(signum: int, frame: Any) -> None:
        raise Interrupted(f"signal {signal.Signals(signum).name}")

    previous = signal.signal(signal.SIGTERM, on_sigterm)
    try:
        with dask_client(workers=args.workers or 1, scheduler=args.scheduler) as client:
            result = run_search(settings, args.budget, out, client, resume=args.resume, progress=not args.no_progress)
    except SearchError as exc:
        return _error(str(exc))
    except (OSError, TimeoutError) as exc:
        where = f"--scheduler {args.scheduler}" if args.scheduler else "local cluster"
        return _error(f"{where}: {type(exc).__name__}: {exc}")
    except (KeyboardInterrupt, Interrupted) as exc:
        sys.stderr.write(f"trussbot: optimize interrupted ({exc or 'KeyboardInterrupt'}); continue with --resume\n")
        return 1
    finally:
        signal.signal(signal.SIGTERM, previous)
    _print_result(result)
    return 0


def _print_result(result: Any) -> None:
    state, best = result.state, result.best
    failed = sum(r.score is None for r in state.records)
    print(f"{state.settings.objective}: {result.evaluations} evaluations in {state.generation} generation(s) ({failed} failed)")
    if best is None:
        print("  no evaluation succeeded")
        return
    first = state.records[0]
    start = "failed" if first.score is None else f"{first.score:.6g}"
    print(f"  start point score {start}; best {best.score:.6g} (evaluation {best.evaluation}, generation {best.generation})")
    for k, v in best.params.items():
        print(f"    {k} = {v:.6g}")
    if best.layout:
        print(f"    layout: {best.layout}")
    print("  " + ", ".join(f"{k} {v:.4g}" for k, v in best.components.items()))
    if state.settings.objective == "two-chain-hardware":
        from ..scenarios import PAPER_TWO_CHAIN as P

        c = best.components
        print(f"  paper (hardware): right phase right {P['right_phase']['right']} / left {P['right_phase']['left']} %, "
              f"left phase left {P['left_phase']['left']} / right {P['left_phase']['right']} %")
        print(f"  fitted model:     right phase right {c['right_phase_right_pct']:.1f} / left {c['right_phase_left_pct']:.1f} %, "
              f"left phase left {c['left_phase_left_pct']:.1f} / right {c['left_phase_right_pct']:.1f} %; RMS residual {c['rms_residual_pct']:.2f} points")
    print(f"  wrote {result.out / 'best.yaml'}, history.csv, history.json, convergence.png, {CHECKPOINT}")
