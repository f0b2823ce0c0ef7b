"""Exact signed distance between solid tetrahedra in numpy, independent of GJK.

The ``numpy`` narrow phase (:class:`ExactNarrow`): exact where the corner–face and edge–edge
candidates decide, with the exact penetration depth from the separating axes for overlapping
pairs. The simulator uses it where exactness matters more than speed (the start
configuration's touching / overlapping check, ring assembly, ``trussbot analyze``); the tests
use it as the oracle of the GJK backends.
"""

from __future__ import annotations

import numpy as np

from ..kernels import cross, norms

__all__ = ["ExactNarrow", "segment_closest_points", "tetra_distance_reference"]

# face k of a tetrahedron is the one opposite corner k
TET_FACES = np.array([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]])
TET_EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])
_CHUNK = 4096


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
    tri = tets[:, TET_FACES]  # (K, 4 faces, 3, 3)
    t0 = tri[:, None, :, 0]  # (K, 1, 4, 3)
    e1 = tri[:, None, :, 1] - t0
    e2 = tri[:, None, :, 2] - t0
    n = cross(e1, e2)
    n /= norms(n)[..., None]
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
    ea = a[:, TET_EDGES[:, 1]] - a[:, TET_EDGES[:, 0]]  # (K, 6, 3)
    eb = b[:, TET_EDGES[:, 1]] - b[:, TET_EDGES[:, 0]]
    na = cross(ea[:, [0, 0, 1, 3]], ea[:, [1, 2, 2, 4]])  # 4 face normals (any sign)
    nb = cross(eb[:, [0, 0, 1, 3]], eb[:, [1, 2, 2, 4]])
    edge_axes = cross(ea[:, :, None, :], eb[:, None, :, :]).reshape(-1, 36, 3)
    axes = np.concatenate([na, nb, edge_axes], axis=1)  # (K, 44, 3)
    norm = norms(axes)
    scale = np.max(np.einsum("kei,kei->ke", ea, ea), axis=1)[:, None]
    valid = norm > 1e-9 * scale
    axes = axes / np.where(valid, norm, 1.0)[..., None]
    pa = axes @ a.transpose(0, 2, 1)  # (K, 44, 4) projections
    pb = axes @ b.transpose(0, 2, 1)
    gap = np.maximum(pb.min(-1) - pa.max(-1), pa.min(-1) - pb.max(-1))
    return np.asarray(np.where(valid, gap, -np.inf).max(axis=1))


def _tetra_distance_chunk(
    a: np.ndarray, b: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    k = a.shape[0]
    rows = np.arange(k)
    # vertex–face-interior, both ways
    dab, pab = _vertex_face_interior(a, b)  # corners of a vs faces of b
    dba, pba = _vertex_face_interior(b, a)
    # edge–edge (covers vertex–vertex and vertex–edge)
    sa = a[:, TET_EDGES]  # (K, 6, 2, 3)
    sb = b[:, TET_EDGES]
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


class ExactNarrow:
    def __call__(
        self, mods: np.ndarray, pairs: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return tetra_distance_reference(mods[pairs[:, 0]], mods[pairs[:, 1]])
