"""Broad phase: the module pairs whose centroids are close enough to need a distance.

A module lies within the sphere about its centroid through its farthest corner, so two modules
whose centroids are farther apart than the sum of those radii plus d_max (and a margin) cannot
meet the barrier; pairs that share a joint are never candidates.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .. import compiled

__all__ = ["BRUTE_FORCE_MAX_MODULES", "BroadPhase", "brute_force_pairs"]

BRUTE_FORCE_MAX_MODULES = 40
"""Up to this many modules the broad phase tests every non-excluded pair (listed once) instead
of building a k-d tree, which is cheaper for so few (docs/performance.md)."""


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
        ex = pair_keys(np.asarray(excluded_pairs, dtype=np.int64), n)
        pairs = pairs[~np.isin(pair_keys(pairs, n), ex)]
    return pairs


def pair_keys(pairs: np.ndarray, n: int) -> np.ndarray:
    p = np.sort(pairs.reshape(-1, 2), axis=1)
    return np.asarray(p[:, 0] * n + p[:, 1], dtype=np.int64)


class BroadPhase:
    """Candidate pairs of ``n_modules`` modules by centroid distance, the ``excluded`` pairs
    (P, 2) (any order) left out: every non-excluded pair, listed once, up to
    :data:`BRUTE_FORCE_MAX_MODULES` modules, a :class:`scipy.spatial.cKDTree` above (~N log N;
    no pair within the cutoff is missed)."""

    def __init__(self, n_modules: int, excluded: np.ndarray) -> None:
        self.n_modules = n_modules
        #: (P,) sorted keys i·N + j of the excluded pairs
        self.excluded = np.unique(pair_keys(excluded, n_modules))
        #: (K, 2) every pair i < j not excluded, lexicographic, for the brute-force broad phase
        self._all_pairs: np.ndarray | None = None
        if n_modules <= BRUTE_FORCE_MAX_MODULES:
            i, j = np.triu_indices(n_modules, 1)
            all_pairs = np.stack([i, j], axis=1).astype(np.int64)
            self._all_pairs = all_pairs[~np.isin(i * n_modules + j, self.excluded)]
            self._all_i = np.ascontiguousarray(self._all_pairs[:, 0])
            self._all_j = np.ascontiguousarray(self._all_pairs[:, 1])

    def candidates(self, cent: np.ndarray, cutoff: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pairs (K, 2), i < j, lexicographically sorted, of the modules with centroids ``cent``
        (N, 3) at most ``cutoff`` apart, m, with their centroid offsets c_i − c_j (K, 3), m, and
        squared lengths (K,), m²."""
        if self._all_pairs is not None:
            keep, offsets, lengths2 = compiled.close_pairs(np.ascontiguousarray(cent, dtype=float), self._all_i, self._all_j, cutoff)
            return self._all_pairs.take(keep, axis=0), offsets, lengths2
        pairs = cKDTree(cent).query_pairs(cutoff, output_type="ndarray")
        pairs = np.sort(pairs.astype(np.int64).reshape(-1, 2), axis=1)
        if self.excluded.size and pairs.size:
            keys = pairs[:, 0] * self.n_modules + pairs[:, 1]
            pos = np.minimum(np.searchsorted(self.excluded, keys), self.excluded.size - 1)
            pairs = pairs[self.excluded[pos] != keys]
        pairs = np.asarray(pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))])
        offsets = cent.take(pairs[:, 0], axis=0) - cent.take(pairs[:, 1], axis=0)
        return pairs, offsets, np.einsum("kc,kc->k", offsets, offsets)
