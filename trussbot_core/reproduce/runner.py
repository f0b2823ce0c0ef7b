"""Runs the computations the selected claims need (in worker processes, the costliest first),
judges each claim as soon as its computations are back (a tqdm bar over the claims) and
assembles the results object that the writers turn into results.json / report.md / report.html.
"""

from __future__ import annotations

import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from .claims import CLAIMS, NOT_REPRODUCED, VERDICTS, Claim, Outcome
from .computations import COMPUTATIONS, FULL, QUICK, Budget, run_computation

#: Added to every simulated claim of a --quick run.
QUICK_NOTE = "quick run: far fewer steps than the paper's (results.json: budget); the full run decides"


def select(only: Sequence[str] | None) -> list[Claim]:
    """The claims with the given ids (all if None); ValueError naming unknown ids."""
    if not only:
        return list(CLAIMS)
    known = {c.id: c for c in CLAIMS}
    unknown = [i for i in only if i not in known]
    if unknown:
        raise ValueError(f"unknown claim id(s) {', '.join(unknown)}; known: {', '.join(known)}")
    return [c for c in CLAIMS if c.id in set(only)]


def _entry(claim: Claim, outcome: Outcome, results: dict[str, dict[str, Any]], figdir: Path, out: Path) -> dict[str, Any]:
    comps = [results.get(n, {}) for n in claim.needs]
    figures = []
    for name in claim.figures:
        path = figdir / name
        if path.exists():
            caption = next((f["caption"] for c in comps for f in c.get("figures", []) if Path(f["path"]).name == name), name)
            figures.append({"path": str(path.relative_to(out)), "caption": caption})
    return {
        "id": claim.id,
        "title": claim.title,
        "section": claim.section,
        "figure": claim.figure,
        "paper": claim.paper,
        "ours": outcome.ours,
        "verdict": outcome.verdict,
        "criterion": claim.criterion,
        "note": outcome.note,
        "numbers": outcome.numbers,
        "computations": list(claim.needs),
        "command": " && ".join(c.get("command", "") for c in comps if c.get("command")),
        "wall_time_s": round(sum(float(c.get("wall_time_s", 0.0)) for c in comps), 3),
        "figures": figures,
    }


def run(
    out: Path,
    quick: bool = False,
    only: Sequence[str] | None = None,
    jobs: int = 2,
    progress: bool = True,
    on_claim: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Run the claims ``only`` (all by default) with the full or ``quick`` budget, figures into
    ``out``/figures; returns the results object (``completed`` False if interrupted: the claims
    not judged then carry verdict 'not reproduced' and say so)."""
    budget: Budget = QUICK if quick else FULL
    claims = select(only)
    figdir = out / "figures"
    figdir.mkdir(parents=True, exist_ok=True)
    needed = sorted({n for c in claims for n in c.needs}, key=lambda n: -COMPUTATIONS[n][1])
    t0 = time.perf_counter()
    started = datetime.now(timezone.utc).isoformat(timespec="seconds")
    results: dict[str, dict[str, Any]] = {}
    entries: dict[str, dict[str, Any]] = {}
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(claims), desc="reproduce", unit="claim", file=sys.stderr, dynamic_ncols=True)

    def judge_ready() -> None:
        for claim in claims:
            if claim.id not in entries and all(n in results for n in claim.needs):
                entry = _entry(claim, claim.judge(results), results, figdir, out)
                if quick and any(n != "analysis" for n in claim.needs):
                    entry["note"] = (entry["note"] + "; " if entry["note"] else "") + QUICK_NOTE
                entries[claim.id] = entry
                if bar is not None:
                    bar.set_postfix_str(f"{claim.id}: {entry['verdict']}")
                    bar.update(1)
                if on_claim is not None:
                    on_claim(entry)

    completed = False
    workers = max(1, min(jobs, len(needed)))
    pool: ProcessPoolExecutor | None = None
    try:
        if workers == 1:
            for name in needed:
                results[name] = run_computation(name, budget, str(figdir))
                judge_ready()
        else:
            pool = ProcessPoolExecutor(max_workers=workers)
            futures: dict[Future[dict[str, Any]], str] = {pool.submit(run_computation, n, budget, str(figdir)): n for n in needed}
            pending = set(futures)
            while pending:
                done = {f for f in pending if f.done()}
                for f in done:
                    results[futures[f]] = f.result()
                pending -= done
                if done:
                    judge_ready()
                else:
                    time.sleep(0.2)
        completed = True
    except KeyboardInterrupt:  # Ctrl-C, or SIGTERM mapped to it by the CLI: report what ran
        pass
    finally:
        if pool is not None:
            if not completed:  # stop our own workers (by their pids) rather than wait for them
                for proc in list(getattr(pool, "_processes", {}).values()):
                    proc.terminate()
            pool.shutdown(wait=True, cancel_futures=True)
        if bar is not None:
            bar.close()
        for claim in claims:  # interrupted: what did not run says so
            if claim.id not in entries:
                entries[claim.id] = _entry(claim, Outcome(NOT_REPRODUCED, "not run", note="the run was interrupted before this claim"), results, figdir, out)
    ordered = [entries[c.id] for c in claims]
    counts = {v: sum(e["verdict"] == v for e in ordered) for v in VERDICTS}
    animations = {name: r["animations"] for name, r in results.items() if r.get("animations")}
    return {
        "trussbot_reproduce": 1,
        "mode": "quick" if quick else "full",
        "completed": completed,
        "started_utc": started,
        "wall_time_s": round(time.perf_counter() - t0, 2),
        "jobs": workers,
        "machine": {"cpus": os.cpu_count(), "load_average_at_end": list(os.getloadavg()), "python": platform.python_version(), "platform": platform.platform()},
        "budget": budget.as_dict(),
        "summary": counts,
        "claims": ordered,
        "computations": {n: {k: v for k, v in r.items() if k in ("wall_time_s", "command", "steps", "completed", "reason", "error", "newton")} for n, r in results.items()},
        "animations": animations,
    }
