"""Narrow phase: signed distances and closest points of module pairs.

Backends: ``coal`` (GJK on two reusable convex tetrahedra: nothing is rebuilt per call),
``numpy`` (:class:`~.exact.ExactNarrow`, exact and slower) and the open-frame
:class:`FrameNarrow` (capsules). Before them, a separating-axis lower bound along the centroid
axis (:func:`separation_lower_bounds`) proves most distant candidates beyond reach without GJK.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

import numpy as np

from .. import compiled
from ..kernels import norms
from .exact import TET_EDGES, ExactNarrow, segment_closest_points

__all__ = ["FrameNarrow", "NarrowPhase", "separation_lower_bounds"]


def separation_lower_bounds(mods: np.ndarray, centroids: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """Lower bounds (K,) of the distance between the tetrahedra of module ``pairs`` (K, 2), m:
    the gap between their corners' projections onto the axis through their ``centroids``
    (N, 3) (separation along any unit axis is ≤ the distance; ≤ 0 says nothing). ``mods``
    (N, 4, 3) corners, m. One axis only: more axes prove few more pairs far for their cost
    (docs/performance.md)."""
    offsets = centroids.take(pairs[:, 0], axis=0) - centroids.take(pairs[:, 1], axis=0)
    return axis_gaps(mods, pairs, offsets, np.einsum("kc,kc->k", offsets, offsets))


def axis_gaps(mods: np.ndarray, pairs: np.ndarray, offsets: np.ndarray, lengths2: np.ndarray) -> np.ndarray:
    """:func:`separation_lower_bounds` from the centroid offsets c_i − c_j (K, 3), m, of the
    ``pairs`` and their squared lengths (K,), m²: corners projected on u = (c_i − c_j)/‖·‖
    (one compiled loop: ``compiled.centroid_axis_gaps``)."""
    return np.asarray(compiled.centroid_axis_gaps(np.ascontiguousarray(mods, dtype=float), np.ascontiguousarray(pairs, dtype=np.int64), np.ascontiguousarray(offsets, dtype=float), np.ascontiguousarray(lengths2, dtype=float)))


class CoalNarrow:
    """Two reusable ``coal.Convex`` tetrahedra (identity poses) and one ``ComputeDistance``."""

    def __init__(self) -> None:
        import coal

        self._coal = coal
        seed = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
        self._a = self._convex(seed)
        self._b = self._convex(seed + 3.0)
        self._va = self._a.points()  # writable views into the C++ vertex buffers
        self._vb = self._b.points()
        self._fn = coal.ComputeDistance(self._a, self._b)
        self._req = coal.DistanceRequest()
        self._req.enable_signed_distance = True
        self._req.gjk_tolerance = 1e-9
        self._res = coal.DistanceResult()
        self._tf = coal.Transform3s.Identity()

    def _convex(self, pts: np.ndarray) -> Any:
        coal = self._coal
        verts = coal.StdVec_Vec3s()
        for p in pts:
            verts.append(np.asarray(p, dtype=float))
        tris = coal.StdVec_Triangle()
        for f in ((1, 2, 3), (0, 3, 2), (0, 1, 3), (0, 2, 1)):
            tris.append(coal.Triangle(*f))
        return coal.Convex(verts, tris)

    def __call__(
        self, mods: np.ndarray, pairs: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d, _, points = self.near(mods, pairs, np.inf)
        return d, points[: len(d)], points[len(d) :]

    def near(self, mods: np.ndarray, pairs: np.ndarray, within: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:func:`near_points` (closest points fetched only for the pairs closer than ``within``:
        each fetch is a Python-level copy)."""
        va, vb, fn, req, res, tf = self._va, self._vb, self._fn, self._req, self._res, self._tf
        d: list[float] = []
        near: list[int] = []
        points_i: list[np.ndarray] = []
        points_j: list[np.ndarray] = []
        corners = iter(mods.take(pairs.ravel(), axis=0))  # modules i and j of each pair in turn
        for n, (a, b) in enumerate(zip(corners, corners, strict=True)):  # 2M rows: never uneven
            va[...] = a
            vb[...] = b
            res.clear()  # a reused DistanceResult otherwise keeps the smaller earlier minimum
            dist = fn(tf, tf, req, res)
            d.append(dist)
            if dist < within:
                near.append(n)
                points_i.append(res.getNearestPoint1())
                points_j.append(res.getNearestPoint2())
        points = np.array(points_i + points_j, dtype=float) if near else np.zeros((0, 3))
        return np.array(d, dtype=float), np.array(near, dtype=np.int64), points


NarrowPhase = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]
"""(modules (N, 4, 3), pairs (K, 2)) -> (signed distances (K,), p_i (K, 3), p_j (K, 3))."""


