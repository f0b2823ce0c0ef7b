"""Figures of the three experiments, like the paper's Fig. 6 (gripper), 7 (2-DoF truss) and
9 (ring twist angle), plus a snapshot view of truss states. matplotlib with the Agg backend,
written to PNG; each function returns the path it wrote."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import scenarios


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def plot_gripper(qs: np.ndarray, metrics: Mapping[str, Any], path: str | Path) -> Path:
    """Fig. 6: paths of the tracked points A-F in the C-D bar frame (mm), with the fitted arcs
    of B and E."""
    plt = _plt()
    paths = scenarios.bar_frame_2d(scenarios.gripper_image_paths(np.asarray(qs)))
    fig, ax = plt.subplots(figsize=(6.4, 5.2))
    colours = {"A": "tab:blue", "B": "tab:orange", "C": "k", "D": "k", "E": "tab:green", "F": "tab:red"}
    for key, p in paths.items():
        p = 1e3 * p
        if key in ("C", "D"):
            ax.plot(p[:, 0].mean(), p[:, 1].mean(), "ks", ms=6)
        else:
            ax.plot(p[:, 0], p[:, 1], "-", color=colours[key], lw=1.5, label=f"{key}")
            ax.plot(p[0, 0], p[0, 1], "o", color=colours[key], ms=4)
        ax.annotate(key, p[0], textcoords="offset points", xytext=(4, 4))
    for key in ("B", "E"):
        centre, radius, _ = scenarios.fit_circle(paths[key])
        t = np.linspace(0, 2 * np.pi, 200)
        ax.plot(1e3 * (centre[0] + radius * np.cos(t)), 1e3 * (centre[1] + radius * np.sin(t)), ":", color=colours[key], lw=0.8)
    c, d = 1e3 * paths["C"].mean(axis=0), 1e3 * paths["D"].mean(axis=0)
    ax.plot([c[0], d[0]], [c[1], d[1]], "k-", lw=3, label="bar C-D (held still)")
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    title = "Gripper: tracked points, C-D held still"
    if "B_arc_radius_m" in metrics:
        title += f"\nB r={1e3 * metrics['B_arc_radius_m']:.1f} mm, E r={1e3 * metrics['E_arc_radius_m']:.1f} mm"
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_two_chain(times: np.ndarray, metrics: Mapping[str, Any], phases: Sequence[str], path: str | Path) -> Path:
    """Fig. 7 (bottom): skeleton lengths of the two chains over time, phases shaded."""
    plt = _plt()
    lengths = metrics.get("chain_lengths_m", {})
    fig, ax = plt.subplots(figsize=(7.0, 3.8))
    t = np.asarray(times)
    for name, colour in (("left", "tab:blue"), ("right", "tab:red")):
        if name in lengths:
            ax.plot(t[: len(lengths[name])], 1e3 * np.asarray(lengths[name]), color=colour, label=f"{name} chain")
    labels = np.asarray(phases)
    shade = {"right": "tab:red", "left": "tab:blue"}
    for name, colour in shade.items():
        idx = np.flatnonzero(labels == name)
        if len(idx):
            ax.axvspan(t[idx[0]], t[idx[-1]], color=colour, alpha=0.08)
            rp = metrics.get("right_contraction_pct", {}).get(name)
            lp = metrics.get("left_contraction_pct", {}).get(name)
            if rp is not None:
                ax.text(t[idx[0]], ax.get_ylim()[1], f" {name} tendon: R {rp:.1f} %, L {lp:.1f} %", va="top", fontsize=8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("skeleton length (mm)")
    ax.set_title("2-DoF truss: chain lengths (right tendon, then left)", fontsize=10)
    ax.legend(fontsize=8, loc="lower left")
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_ring_twist(metrics: Mapping[str, Any], steps_per_phase: int | None, path: str | Path) -> Path:
    """Fig. 9: tracked edge angle (deg) against actuation steps (= phases)."""
    plt = _plt()
    ang = np.asarray(metrics.get("tracked_angle_deg", []))
    fig, ax = plt.subplots(figsize=(7.0, 3.8))
    x = np.arange(len(ang), dtype=float)
    if steps_per_phase:
        x = x / steps_per_phase
        ax.set_xlabel("actuation step (one tendon pair per step)")
    else:
        ax.set_xlabel("simulation step")
    ax.plot(x, ang, "k-")
    per = metrics.get("twist_per_cycle_deg", [])
    ax.set_ylabel("tracked edge angle (deg)")
    title = "Ring twist angle"
    if per:
        title += " — per cycle: " + ", ".join(f"{v:.0f}" for v in per) + " deg"
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_snapshots(qs: np.ndarray, edges: np.ndarray, indices: Sequence[int], path: str | Path, titles: Sequence[str] | None = None) -> Path:
    """3-D wire views of several states (module edges), one panel each."""
    plt = _plt()
    qs = np.asarray(qs)
    idx = [i for i in indices if 0 <= i < len(qs)]
    fig = plt.figure(figsize=(3.2 * max(len(idx), 1), 3.4))
    lo, hi = qs[idx].reshape(-1, 3).min(axis=0), qs[idx].reshape(-1, 3).max(axis=0)
    mid, span = (lo + hi) / 2, float((hi - lo).max()) / 2
    for k, i in enumerate(idx):
        ax = fig.add_subplot(1, len(idx), k + 1, projection="3d")
        seg = qs[i][edges]
        for s in seg:
            ax.plot(s[:, 0], s[:, 1], s[:, 2], "-", color="tab:gray", lw=0.7)
        ax.set_xlim(mid[0] - span, mid[0] + span)
        ax.set_ylim(mid[1] - span, mid[1] + span)
        ax.set_zlim(mid[2] - span, mid[2] + span)
        ax.set_axis_off()
        ax.set_title(titles[k] if titles else f"sample {i}", fontsize=8)
    return _save(fig, path)


def _save(fig: Any, path: str | Path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(p, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return p
