"""Closest features: which corners of a tetrahedron span the vertex, edge or face containing a
point, from its barycentric weights (Cramer's rule, or the closed form for regular
tetrahedra). The force pass spreads a pair's force over these corners."""

from __future__ import annotations

import numpy as np

__all__ = ["FEATURE_TOLERANCE", "barycentric_weights", "closest_vertex_sets", "regular_barycentric_weights"]

FEATURE_TOLERANCE = 1.0e-4
"""Barycentric weight above which a corner is in the closest feature (≈ 6 µm at s = 57.5 mm)."""


def _adjugate_indices() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Flat indices into (e1, e2, e3) (9,) such that row j, component c of [e1 e2 e3]'s
    adjugate (the cross product e_{j+1} × e_{j+2}, indices mod 3) is A·B − C·D."""
    rows = np.repeat(np.arange(3), 3)
    comp = np.tile(np.arange(3), 3)
    first, second = 3 * ((rows + 1) % 3), 3 * ((rows + 2) % 3)
    c1, c2 = (comp + 1) % 3, (comp + 2) % 3
    return first + c1, second + c2, first + c2, second + c1


_ADJ_A, _ADJ_B, _ADJ_C, _ADJ_D = _adjugate_indices()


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


def feature_mask(weights: np.ndarray, tol: float) -> np.ndarray:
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
    return feature_mask(barycentric_weights(tets, points), tol)
