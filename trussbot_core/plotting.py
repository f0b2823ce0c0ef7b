"""Figures of the truss's lowest non-rigid modes, drawn like the paper's Fig. 2–3.

Each panel shows the undeformed module edges in black and the edges displaced along one mode
coloured by their first-order length change Δl = d̂·(δ_a − δ_b) (a row of A times the mode):
red = lengthened, blue = shortened, green = unchanged (|Δl| below 5 % of the panel's largest
|Δl|, or below 1e-6 of the largest vertex displacement: every edge of a zero mode is green).

Modes shown, in order: the internal zero modes (mechanisms, from
``analysis.stiffness_modes(...).internal_modes``, rotated by :func:`localize_modes` so that
end hinges and four-bar motions come out separately) and then the softest non-zero modes.
matplotlib runs with the Agg backend (no display needed).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D
from mpl_toolkits.mplot3d.art3d import Line3DCollection

from . import analysis
from .topology import Truss

#: Largest vertex displacement of a drawn mode, as a fraction of the module side.
AMPLITUDE = 0.35
#: |Δl| below this fraction of the panel's largest |Δl| is drawn as unchanged (green).
UNCHANGED_FRACTION = 0.05
COLOURS = {"longer": "#d62728", "shorter": "#1f77b4", "same": "#2ca02c"}


@dataclass(frozen=True)
class ModeShape:
    """One mode to draw: unit vector (12N,), eigenvalue (N/m) and a label."""

    vector: np.ndarray
    eigenvalue: float
    label: str


def localize_modes(modes: np.ndarray, n_modules: int) -> np.ndarray:
    """Rotate an orthonormal mode basis (12N, m) to diagonalise the module-index operator.

    The result spans the same space; each vector has a definite position along the truss
    (X = diag(module index) projected onto the span), so an end hinge (moving only module 0 or
    N−1) separates from the four-bar motion of the whole chain. Ordered by position.
    """
    if modes.shape[1] <= 1:
        return modes
    position = np.repeat(np.arange(n_modules, dtype=float), 12)
    x = modes.T @ (position[:, None] * modes)
    _, rot = np.linalg.eigh(0.5 * (x + x.T))
    return np.asarray(modes @ rot)


def relative_to_module(vector: np.ndarray, q: np.ndarray, module: int) -> np.ndarray:
    """``vector`` (12N,) minus the rigid motion that best fits it on ``module``'s corners.

    A mechanism moves every module rigidly (to first order); seen from one held module, an end
    hinge moves only its end module, as in the paper's Fig. 2.
    """
    v = np.asarray(vector, dtype=float).reshape(-1, 3)
    corners = q[4 * module : 4 * module + 4]
    centre = corners.mean(axis=0)
    # v_c ≈ t + ω × (p_c − centre): 12 equations, 6 unknowns (t, ω)
    rows = []
    for p in corners - centre:
        skew = np.array([[0.0, p[2], -p[1]], [-p[2], 0.0, p[0]], [p[1], -p[0], 0.0]])  # ω × p = skew @ ω
        rows.append(np.hstack([np.eye(3), skew]))
    sol = np.linalg.lstsq(np.vstack(rows), v[4 * module : 4 * module + 4].reshape(-1), rcond=None)[0]
    rigid = sol[:3] + np.cross(sol[3:], q - centre)
    out = (v - rigid).reshape(-1)
    norm = float(np.linalg.norm(out))
    return np.asarray(out / norm if norm > 0 else out)


def select_modes(modes: analysis.ModeAnalysis, q: np.ndarray, count: int) -> list[ModeShape]:
    """The ``count`` lowest non-rigid modes: internal zero modes first, then the softest others.

    Zero modes are taken relative to the middle module (:func:`relative_to_module`) and then
    localised (:func:`localize_modes`): a chain's end hinges come out exactly, moving one
    module each, and are labelled as such.
    """
    n_modules = len(q) // 4
    shapes: list[ModeShape] = []
    held = n_modules // 2
    internal = np.zeros((3 * len(q), 0))
    if modes.internal_modes.shape[1]:
        rel = np.stack([relative_to_module(u, q, held) for u in modes.internal_modes.T], axis=1)
        internal = localize_modes(np.linalg.svd(rel, full_matrices=False)[0], n_modules)
    for k in range(internal.shape[1]):
        vec = internal[:, k]
        share = np.sum(vec.reshape(n_modules, 12) ** 2, axis=1)
        top = int(np.argmax(share))
        label = f"zero mode {k + 1}: module {top} hinge" if share[top] > 0.99 else f"zero mode {k + 1}: mechanism"
        shapes.append(ModeShape(vec, 0.0, label))
    soft = np.flatnonzero(modes.eigenvalues >= modes.zero_tolerance)
    for rank, index in enumerate(soft.tolist(), start=1):
        shapes.append(ModeShape(modes.eigenvectors[:, index], float(modes.eigenvalues[index]), f"soft mode {rank}"))
    return shapes[:count]


def edge_length_changes(truss: Truss, q: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """(6N,) first-order length change of every module edge along ``vector`` (12N,)."""
    e = truss.edges()
    d = q[e[:, 0]] - q[e[:, 1]]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    v = np.asarray(vector, dtype=float).reshape(-1, 3)
    return np.asarray(np.einsum("ij,ij->i", d, v[e[:, 0]] - v[e[:, 1]]))


def classify_edges(dl: np.ndarray, max_displacement: float) -> np.ndarray:
    """'longer' / 'shorter' / 'same' per edge length change ``dl`` (see module docstring)."""
    limit = max(UNCHANGED_FRACTION * float(np.max(np.abs(dl), initial=0.0)), 1e-6 * max_displacement)
    out = np.full(dl.shape, "same", dtype=object)
    out[dl > limit] = "longer"
    out[dl < -limit] = "shorter"
    return out


def _set_equal_aspect(ax: Any, points: np.ndarray) -> None:
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = (lo + hi) / 2
    half = max(float(np.max(hi - lo)) / 2, 1e-12)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0), zoom=1.35)


def draw_mode(ax: Any, truss: Truss, q: np.ndarray, shape: ModeShape) -> dict[str, int]:
    """Draw one mode on 3D axes ``ax``; returns the number of edges of each colour."""
    v = shape.vector.reshape(-1, 3)
    peak = float(np.max(np.linalg.norm(v, axis=1)))
    scale = AMPLITUDE * truss.side / peak if peak > 0 else 0.0
    moved = q + scale * v
    e = truss.edges()
    ax.add_collection3d(Line3DCollection(np.stack([q[e[:, 0]], q[e[:, 1]]], axis=1), colors="black", linewidths=0.6))
    kinds = classify_edges(scale * edge_length_changes(truss, q, shape.vector), scale * peak)
    counts = {}
    for kind, colour in COLOURS.items():
        sel = kinds == kind
        counts[kind] = int(sel.sum())
        if sel.any():
            segs = np.stack([moved[e[sel, 0]], moved[e[sel, 1]]], axis=1)
            ax.add_collection3d(Line3DCollection(segs, colors=colour, linewidths=1.2))
    _set_equal_aspect(ax, np.concatenate([q, moved]))
    value = "0" if shape.eigenvalue == 0.0 else f"{shape.eigenvalue:.3g}"
    ax.set_title(f"{shape.label}\nλ = {value} N/m", fontsize=9)
    ax.set_axis_off()
    return counts


def plot_modes(
    truss: Truss,
    q: np.ndarray,
    modes: analysis.ModeAnalysis,
    path: str | Path,
    count: int = 4,
    title: str | None = None,
) -> list[ModeShape]:
    """Save a panel figure (2×2 for four modes) of the ``count`` lowest non-rigid modes to ``path``.

    ``modes`` must come from ``analysis.stiffness_modes`` at ``q`` with enough eigenpairs
    (k ≥ rigid + internal + count). Returns the modes drawn.
    """
    qw = analysis.welded(truss, q)
    shapes = select_modes(modes, qw, count)
    if not shapes:
        raise ValueError("no non-rigid modes to draw (compute more eigenpairs)")
    ncols = int(np.ceil(np.sqrt(len(shapes))))
    nrows = int(np.ceil(len(shapes) / ncols))
    fig = plt.figure(figsize=(4.2 * ncols, 4.2 * nrows))
    try:
        for k, shape in enumerate(shapes):
            ax = fig.add_subplot(nrows, ncols, k + 1, projection="3d")
            draw_mode(ax, truss, qw, shape)
        handles = [Line2D([], [], color="black", label="undeformed")]
        handles += [Line2D([], [], color=c, label=n) for n, c in COLOURS.items()]
        fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=8, frameon=False)
        fig.suptitle(title or f"{truss.name}: lowest non-rigid modes", fontsize=11)
        fig.tight_layout(rect=(0, 0.04, 1, 0.95))
        fig.savefig(str(path), dpi=110)
    finally:
        plt.close(fig)
    return shapes