class FrameNarrow:
    """Open-frame modules (``shape="frame"``): each module is capsules, not a solid tetrahedron.

    The hardware module is six 1/8" steel bars between four printed corner pieces. Here: a
    capsule of radius ``bar_radius`` along each of the six edges (corner to corner), and per
    corner three capsules of radius ``corner_radius`` along its edges over ``corner_length``
    from the corner (the corner piece's sockets; none if either is 0). The distance of two
    modules is the least over their capsule pairs of the segment–segment distance minus both
    radii (signed: < 0 overlap), vectorised over all pairs (:func:`segment_closest_points`).
    The closest points returned are those on the capsules' axes, i.e. on the tetrahedron's
    edges: their barycentric weights (``direction="contact"``) put the contact force on the
    edge's two corners, and p_i − p_j is the contact normal, so the barrier stays the gradient
    of its potential as on the solid path. Faces are open: modules may pass through each
    other's faces where solid tetrahedra would collide."""

    def __init__(self, bar_radius: float, corner_radius: float = 0.0, corner_length: float = 0.0) -> None:
        if not bar_radius > 0.0 or corner_radius < 0.0 or corner_length < 0.0:
            raise ValueError(f"need bar_radius > 0, corner_radius >= 0, corner_length >= 0, got {bar_radius}, {corner_radius}, {corner_length}")
        ends = [TET_EDGES]
        radii = [np.full(6, float(bar_radius))]
        fractions = [np.ones(6)]
        self.corner_length = float(corner_length)
        if corner_radius > 0.0 and corner_length > 0.0:
            ends.append(np.concatenate([TET_EDGES, TET_EDGES[:, ::-1]]))  # from each corner along each of its edges
            radii.append(np.full(12, float(corner_radius)))
            fractions.append(np.zeros(12))  # filled from the side length at each call
        #: (S, 2) corner indices (start, towards) of every capsule's axis, (S,) radii, m
        self._ends = np.concatenate(ends)
        self.radii = np.concatenate(radii)
        self._full = np.concatenate(fractions) > 0.0
        #: the largest radius: a frame lies within its tetrahedron inflated by this much
        self.inflation = float(self.radii.max())

    def segments(self, mods: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Axis ends (start (M, S, 3), end (M, S, 3)), m, of the capsules of modules ``mods`` (M, 4, 3)."""
        start = mods[:, self._ends[:, 0]]
        towards = mods[:, self._ends[:, 1]] - start
        length = norms(towards)[..., None]
        scale = np.where(self._full[None, :, None], 1.0, np.minimum(self.corner_length / np.maximum(length, 1e-300), 1.0))
        return start, start + scale * towards

    def __call__(self, mods: np.ndarray, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        k = len(pairs)
        if not k:
            return np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))
        start, end = self.segments(mods.take(pairs.ravel(), axis=0))  # (2K, S, 3): i, j of each pair in turn
        s = len(self.radii)
        a0, a1 = start[0::2, :, None], end[0::2, :, None]
        b0, b1 = start[1::2, None, :], end[1::2, None, :]
        c1, c2, dist = segment_closest_points(a0, a1, b0, b1)  # (K, S, S)
        gap = (dist - self.radii[:, None] - self.radii[None, :]).reshape(k, s * s)
        best = np.argmin(gap, axis=1)
        rows = np.arange(k)
        return gap[rows, best], c1.reshape(k, s * s, 3)[rows, best], c2.reshape(k, s * s, 3)[rows, best]


def near_points(
    narrow: NarrowPhase, mods: np.ndarray, pairs: np.ndarray, within: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Signed distances (K,) of module ``pairs`` (K, 2) of ``mods`` (N, 4, 3), m, the positions
    (A,) ascending of the pairs with d < ``within`` (m), and their closest points (2A, 3): p_i of
    each, then p_j. The backend's own ``near`` if it has one (coal), else all points and a
    selection (the same values)."""
    own = getattr(narrow, "near", None)
    if own is not None:
        return cast(tuple[np.ndarray, np.ndarray, np.ndarray], own(mods, pairs, within))
    d, pi, pj = narrow(mods, pairs)
    near = (d < within).nonzero()[0]
    return d, near, np.concatenate([pi.take(near, axis=0), pj.take(near, axis=0)])


BACKENDS: dict[str, Callable[[], NarrowPhase]] = {
    "coal": CoalNarrow,
    "numpy": ExactNarrow,
}
"""The narrow phases :class:`~.contact.SelfCollision` builds by name; any other object with a
:data:`NarrowPhase` call can be passed to it instead (the tests and bench compare python-fcl)."""

