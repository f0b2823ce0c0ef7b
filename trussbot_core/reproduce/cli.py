"""``trussbot reproduce --out DIR [--quick] [--only ID,...] [--jobs N] [--no-progress]``.

Writes DIR/results.json, DIR/report.md, DIR/report.html and DIR/figures/ (PNG figures, GIF
animations, MP4 where ffmpeg is present). Exit codes: 0 the run completed (whatever the
verdicts), 1 interrupted (SIGTERM or Ctrl-C: the reports are still written, unfinished claims
marked), 2 usage errors.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from typing import Any

from ..simulate_cli import output_dir_problem, positive_int, usage_error


def add_reproduce_parser(subparsers: Any) -> argparse.ArgumentParser:
    p: argparse.ArgumentParser = subparsers.add_parser("reproduce", help="run every claim of the paper; write results.json, report.md, report.html")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created)")
    p.add_argument("--quick", action="store_true", help="shorter runs (fewer cycles and steps), the same claims")
    p.add_argument("--only", default=None, metavar="ID[,ID...]", help="only these claims (ids as in results.json)")
    p.add_argument("--jobs", type=positive_int, default=2, metavar="N", help="worker processes (default 2)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_reproduce)
    return p


def _error(message: str) -> int:
    return usage_error("reproduce", message)


def run_reproduce(args: argparse.Namespace) -> int:
    from .runner import run, select
    from .writers import summary_markdown, write_all

    only = [s.strip() for s in args.only.split(",") if s.strip()] if args.only else None
    try:
        select(only)
    except ValueError as exc:
        return _error(str(exc))
    out = Path(args.out)
    if (problem := output_dir_problem(out)) is not None:
        return _error(f"{out}: {problem}")

    def on_sigterm(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(signal.Signals(signum).name)  # the runner stops and reports what ran

    previous = signal.signal(signal.SIGTERM, on_sigterm)
    try:
        results = run(out, quick=args.quick, only=only, jobs=args.jobs, progress=not args.no_progress)
    finally:
        signal.signal(signal.SIGTERM, previous)
    if not results["completed"]:
        sys.stderr.write("trussbot: reproduce interrupted; the reports mark the claims that did not run\n")
    paths = write_all(results, out)
    print(summary_markdown(results))
    s = results["summary"]
    print(f"{len(results['claims'])} claims: " + ", ".join(f"{n} {v}" for v, n in s.items()) + f"; {results['wall_time_s']:.1f} s")
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0 if results["completed"] else 1
