"""Module–module self-collision: broad phase, GJK narrow phase and barrier forces.

Implements the paper's Sec. III-B (eq. 8–11) in SI units, with the corrections listed below.

Pipeline of :meth:`SelfCollision.forces` for vertices ``q`` (4N, 3), metres:

1. **Broad phase** – every module is bounded by the sphere around its centroid with the largest
   centroid-to-corner distance R of the current ``q`` (≈ circumradius s·√6/4). A
   :class:`scipy.spatial.cKDTree` over the N centroids returns all pairs with centroid distance
   ≤ 2R + d_max + margin (``query_pairs``); pairs that share a joint (``excluded_pairs``) are
   dropped. Cost ~ N log N; no pair that can come within d_max is missed. Up to
   :data:`BRUTE_FORCE_MAX_MODULES` modules every non-excluded pair is tested instead (cheaper).
2. **Narrow phase** – the exact distance between the two solid tetrahedra (convex hulls of their
   4 corners) and the closest points p_i, p_j, one GJK call per remaining pair: ``coal``
   (default; two reusable ``coal.Convex`` objects whose vertex buffers are overwritten in place
   and one ``coal.ComputeDistance`` functor, so nothing is rebuilt per call), ``fcl``
   (python-fcl, which cannot update vertices, so one ``fcl.Convex`` is built per involved module
   and step) or ``numpy`` (:func:`tetra_distance_reference`, exact, vectorised: the test oracle).
   Penetration gives a negative (signed) distance. With ``exact_within`` finite (the simulator
   passes d_max: its step limit resolves, through :meth:`SelfCollision.narrow_phase`, the few
   bounded pairs that could limit a step), a vectorised separating-axis bound comes first
   (:func:`separation_lower_bounds`, along the centroid axis); pairs whose bound is already
   ≥ ``exact_within`` keep that bound as their distance and skip GJK (most candidates of the
   ring). The bound reuses the broad phase's centroid offsets.
3. **Forces** – for pairs with d < d_max, f_ij = γ_β β(d) û on the vertices of module i that span
   the feature (vertex, edge or face) containing p_i, split equally, and f_ji = −f_ij on the
   feature of module j containing p_j (read from the barycentric coordinates of p_i, p_j:
   Cramer's rule, or with ``regular_side`` the closed form for regular tetrahedra). Total
   force is zero for every pair (linear momentum is conserved; the pair torque is not zero in
   general, as in the paper). The barrier is evaluated once per step, for these pairs only.
   Only they need closest points (coal returns each as a Python-level copy): the
   :class:`CollisionResult` fields the step does not read (closest points, feature corners,
   ``n_capped``) are filled on first access, the closest points of the exact pairs beyond
   d_max by the narrow phase run again.

Its cost per step is broken down in docs/performance.md (bench/bench_collision.py).

Corrections to the printed equations:

* **Barrier (eq. 10).** As printed, β(d) = ((d−d_min)/d)² − ((d_max−d_min)/d_max)² is ≤ 0 on
  (d_min, d_max) – an *attractive* force along p_ci − p_cj – bounded, and identically zero when
  d_min = 0. We use the repulsive rational barrier (see :func:`trussbot_core.barrier.barrier`)
  β(d) = ((d_max − d)/(d − d_min))², d_min < d < d_max, and 0 for d ≥ d_max.
* **Distribution (eq. 11).** The printed f_ji/|V_pi| is a typo: f_ji is divided by |V_pj|,
  the size of module j's closest feature; otherwise momentum is not conserved.
* **Penetration.** Eq. 8 switches the force *off* for d ≤ d_min. Here a pair with d ≤ d_min
  (which should not happen) receives the capped force γ_β·β_max along the centroid axis, spread
  over all four corners of each module, and is counted in :attr:`CollisionResult.n_penetrating`.
  The barrier is also capped at β_max just above d_min (counted in ``n_capped``); no NaN/inf.

Direction û: ``direction="centroid"`` (the paper's) uses (p_ci − p_cj)/‖·‖;
``direction="witness"`` uses the closest-point separation (p_i − p_j)/‖·‖, the contact normal,
which is the physical push direction for non-spherical bodies (for face–face contact it is the
face normal, while the centroid axis tilts strongly when the faces are offset sideways, adding a
spurious tangential push); it falls back to the centroid axis when ‖p_i − p_j‖ < 1e-12 m or
d ≤ max(d_min, 0) (for overlapping bodies GJK/EPA witness points give p_i − p_j pointing into
the other body, i.e. an attractive direction). ``direction="contact"`` (the simulator's
default, ``ModelParams.collision_direction``) uses the witness normal with the forces spread by
the closest points' barycentric weights: the gradient of the gap, so that the barrier is the
force of a potential, which the Newton step needs.

Default distances (module side s = 57.5 mm): d_min = 0 (solid tetrahedra may touch, not
overlap) and d_max = 2 mm ≈ 0.035 s. d_max must stay below the closest approach of modules
that do not share a joint in the rest configurations, or the barrier would deform them: in the
paper's 14-modules-per-turn helix the closest non-connected modules (i, i+3, the opposite bars
of each four-bar) are 29.7 mm (0.52 s) apart; at 12 modules per turn successive turns
(i, i+9) are 12.9 mm apart and they touch near 11.5 per turn. It must also exceed the travel
of a corner per time step so that a pair meets the barrier over several steps rather than
jumping through it (ring gait: ~0.1 mm per 0.05 s step). With γ_β = 1 N, a pair pressed
together with force F settles at d − d_min = (d_max − d_min)/(1 + √(F/γ_β)): 1 mm for 1 N,
0.25 mm for 50 N (a paper-strength tendon).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from functools import partial
from typing import Any, Literal, NamedTuple, cast

import numpy as np
from scipy.spatial import cKDTree

from .barrier import DEFAULT_BETA_MAX, barrier_open, barrier_with_derivative, check_range

__all__ = [
    "DEFAULT_D_MAX",
    "DEFAULT_D_MIN",
    "DEFAULT_GAMMA_BETA",
    "FEATURE_TOLERANCE",
    "CollisionForces",
    "CollisionResult",
    "FrameNarrow",
    "SelfCollision",
    "barycentric_weights",
    "brute_force_pairs",
    "closest_vertex_sets",
    "regular_barycentric_weights",
    "segment_closest_points",
    "separation_lower_bounds",
    "tetra_distance_reference",
]

DEFAULT_D_MIN = 0.0
"""Default d_min, m: solid tetrahedra may touch but not overlap."""
DEFAULT_D_MAX = 2.0e-3
"""Default d_max, m (0.035 of the 57.5 mm module side; see the module docstring)."""
DEFAULT_GAMMA_BETA = 1.0
"""Default barrier strength γ_β, N (paper: 1.0 in kg·N·mm units, i.e. 1 N)."""
FEATURE_TOLERANCE = 1.0e-4
"""Barycentric weight above which a corner is in the closest feature (≈ 6 µm at s = 57.5 mm)."""
BRUTE_FORCE_MAX_MODULES = 40
"""Up to this many modules the broad phase tests every non-excluded pair (listed once) instead
of building a k-d tree, which is cheaper for so few (docs/performance.md)."""

Direction = Literal["centroid", "witness", "contact"]

# face k of a tetrahedron is the one opposite corner k
_TET_FACES = np.array([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]])
_TET_EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])
_CHUNK = 4096
_CORNER_COORDS = np.arange(12)  # flat x, y, z offsets of a module's 4 corners in q.ravel()
_CIRCUMRADIUS = math.sqrt(6.0) / 4.0  # circumradius of the regular tetrahedron of unit edge


def _adjugate_indices() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Flat indices into (e1, e2, e3) (9,) such that row j, component c of [e1 e2 e3]'s
    adjugate (the cross product e_{j+1} × e_{j+2}, indices mod 3) is A·B − C·D."""
    rows = np.repeat(np.arange(3), 3)
    comp = np.tile(np.arange(3), 3)
    first, second = 3 * ((rows + 1) % 3), 3 * ((rows + 2) % 3)
    c1, c2 = (comp + 1) % 3, (comp + 2) % 3
    return first + c1, second + c2, first + c2, second + c1


