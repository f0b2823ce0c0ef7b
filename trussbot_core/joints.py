"""The rubber-band joint as built: a preloaded band through two corner tips.

The hardware joins two corners by a rubber band threaded through holes at both tips. The band
is stretched even when the tips touch (its preload F0), so a closed joint is held shut by F0
against its contact: it gives only by the contact's compliance until a load of F0 pulls the
tips apart, and opens at the band's own stiffness beyond. The plain model's joint is a
zero-rest-length spring k_joint (``springs``), which opens linearly under any load.

This module adds the preload to that spring: with the gap vector d = p_a − p_b of a joint and
g = |d|, the band's potential is

    E(d) = F0·(√(g² + δ²) − δ)      (+ ½ k_joint g², the spring the model already has)

a cone F0·g (a force of F0 pulling the tips together whatever the gap) rounded over the closure
length δ: the closed joint's contact is a stiffness F0/δ (δ = 0.1 mm, F0 = 3 N: 3e4 N/m, 200×
k_joint), through which loads below F0 barely open it. E is convex, so its Hessian
F0·(I/s − d dᵀ/s³) (s = √(g² + δ²)) is positive semi-definite and the Newton step keeps it
exact. The points stay coincident when closed (no corner shape): the contact acts alike in
every direction, compression or tension, so it is a preload-and-stiff-closure model of the
joint, not a model of the tips' geometry. Torsion about the band (``k_torsion``) is another
option, built elsewhere.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import compiled
from .forcing import Force, StepMatrix, Term
from .reduced import RigidFrame


class BandPreload(NamedTuple):
    """Result of :func:`band_preload` for M joints: ``energy`` J, ``forces`` (M, 3) N on each
    joint's first vertex (the second gets the opposite), ``blocks`` (M, 3, 3) N/m the Hessian
    with respect to the gap vector (the pair block of the joint)."""

    energy: float
    forces: np.ndarray
    blocks: np.ndarray


def band_preload(gaps: np.ndarray, preload: float, closure: float) -> BandPreload:
    """The preload term of rubber-band joints with gap vectors ``gaps`` (M, 3) = p_a − p_b, m;
    ``preload`` F0, N; ``closure`` δ, m (module docstring). The step runs the same formulas as
    ``compiled.band_preload``, which is tested against this form."""
    g2 = np.einsum("mk,mk->m", gaps, gaps)
    s = np.sqrt(g2 + closure * closure)
    energy = preload * float((s - closure).sum())
    forces = -(preload / s)[:, None] * gaps
    unit = gaps / s[:, None]
    blocks = (preload / s)[:, None, None] * (np.eye(3) - unit[:, :, None] * unit[:, None, :])
    return BandPreload(energy, forces, blocks)


class JointPreload(Force):
    """The bands' preload at the joints (vertex ``pairs`` (M, 2), the simulator's joints in
    their order) as a force of the step: its Hessian on each joint's gap joins that joint's
    spring in the assembly (``StepMatrix.joint_gap_blocks``)."""

    def __init__(self, pairs: np.ndarray, preload: float, closure: float) -> None:
        self.pairs = np.ascontiguousarray(pairs, dtype=np.int64)
        self.preload = preload
        self.closure = closure

    def evaluate(self, q: np.ndarray, frame: RigidFrame, total: np.ndarray) -> Term:
        energy, forces, blocks = compiled.band_preload(q, self.pairs, self.preload, self.closure, total)
        return Term(energy, BandPreload(energy, forces, blocks))

    def add_stiffness(self, term: Term, matrix: StepMatrix) -> None:
        matrix.joint_gap_blocks.append(term.data.blocks)
