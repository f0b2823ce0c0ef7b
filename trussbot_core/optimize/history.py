"""The record of a search: one row per evaluation, written as history.csv and history.json, and
the convergence plot (matplotlib Agg). Every write is atomic (temporary file + rename)."""

from __future__ import annotations

import csv
import io
import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any


@dataclass
class Record:
    """One evaluation: where it ran, what it tried, what it scored (None = failed, see error)."""

    evaluation: int
    generation: int
    candidate: int
    params: dict[str, float]
    score: float | None
    penalised_score: float
    components: dict[str, float] = field(default_factory=dict)
    layout: str = ""
    wall_time_s: float = 0.0
    worker: str = ""
    error: str = ""

    @property
    def feasible(self) -> bool:
        return self.score is not None


def write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _finite(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite(v) for v in x]
    return x


def write_history(out: Path, records: list[Record], meta: dict[str, Any]) -> None:
    """``out/history.json`` (``meta`` + every record) and ``out/history.csv`` (one row per
    evaluation: parameters as ``param:<name>``, components as ``comp:<name>``)."""
    rows = [{**asdict(r), "feasible": r.feasible} for r in records]
    write_atomic(out / "history.json", json.dumps(_finite({**meta, "evaluations": rows}), indent=1) + "\n")
    params = list(dict.fromkeys(k for r in records for k in r.params))
    comps = sorted({k for r in records for k in r.components})
    head = ["evaluation", "generation", "candidate", "score", "penalised_score", "feasible", "wall_time_s", "worker", "error", "layout"]
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(head + [f"param:{p}" for p in params] + [f"comp:{c}" for c in comps])
    for r in records:
        w.writerow(
            [r.evaluation, r.generation, r.candidate, "" if r.score is None else repr(r.score), repr(r.penalised_score), r.feasible,
             f"{r.wall_time_s:.3f}", r.worker, r.error, r.layout]
            + [repr(r.params.get(p, "")) for p in params]
            + [repr(r.components[c]) if c in r.components else "" for c in comps]
        )
    write_atomic(out / "history.csv", buf.getvalue())


def plot_convergence(records: list[Record], path: Path, title: str) -> Path:
    """Every feasible score against the evaluation number, the best so far, failures marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    ok = [r for r in records if r.score is not None]
    scores = [float(r.score) for r in ok if r.score is not None]
    bad = [r for r in records if r.score is None]
    if ok:
        ax.plot([r.evaluation for r in ok], scores, ".", color="0.5", label="evaluation")
        best, xs, ys = math.inf, [], []
        for r, score in zip(ok, scores, strict=True):
            best = min(best, score)
            xs.append(r.evaluation)
            ys.append(best)
        ax.step(xs, ys, where="post", color="C0", label="best so far")
    if bad:
        top = max(scores, default=0.0)
        ax.plot([r.evaluation for r in bad], [top] * len(bad), "x", color="C3", label="failed (infeasible)")
    ax.set_xlabel("evaluation")
    ax.set_ylabel("score (lower is better)")
    ax.set_title(title)
    ax.legend(loc="best")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)
    return path