_ADJ_A, _ADJ_B, _ADJ_C, _ADJ_D = _adjugate_indices()


# ---------------------------------------------------------------------------------------------
# exact numpy geometry (reference and test oracle)


def segment_closest_points(
    p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest points of segments [p1, q1] and [p2, q2] (broadcast over leading axes, (..., 3)).

    Returns (c1 (..., 3), c2 (..., 3), distance (...)). The squared distance is a convex quadratic
    in the segment parameters (s, t) ∈ [0, 1]², so its minimum is the interior stationary point
    or the clamped 1-D minimum on one of the four sides; all five are evaluated. Segments must have
    non-zero length.
    """
    p1, q1, p2, q2 = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (p1, q1, p2, q2)))
    d1 = q1 - p1
    d2 = q2 - p2
    r = p1 - p2
    a = np.einsum("...i,...i->...", d1, d1)
    e = np.einsum("...i,...i->...", d2, d2)
    b = np.einsum("...i,...i->...", d1, d2)
    c = np.einsum("...i,...i->...", d1, r)
    f = np.einsum("...i,...i->...", d2, r)
    denom = a * e - b * b
    ok = denom > 1e-12 * a * e
    safe = np.where(ok, denom, 1.0)
    s_in = (b * f - c * e) / safe
    t_in = (a * f - b * c) / safe
    ok &= (s_in >= 0.0) & (s_in <= 1.0) & (t_in >= 0.0) & (t_in <= 1.0)
    zero = np.zeros_like(a)
    one = np.ones_like(a)
    s_all = np.stack(
        [s_in, zero, one, np.clip(-c / a, 0.0, 1.0), np.clip((b - c) / a, 0.0, 1.0)], axis=-1
    )
    t_all = np.stack(
        [t_in, np.clip(f / e, 0.0, 1.0), np.clip((f + b) / e, 0.0, 1.0), zero, one], axis=-1
    )
    diff = (
        r[..., None, :] + s_all[..., None] * d1[..., None, :] - t_all[..., None] * d2[..., None, :]
    )
    dist2 = np.einsum("...ki,...ki->...k", diff, diff)
    dist2[..., 0] = np.where(ok, dist2[..., 0], np.inf)
    k = np.argmin(dist2, axis=-1)
    s = np.take_along_axis(s_all, k[..., None], axis=-1)
    t = np.take_along_axis(t_all, k[..., None], axis=-1)
    c1 = p1 + s * d1
    c2 = p2 + t * d2
    return c1, c2, np.sqrt(np.take_along_axis(dist2, k[..., None], axis=-1)[..., 0])


def _vertex_face_interior(points: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance (K, 4, 4) from corner a of ``points`` (K, 4, 3) to the interior of face k of
    ``tets`` (K, 4, 3) where the orthogonal projection falls inside the face (else inf), and the
    projections (K, 4, 4, 3)."""
    tri = tets[:, _TET_FACES]  # (K, 4 faces, 3, 3)
    t0 = tri[:, None, :, 0]  # (K, 1, 4, 3)
    e1 = tri[:, None, :, 1] - t0
    e2 = tri[:, None, :, 2] - t0
    n = np.cross(e1, e2)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    w = points[:, :, None, :] - t0  # (K, 4, 4, 3)
    h = np.einsum("...i,...i->...", w, n)
    proj = points[:, :, None, :] - h[..., None] * n
    v = proj - t0
    d00 = np.einsum("...i,...i->...", e1, e1)
    d01 = np.einsum("...i,...i->...", e1, e2)
    d11 = np.einsum("...i,...i->...", e2, e2)
    d20 = np.einsum("...i,...i->...", v, e1)
    d21 = np.einsum("...i,...i->...", v, e2)
    den = d00 * d11 - d01 * d01
    bv = (d11 * d20 - d01 * d21) / den
    bw = (d00 * d21 - d01 * d20) / den
    inside = (bv >= 0.0) & (bw >= 0.0) & (bv + bw <= 1.0)
    return np.where(inside, np.abs(h), np.inf), proj


def _sat_separation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Largest separating-axis gap (K,) of tetrahedra ``a``, ``b`` (K, 4, 3), m.

    Axes: the 8 face normals and the 36 edge×edge cross products. Positive: disjoint (a lower bound
    of the distance); ≤ 0: the polytopes overlap by exactly −gap (the penetration depth: for convex
    polytopes the minimum translational distance lies along one of these axes).
    """
    ea = a[:, _TET_EDGES[:, 1]] - a[:, _TET_EDGES[:, 0]]  # (K, 6, 3)
    eb = b[:, _TET_EDGES[:, 1]] - b[:, _TET_EDGES[:, 0]]
    na = np.cross(ea[:, [0, 0, 1, 3]], ea[:, [1, 2, 2, 4]])  # 4 face normals (any sign)
    nb = np.cross(eb[:, [0, 0, 1, 3]], eb[:, [1, 2, 2, 4]])
    edge_axes = np.cross(ea[:, :, None, :], eb[:, None, :, :]).reshape(-1, 36, 3)
    axes = np.concatenate([na, nb, edge_axes], axis=1)  # (K, 44, 3)
    norm = np.linalg.norm(axes, axis=-1)
    scale = np.max(np.einsum("kei,kei->ke", ea, ea), axis=1)[:, None]
    valid = norm > 1e-9 * scale
    axes = axes / np.where(valid, norm, 1.0)[..., None]
    pa = axes @ a.transpose(0, 2, 1)  # (K, 44, 4) projections
    pb = axes @ b.transpose(0, 2, 1)
    gap = np.maximum(pb.min(-1) - pa.max(-1), pa.min(-1) - pb.max(-1))
    return np.asarray(np.where(valid, gap, -np.inf).max(axis=1))


def separation_lower_bounds(mods: np.ndarray, centroids: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """Lower bounds (K,) of the distance between the tetrahedra of module ``pairs`` (K, 2), m:
    the gap between their corners' projections onto the axis through their ``centroids``
    (N, 3) (separation along any unit axis is ≤ the distance; ≤ 0 says nothing). ``mods``
    (N, 4, 3) corners, m. One axis only: a numpy call costs as much as hundreds of corner
    projections, and on the 31-ring gait the centroid axis alone proves 18 of the ~35
    broad-phase candidates farther than 8 mm (the eight face normals added four more for
    twice the cost)."""
    offsets = centroids.take(pairs[:, 0], axis=0) - centroids.take(pairs[:, 1], axis=0)
    return _axis_gaps(mods, pairs, offsets, np.einsum("kc,kc->k", offsets, offsets))


def _axis_gaps(mods: np.ndarray, pairs: np.ndarray, offsets: np.ndarray, lengths2: np.ndarray) -> np.ndarray:
    """:func:`separation_lower_bounds` from the centroid offsets c_i − c_j (K, 3), m, of the
    ``pairs`` and their squared lengths (K,), m²: corners projected on u = (c_i − c_j)/‖·‖
    (corner index first, so the min / max run over the leading axis, not a short last one)."""
    u = offsets / np.maximum(np.sqrt(lengths2), 1e-300)[:, None]
    proj = np.einsum("kpvc,kc->pvk", mods.take(pairs, axis=0), u)  # (2, 4, K): corners of i, then of j
    return np.asarray(proj[0].min(axis=0) - proj[1].max(axis=0))


def _tetra_distance_chunk(
    a: np.ndarray, b: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    k = a.shape[0]
    rows = np.arange(k)
    # vertex–face-interior, both ways
    dab, pab = _vertex_face_interior(a, b)  # corners of a vs faces of b
    dba, pba = _vertex_face_interior(b, a)
    # edge–edge (covers vertex–vertex and vertex–edge)
    sa = a[:, _TET_EDGES]  # (K, 6, 2, 3)
    sb = b[:, _TET_EDGES]
    c1, c2, dee = segment_closest_points(
        sa[:, :, None, 0], sa[:, :, None, 1], sb[:, None, :, 0], sb[:, None, :, 1]
    )
    cands = np.concatenate([dab.reshape(k, 16), dba.reshape(k, 16), dee.reshape(k, 36)], axis=1)
    best = np.argmin(cands, axis=1)
    dist = cands[rows, best]
    pa = np.empty((k, 3))
    pb = np.empty((k, 3))
    m = best < 16
    idx = best[m]
    pa[m] = a[rows[m], idx // 4]
    pb[m] = pab.reshape(k, 16, 3)[rows[m], idx]
    m = (best >= 16) & (best < 32)
    idx = best[m] - 16
    pb[m] = b[rows[m], idx // 4]
    pa[m] = pba.reshape(k, 16, 3)[rows[m], idx]
    m = best >= 32
    idx = best[m] - 32
    pa[m] = c1.reshape(k, 36, 3)[rows[m], idx]
    pb[m] = c2.reshape(k, 36, 3)[rows[m], idx]
    sep = _sat_separation(a, b)
    hit = sep <= 0.0
    dist = np.where(hit, sep, dist)
    pa[hit] = a[hit].mean(axis=1)
    pb[hit] = b[hit].mean(axis=1)
    return dist, pa, pb


def tetra_distance_reference(
    a: np.ndarray, b: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact signed distance between solid tetrahedra, vectorised (independent of GJK).

    ``a``, ``b``: (K, 4, 3) corners, m. Returns (d (K,), p_a (K, 3), p_b (K, 3)). For disjoint
    pairs d is the minimum over the 16 + 16 corner–face-interior and 36 edge–edge distances and
    p_a, p_b are closest points. For touching/overlapping pairs (no separating axis) d = −(exact
    penetration depth) ≤ 0 and p_a, p_b are the two centroids (not witness points).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape or a.ndim != 3 or a.shape[1:] != (4, 3):
        raise ValueError(f"need two (K, 4, 3) arrays, got {a.shape} and {b.shape}")
    k = a.shape[0]
    d = np.empty(k)
    pa = np.empty((k, 3))
    pb = np.empty((k, 3))
    for lo in range(0, k, _CHUNK):
        sl = slice(lo, lo + _CHUNK)
        d[sl], pa[sl], pb[sl] = _tetra_distance_chunk(a[sl], b[sl])
    return d, pa, pb


def barycentric_weights(tets: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Barycentric weights (K, 4), rows summing to 1, of ``points`` (K, 3) in ``tets`` (K, 4, 3)."""
    tets = np.asarray(tets, dtype=float)
    k = tets.shape[0]
    edges = (tets[:, 1:] - tets[:, :1]).reshape(k, 9)  # e1, e2, e3 from corner 0, flat
    r = np.asarray(points, dtype=float) - tets[:, 0]
    # Cramer's rule on [e1 e2 e3] x = r: the rows of the adjugate are e2×e3, e3×e1, e1×e2, all
    # nine components from four flat gathers (cheaper than a batched np.linalg.solve of a few
    # 3 x 3 systems, whose cost is call overhead)
    adj = (edges.take(_ADJ_A, axis=1) * edges.take(_ADJ_B, axis=1) - edges.take(_ADJ_C, axis=1) * edges.take(_ADJ_D, axis=1)).reshape(k, 3, 3)
    det = np.einsum("ki,ki->k", edges[:, :3], adj[:, 0])
    x = np.einsum("kji,ki->kj", adj, r) / det[:, None]
    return np.concatenate([1.0 - x.sum(axis=1, keepdims=True), x], axis=1)


def regular_barycentric_weights(corners: np.ndarray, offsets: np.ndarray, side: float) -> np.ndarray:
    """Barycentric weights (K, 4) of points in *regular* tetrahedra of edge ``side`` (m), closed
    form: w_b = 1/4 + 3 (p − c)·(v_b − c) / (4 R²) = 1/4 + 2 (p − c)·(v_b − c) / s².

    ``corners`` (K, 4, 3) are v_b − c and ``offsets`` (K, 3) are p − c, m, relative to each
    tetrahedron's centroid c. Exact for regular tetrahedra, whose corners satisfy
    (v_a − c)·(v_b − c) = R² for a = b and −R²/3 otherwise (R² = 3 s²/8); for others use
    :func:`barycentric_weights`.
    """
    return np.asarray(0.25 + (2.0 / (side * side)) * np.einsum("kvc,kc->kv", corners, offsets))


def _feature_mask(weights: np.ndarray, tol: float) -> np.ndarray:
    """Corners (K, 4) bool with weight > ``tol``, plus the corner of largest weight. The weights
    of a row sum to 1, so the largest is ≥ 1/4 (up to round-off) and already included for any
    ``tol`` < 0.2: the argmax is only taken above that."""
    mask = weights > tol
    if not tol < 0.2:
        mask[np.arange(weights.shape[0]), np.argmax(weights, axis=1)] = True
    return mask


def closest_vertex_sets(
    tets: np.ndarray, points: np.ndarray, tol: float = FEATURE_TOLERANCE
) -> np.ndarray:
    """Corners (K, 4) bool spanning the feature (vertex, edge, face) that contains each point.

    A corner belongs to the set when its barycentric weight exceeds ``tol``; never empty (the
    corner of largest weight is always included).
    """
    return _feature_mask(barycentric_weights(tets, points), tol)


def brute_force_pairs(
    q: np.ndarray, cutoff: float, excluded_pairs: np.ndarray | None = None
) -> np.ndarray:
    """All module pairs (K, 2), i < j, with centroid distance ≤ ``cutoff`` (m), O(N²) (tests)."""
    c = np.asarray(q, dtype=float).reshape(-1, 4, 3).mean(axis=1)
    n = c.shape[0]
    i, j = np.triu_indices(n, 1)
    keep = np.linalg.norm(c[i] - c[j], axis=1) <= cutoff
    pairs = np.stack([i[keep], j[keep]], axis=1).astype(np.int64)
    if excluded_pairs is not None and len(excluded_pairs):
        ex = _pair_keys(np.asarray(excluded_pairs, dtype=np.int64), n)
        pairs = pairs[~np.isin(_pair_keys(pairs, n), ex)]
    return pairs


def _pair_keys(pairs: np.ndarray, n: int) -> np.ndarray:
    p = np.sort(pairs.reshape(-1, 2), axis=1)
    return np.asarray(p[:, 0] * n + p[:, 1], dtype=np.int64)


# ---------------------------------------------------------------------------------------------
# narrow-phase backends


class _NumpyNarrow:
    def __call__(
        self, mods: np.ndarray, pairs: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return tetra_distance_reference(mods[pairs[:, 0]], mods[pairs[:, 1]])


class _CoalNarrow:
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
        """:func:`_near_points` (closest points fetched only for the pairs closer than ``within``:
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


class _FclNarrow:
    """python-fcl: one ``fcl.Convex`` + ``CollisionObject`` per involved module and call."""

    _FACES = np.array([3, 1, 2, 3, 3, 0, 3, 2, 3, 0, 1, 3, 3, 0, 2, 1])

    def __init__(self) -> None:
        import fcl

        self._fcl = fcl
        self._req = fcl.DistanceRequest(
            enable_nearest_points=True,
            enable_signed_distance=True,
            gjk_solver_type=fcl.GJKSolverType.GST_INDEP,
        )

    def __call__(
        self, mods: np.ndarray, pairs: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        fcl = self._fcl
        used = np.unique(pairs)
        objs: dict[int, Any] = {
            int(m): fcl.CollisionObject(fcl.Convex(mods[m], 4, self._FACES)) for m in used
        }
        k = pairs.shape[0]
        d = np.empty(k)
        pa = np.empty((k, 3))
        pb = np.empty((k, 3))
        for n, (i, j) in enumerate(pairs.tolist()):
            res = fcl.DistanceResult()
            d[n] = fcl.distance(objs[i], objs[j], self._req, res)
            pa[n], pb[n] = res.nearest_points
        return d, pa, pb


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
        ends = [_TET_EDGES]
        radii = [np.full(6, float(bar_radius))]
        fractions = [np.ones(6)]
        self.corner_length = float(corner_length)
        if corner_radius > 0.0 and corner_length > 0.0:
            ends.append(np.concatenate([_TET_EDGES, _TET_EDGES[:, ::-1]]))  # from each corner along each of its edges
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
        length = np.linalg.norm(towards, axis=2, keepdims=True)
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


def _near_points(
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

_BACKENDS: dict[str, Callable[[], NarrowPhase]] = {
    "coal": _CoalNarrow,
    "fcl": _FclNarrow,
    "numpy": _NumpyNarrow,
}


# ---------------------------------------------------------------------------------------------
# result and driver


_DEFERRED_FIELDS = frozenset({"points_i", "points_j", "vertices_i", "vertices_j", "n_capped"})
"""Fields of a :class:`SelfCollision` result computed on first access (the step reads none)."""


@dataclass(frozen=True)
class CollisionResult:
    """Narrow-phase outcome of one step for the K broad-phase candidate pairs.

    - pairs: (K, 2) module indices, i < j; distances: (K,) signed, m (< 0: overlap depth);
      exact where ``exact`` (K,) bool, otherwise a separating-axis lower bound ≥ the detector's
      ``exact_within`` (such pairs get no force: ``exact_within`` ≥ d_max).
    - points_i / points_j: (K, 3) closest points on module i / j, m (NaN where not ``exact``).
    - vertices_i / vertices_j: (K, 4) bool, corners of the closest feature (vertex, edge or face)
      of module i / j for the pairs within d_max (those that receive a force); all four for
      penetrating pairs and for pairs beyond d_max (their features are not resolved).
    - n_penetrating: pairs with d ≤ d_min; n_capped: pairs within d_max whose barrier hit β_max
      (penetrating ones included); d_max: the force cutoff used, m.

    A result of :class:`SelfCollision` computes the fields in :data:`_DEFERRED_FIELDS` when one
    of them is first read (a simulator step reads only pairs and distances); they hold the
    values an eager computation gives: the closest points of the exact pairs beyond d_max come
    from the same narrow phase run then on a copy of the corners.
    """

    pairs: np.ndarray
    distances: np.ndarray
    points_i: np.ndarray
    points_j: np.ndarray
    vertices_i: np.ndarray
    vertices_j: np.ndarray
    n_penetrating: int
    n_capped: int
    d_max: float
    exact: np.ndarray

    @classmethod
    def _deferred(cls, resolve: Callable[[], dict[str, Any]], **eager: Any) -> CollisionResult:
        """A result with the ``eager`` fields set whose others (:data:`_DEFERRED_FIELDS`) are
        ``resolve()``'s, called when one is first read."""
        result = object.__new__(cls)
        result.__dict__.update(eager, _resolve=resolve)
        return result

    def __getattr__(self, name: str) -> Any:
        # reached only for attributes that are not set: the deferred fields of a _deferred result
        state = self.__dict__
        if name not in _DEFERRED_FIELDS or "_resolve" not in state:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        state.update(state["_resolve"]())
        del state["_resolve"]
        return state[name]

    def __getstate__(self) -> dict[str, Any]:
        """Every field, deferred ones resolved (pickle and copy)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @property
    def active(self) -> np.ndarray:
        """(K,) bool: pairs that receive a force (d < d_max)."""
        return np.asarray(self.distances < self.d_max)

    @property
    def min_distance(self) -> float:
        """Smallest distance over the candidate pairs, m (inf if none; a lower bound ≥
        ``exact_within`` when no pair was resolved exactly)."""
        return float(self.distances.min()) if self.distances.size else float("inf")


@dataclass(frozen=True)
class CollisionForces:
    """Barrier forces of one configuration, and per pair that receives one what its stiffness
    needs (the simulator's rank-one terms).

    - forces: (4N, 3) N on every vertex.
    - pairs: (K, 2) the pairs with d < d_max; slopes: (K,) dβ/dd of their barrier, 1/m.
    - directions: (K, 3) unit û: module i is pushed along +û, module j along −û.
    - shares_i / shares_j: (K, 4) the fraction of the pair force on each corner of module i / j
      (1/|V_p| on the closest feature, 0 elsewhere).
    """

    forces: np.ndarray
    pairs: np.ndarray
    slopes: np.ndarray
    directions: np.ndarray
    shares_i: np.ndarray
    shares_j: np.ndarray


class _Active(NamedTuple):
    """The A pairs of a :class:`CollisionResult` that receive a force (d < d_max), as the force
    pass needs them: ``rows`` (A,) into the result's pairs; ``pairs`` (A, 2) their modules and
    ``sides`` (2A,) the same, modules i then modules j; ``distances`` (A,) m; ``offsets`` (A, 3)
    centroid offsets c_i − c_j, m; ``beta``, ``slope`` (A,) barrier and dβ/dd (1/m);
    ``masks`` (2A, 4) bool closest-feature corners and ``points`` (2A, 3) closest points, m,
    rows of module i then of module j; ``n_penetrating`` of them with d ≤ d_min."""

    rows: np.ndarray
    pairs: np.ndarray
    sides: np.ndarray
    distances: np.ndarray
    offsets: np.ndarray
    beta: np.ndarray
    slope: np.ndarray
    masks: np.ndarray
    points: np.ndarray
    n_penetrating: int


def _no_active() -> _Active:
    """An :class:`_Active` of no pair."""
    return _Active(
        np.zeros(0, np.int64), np.zeros((0, 2), np.int64), np.zeros(0, np.int64), np.zeros(0),
        np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros((0, 4), bool), np.zeros((0, 3)), 0,
    )  # fmt: skip


def _deferred_fields(
    narrow: NarrowPhase, mods: np.ndarray, pairs: np.ndarray, exact: np.ndarray, active: _Active, beta_max: float
) -> dict[str, Any]:
    """The :data:`_DEFERRED_FIELDS` of a :class:`SelfCollision` result for modules ``mods``
    (N, 4, 3), m, candidate ``pairs`` (K, 2), ``exact`` (K,) bool and its pairs in range
    ``active``: the closest points of the exact pairs beyond d_max (the force pass does not
    need them) from ``narrow`` again."""
    k, rows = len(pairs), active.rows
    a = len(rows)
    points_i, points_j = np.full((2, k, 3), np.nan)
    points_i[rows], points_j[rows] = active.points[:a], active.points[a:]
    rest = exact.copy()
    rest[rows] = False
    rest = rest.nonzero()[0]
    if len(rest):
        _, points_i[rest], points_j[rest] = narrow(mods, pairs.take(rest, axis=0))
    verts = np.ones((2, k, 4), dtype=bool)
    verts[:, rows] = active.masks.reshape(2, a, 4)
    return {
        "points_i": points_i,
        "points_j": points_j,
        "vertices_i": verts[0],
        "vertices_j": verts[1],
        "n_capped": int(np.count_nonzero(active.beta >= beta_max)),
    }


class SelfCollision:
    """Barrier forces between solid tetrahedral modules that do not share a joint.

    Parameters: ``n_modules`` N; ``excluded_pairs`` (P, 2) module pairs that share a joint (any
    order); ``d_min`` < ``d_max`` distances, m; ``gamma_beta`` γ_β, N; ``backend`` "coal" |
    "fcl" | "numpy"; ``direction`` "centroid" (paper) | "witness" | "contact" (the witness
    normal applied at the closest points through their barycentric weights: the exact gradient
    of the gap, so the barrier is the force of the potential γ_β·Φ(d)); ``beta_max`` barrier cap;
    ``feature_tol`` barycentric threshold of the closest-feature corners; ``margin`` (m) extra
    broad-phase reach; ``exact_within`` (m, ≥ d_max): candidate pairs whose separating-axis
    lower bound is already ≥ this skip the narrow phase (inf: every candidate is resolved);
    ``regular_side`` (m or None): every module is a regular tetrahedron of this edge length (up
    to round-off), so the closest features come from the closed-form
    :func:`regular_barycentric_weights` instead of a Cramer solve per point (None: any shape);
    ``shape`` "solid" (tetrahedra, ``backend``'s GJK) or "frame" (open frames of capsules,
    :class:`FrameNarrow` with ``frame`` = (bar radius, corner radius, corner length), m).
    """

    def __init__(
        self,
        n_modules: int,
        excluded_pairs: np.ndarray,
        d_min: float = DEFAULT_D_MIN,
        d_max: float = DEFAULT_D_MAX,
        gamma_beta: float = DEFAULT_GAMMA_BETA,
        backend: str = "coal",
        *,
        direction: str = "centroid",
        beta_max: float = DEFAULT_BETA_MAX,
        feature_tol: float = FEATURE_TOLERANCE,
        margin: float = 0.0,
        exact_within: float = np.inf,
        regular_side: float | None = None,
        shape: str = "solid",
        frame: tuple[float, float, float] | None = None,
    ) -> None:
        if n_modules < 1:
            raise ValueError(f"n_modules must be >= 1, got {n_modules}")
        check_range(d_min, d_max)
        if gamma_beta < 0.0 or beta_max <= 0.0:
            raise ValueError(f"need gamma_beta >= 0 and beta_max > 0, got {gamma_beta}, {beta_max}")
        if backend not in _BACKENDS:
            raise ValueError(f"backend must be one of {sorted(_BACKENDS)}, got {backend!r}")
        if direction not in ("centroid", "witness", "contact"):
            raise ValueError(f"direction must be 'centroid', 'witness' or 'contact', got {direction!r}")
        ex = np.asarray(excluded_pairs, dtype=np.int64).reshape(-1, 2)
        if ex.size and (ex.min() < 0 or ex.max() >= n_modules):
            raise ValueError(f"excluded_pairs must index modules 0..{n_modules - 1}")
        self.n_modules = int(n_modules)
        self.d_min = float(d_min)
        self.d_max = float(d_max)
        self.gamma_beta = float(gamma_beta)
        self.beta_max = float(beta_max)
        self.backend = backend
        self.direction = cast(Direction, direction)
        self.feature_tol = float(feature_tol)
        if margin < 0.0:
            raise ValueError(f"margin must be >= 0, got {margin}")
        #: extra broad-phase reach, m: pairs up to d_max + margin apart get distances (no force
        #: beyond d_max), so a caller can limit a step before a pair crosses the barrier range.
        self.margin = float(margin)
        if not exact_within >= d_max:
            raise ValueError(f"exact_within must be >= d_max = {d_max}, got {exact_within}")
        #: candidates proven at least this far apart (m) are not passed to the narrow phase
        self.exact_within = float(exact_within)
        self._excluded = np.unique(_pair_keys(ex, n_modules))
        #: (K, 2) every pair i < j not excluded, lexicographic, for the brute-force broad phase
        self._all_pairs: np.ndarray | None = None
        if n_modules <= BRUTE_FORCE_MAX_MODULES:
            i, j = np.triu_indices(n_modules, 1)
            all_pairs = np.stack([i, j], axis=1).astype(np.int64)
            self._all_pairs = all_pairs[~np.isin(i * n_modules + j, self._excluded)]
            self._all_i = np.ascontiguousarray(self._all_pairs[:, 0])
            self._all_j = np.ascontiguousarray(self._all_pairs[:, 1])
        if regular_side is not None and not regular_side > 0.0:
            raise ValueError(f"regular_side must be > 0 (m) or None, got {regular_side}")
        #: edge length of the regular modules, m (None: general tetrahedra)
        self.regular_side = None if regular_side is None else float(regular_side)
        if shape not in ("solid", "frame"):
            raise ValueError(f"shape must be 'solid' or 'frame', got {shape!r}")
        #: "solid" tetrahedra (``backend``'s GJK) or an open "frame" (:class:`FrameNarrow` of
        #: ``frame`` = (bar radius, corner radius, corner length), m; its own exact distances)
        self.shape = shape
        self._narrow: NarrowPhase = _BACKENDS[backend]() if shape == "solid" else FrameNarrow(*(frame or (1.5875e-3, 0.0, 0.0)))
        #: how far a module reaches beyond its tetrahedron, m (bounds and cutoff widen by twice this)
        self._inflation = self._narrow.inflation if isinstance(self._narrow, FrameNarrow) else 0.0
        #: (N, 12) flat indices into the (4N, 3) forces of each module's 12 corner coordinates
        self._corner_coords = 12 * np.arange(self.n_modules)[:, None] + _CORNER_COORDS
        self.result: CollisionResult | None = None

    # -- phases --------------------------------------------------------------------------------

    def _modules(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (4 * self.n_modules, 3):
            raise ValueError(f"q must have shape ({4 * self.n_modules}, 3), got {q.shape}")
        if not np.isfinite(q).all():
            raise ValueError("q contains non-finite values")
        return q.reshape(self.n_modules, 4, 3)

    def cutoff(self, q: np.ndarray) -> float:
        """Broad-phase centroid cutoff 2R + d_max + margin, m; R = largest centroid–corner distance."""
        mods = self._modules(q)
        return self._cutoff(mods - mods.mean(axis=1)[:, None])

    def _cutoff(self, rel: np.ndarray) -> float:
        """Cutoff from the corners relative to their centroids ``rel`` (N, 4, 3), m; with
        ``regular_side`` also checks R against the regular circumradius s·√6/4."""
        radius = math.sqrt(float((rel**2).sum(axis=-1).max()))
        if self.regular_side is not None and abs(radius - self.regular_side * _CIRCUMRADIUS) > 1e-6 * self.regular_side:
            raise ValueError(
                f"regular_side={self.regular_side} m but a module corner is {radius} m from its centroid "
                f"(regular: {self.regular_side * _CIRCUMRADIUS} m)"
            )
        return 2.0 * radius + 2.0 * self._inflation + max(self.d_max, 0.0) + self.margin

    def broad_phase(self, q: np.ndarray) -> np.ndarray:
        """Candidate pairs (K, 2), i < j, lexicographically sorted: centroid distance ≤
        :meth:`cutoff`, excluded pairs removed."""
        mods = self._modules(q)
        cent = mods.mean(axis=1)
        return self._broad(mods - cent[:, None], cent)[0]

    def _broad(self, rel: np.ndarray, cent: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Candidate pairs (K, 2) for corners ``rel`` (N, 4, 3) relative to centroids ``cent``
        (N, 3), m, with their centroid offsets c_i − c_j (K, 3), m, and squared lengths (K,), m²."""
        if self.n_modules < 2:
            return np.zeros((0, 2), dtype=np.int64), np.zeros((0, 3)), np.zeros(0)
        if self._all_pairs is not None:
            # take(axis=0), not fancy indexing: the same rows, 3-5x less call overhead
            offsets = cent.take(self._all_i, axis=0) - cent.take(self._all_j, axis=0)
            lengths2 = np.einsum("kc,kc->k", offsets, offsets)
            cutoff = self._cutoff(rel)
            keep = (lengths2 <= cutoff * cutoff).nonzero()[0]
            return self._all_pairs.take(keep, axis=0), offsets.take(keep, axis=0), lengths2[keep]
        pairs = cKDTree(cent).query_pairs(self._cutoff(rel), output_type="ndarray")
        pairs = np.sort(pairs.astype(np.int64).reshape(-1, 2), axis=1)
        if self._excluded.size and pairs.size:
            keys = pairs[:, 0] * self.n_modules + pairs[:, 1]
            pos = np.minimum(np.searchsorted(self._excluded, keys), self._excluded.size - 1)
            pairs = pairs[self._excluded[pos] != keys]
        pairs = np.asarray(pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))])
        offsets = cent.take(pairs[:, 0], axis=0) - cent.take(pairs[:, 1], axis=0)
        return pairs, offsets, np.einsum("kc,kc->k", offsets, offsets)

    def narrow_phase(
        self, q: np.ndarray, pairs: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Backend distances for module ``pairs`` (K, 2) of ``q`` (4N, 3): signed d (K,), m, and
        closest points p_i, p_j (K, 3), m (no broad phase, no exclusion)."""
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        return self._narrow(self._modules(q), pairs)

    def detect(self, q: np.ndarray) -> CollisionResult:
        """Broad + narrow phase for vertices ``q`` (4N, 3), m; also stored in :attr:`result`."""
        return self._detect(self._modules(q))[0]

    def _distances(
        self, mods: np.ndarray, pairs: np.ndarray, offsets: np.ndarray, lengths2: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Signed distances (K,) and exactness (K,) of ``pairs`` of modules ``mods`` (N, 4, 3)
        with centroid offsets (K, 3) and their squared lengths (K,) – the narrow phase for every
        pair whose separating-axis bound is below ``exact_within`` – then the rows (A,) with
        d < d_max and their closest points (2A, 3), m: p_i of each, then p_j."""
        k = len(pairs)
        if k == 0:
            return np.zeros(0), np.ones(0, dtype=bool), np.zeros(0, np.int64), np.zeros((0, 3))
        if not math.isfinite(self.exact_within):
            d, act, points = _near_points(self._narrow, mods, pairs, self.d_max)
            return d, np.ones(k, dtype=bool), act, points
        d = _axis_gaps(mods, pairs, offsets, lengths2)
        if self._inflation:
            d -= 2.0 * self._inflation  # a frame lies within its tetrahedron inflated by this
        exact = d < self.exact_within
        idx = exact.nonzero()[0]
        if not len(idx):
            return d, exact, idx, np.zeros((0, 3))
        d[idx], near, points = _near_points(self._narrow, mods, pairs.take(idx, axis=0), self.d_max)
        return d, exact, idx.take(near), points

    def _detect(
        self, mods: np.ndarray, cent: np.ndarray | None = None, rel: np.ndarray | None = None
    ) -> tuple[CollisionResult, _Active]:
        """:class:`CollisionResult` of modules ``mods`` (N, 4, 3), m (stored in :attr:`result`),
        and what the forces of its pairs within d_max need (:class:`_Active`); ``cent`` (N, 3)
        their centroids and ``rel`` (N, 4, 3) the corners relative to them, m (default: computed)."""
        if cent is None:
            cent = mods.sum(axis=1) * 0.25
        if rel is None:
            rel = mods - cent[:, None]
        pairs, offsets, lengths2 = self._broad(rel, cent)
        d, exact, act, points = self._distances(mods, pairs, offsets, lengths2)
        active = self._active(mods, rel, cent, pairs, offsets, d, act, points) if len(act) else _no_active()
        self.result = CollisionResult._deferred(
            partial(_deferred_fields, self._narrow, mods.copy(), pairs, exact, active, self.beta_max),
            pairs=pairs,
            distances=d,
            n_penetrating=active.n_penetrating,
            d_max=self.d_max,
            exact=exact,
        )
        return self.result, active

    def _active(
        self, mods: np.ndarray, rel: np.ndarray, cent: np.ndarray, pairs: np.ndarray, offsets: np.ndarray,
        d: np.ndarray, act: np.ndarray, points: np.ndarray,
    ) -> _Active:  # fmt: skip
        """:class:`_Active` of the candidate ``pairs`` (K, 2) at rows ``act`` (A ≥ 1,), d < d_max,
        with closest points ``points`` (2A, 3), m (of modules ``mods``, corners ``rel`` relative
        to centroids ``cent``; centroid ``offsets`` (K, 3) and distances ``d`` (K,) of all K)."""
        pairs_act = pairs.take(act, axis=0)
        sides = pairs_act.T.ravel()
        d_act = d.take(act)
        a = len(act)
        if d_act.min() > self.d_min:  # none penetrates: every pair is pushed at its closest features
            beta, slope = barrier_open(d_act, self.d_min, self.d_max, self.beta_max)
            masks = self._feature_sets(mods, rel, cent, sides, points)
            n_penetrating = 0
        else:
            beta, slope = barrier_with_derivative(d_act, self.d_min, self.d_max, self.beta_max)
            masks = np.ones((2, a, 4), dtype=float if self.direction == "contact" else bool)  # all four corners for the penetrating ones
            feature = (d_act > self.d_min).nonzero()[0]
            if len(feature):
                both = np.concatenate([feature, feature + a])
                found = self._feature_sets(mods, rel, cent, sides.take(both), points.take(both, axis=0))
                masks[:, feature] = found.reshape(2, -1, 4)
            masks = masks.reshape(2 * a, 4)
            n_penetrating = a - len(feature)
        return _Active(act, pairs_act, sides, d_act, offsets.take(act, axis=0), beta, slope, masks, points, n_penetrating)

    def _feature_sets(
        self, mods: np.ndarray, rel: np.ndarray, cent: np.ndarray, sides: np.ndarray, points: np.ndarray
    ) -> np.ndarray:
        """:func:`closest_vertex_sets` (M, 4) of ``points`` (M, 3), m, on modules ``sides`` (M,)."""
        if self.regular_side is None:
            weights = barycentric_weights(mods.take(sides, axis=0), points)
        else:
            offsets = points - cent.take(sides, axis=0)
            weights = regular_barycentric_weights(rel.take(sides, axis=0), offsets, self.regular_side)
        if self.direction == "contact":  # the closest point's own weights (≥ 0, summing to 1)
            clipped = np.maximum(weights, 0.0)
            return np.asarray(clipped / clipped.sum(axis=1, keepdims=True))
        return _feature_mask(weights, self.feature_tol)

    def forces_from(self, q: np.ndarray, result: CollisionResult) -> np.ndarray:
        """Per-vertex forces (4N, 3), N, for a :class:`CollisionResult` of the same ``q``."""
        return self._forces_from(self._modules(q), result).forces

    def _forces_from(self, mods: np.ndarray, result: CollisionResult) -> CollisionForces:
        act = np.flatnonzero(result.distances < result.d_max)
        pairs = result.pairs[act]
        d_act = result.distances[act]
        cent = mods.sum(axis=1) * 0.25
        # the general barrier: a result of another detector may hold distances ≥ this d_max
        beta, slope = barrier_with_derivative(d_act, self.d_min, self.d_max, self.beta_max)
        masks = np.concatenate([result.vertices_i[act], result.vertices_j[act]])
        points = np.concatenate([result.points_i[act], result.points_j[act]])
        offsets = cent[pairs[:, 0]] - cent[pairs[:, 1]]
        n_penetrating = int(np.count_nonzero(~(d_act > self.d_min)))
        return self._forces(_Active(act, pairs, pairs.T.ravel(), d_act, offsets, beta, slope, masks, points, n_penetrating))

    def _forces(self, active: _Active) -> CollisionForces:
        """Barrier forces of the pairs ``active`` (:class:`CollisionForces`)."""
        a = len(active.rows)
        if not a:
            none = np.zeros((0, 4))
            return CollisionForces(np.zeros((self.n_modules * 4, 3)), np.zeros((0, 2), np.int64), np.zeros(0), np.zeros((0, 3)), none, none)
        axis = active.offsets
        un = np.sqrt((axis * axis).sum(axis=1))  # np.linalg.norm's bits without its overhead
        if un.min() < 1e-15:
            axis = axis.copy()
            axis[un < 1e-15] = (1.0, 0.0, 0.0)  # coincident centroids (deep overlap): any fixed axis
            un = np.sqrt((axis * axis).sum(axis=1))
        u = axis / un[:, None]
        if self.direction in ("witness", "contact"):
            # only for separated pairs: for overlaps, p_i − p_j points *into* the other body
            w = active.points[:a] - active.points[a:]
            wn = np.linalg.norm(w, axis=1)
            use = (active.distances > max(self.d_min, 0.0)) & (wn > 1e-12)
            u[use] = w[use] / wn[use, None]
        f = (self.gamma_beta * active.beta)[:, None] * u
        # f_ij on the feature of module i, −f_ij on that of j, both sides at once: rows i then j
        mask = active.masks
        share = mask / mask.sum(axis=1, keepdims=True)  # (2A, 4): 1/|V_p| on the feature (weights: as they are)
        coords = self._corner_coords.take(active.sides, axis=0).ravel()  # (2A·12,) flat x, y, z of the 4 corners
        values = share[..., None] * np.concatenate([f, -f])[:, None, :]  # (2A, 4, 3)
        out = np.bincount(coords, weights=values.ravel(), minlength=12 * self.n_modules)
        return CollisionForces(out.reshape(-1, 3), active.pairs, active.slope, u, share[:a], share[a:])

    def forces(self, q: np.ndarray) -> np.ndarray:
        """Self-collision forces (4N, 3), N, on vertices ``q`` (4N, 3), m; see :attr:`result`."""
        return self.contact_forces(q).forces

    def contact_forces(
        self, q: np.ndarray, centroids: np.ndarray | None = None, arms: np.ndarray | None = None
    ) -> CollisionForces:
        """Detection (stored in :attr:`result`) and barrier forces for vertices ``q`` (4N, 3), m,
        with the per-pair terms a stiffness needs (:class:`CollisionForces`).

        A caller that has them may pass the module ``centroids`` (N, 3), m, as computed here
        (``q.reshape(N, 4, 3).sum(axis=1) * 0.25``), and the ``arms`` (4N, 3), m, each vertex
        minus its module's centroid (e.g. ``reduced.RigidFrame(q)``'s ``centre`` and ``r``);
        the result is that of ``contact_forces(q)`` when they hold those bits."""
        mods = self._modules(q)
        if centroids is not None and centroids.shape != (self.n_modules, 3):
            raise ValueError(f"centroids must have shape ({self.n_modules}, 3), got {centroids.shape}")
        if arms is not None and arms.shape != (4 * self.n_modules, 3):
            raise ValueError(f"arms must have shape ({4 * self.n_modules}, 3), got {arms.shape}")
        return self._forces(self._detect(mods, centroids, None if arms is None else arms.reshape(self.n_modules, 4, 3))[1])

    @property
    def min_distance(self) -> float:
        """Smallest pair distance of the last :meth:`detect` / :meth:`forces`, m (inf if none)."""
        return self.result.min_distance if self.result is not None else float("inf")
