"""Row-wise vector kernels for the small arrays of a simulation step.

Each gives the bits of the numpy form it names (the same floating-point operations in the same
order) for less call overhead: on arrays of tens to a few hundred 3-vectors the axis handling
of ``np.linalg.norm`` and ``np.cross`` costs more than their arithmetic. ``determinants`` is
the exception: the Leibniz formula agrees with ``np.linalg.det``'s LU to round-off, not to the
bit, at about half its cost on small stacks. bench/bench_kernels.py
measures both forms in one process.
"""

from __future__ import annotations

import numpy as np

__all__ = ["cross", "determinants", "norms"]


def norms(a: np.ndarray) -> np.ndarray:
    """Euclidean norms along the last axis of ``a`` (..., n): ``np.linalg.norm(a, axis=-1)``'s bits."""
    return np.asarray(np.sqrt(np.add.reduce(a * a, axis=-1)))


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products along the last axis of ``a``, ``b`` (..., 3) (broadcast): ``np.cross(a, b)``'s
    bits (each component a product difference, as np.cross computes it)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


# det of (N, 3, 3) matrices flattened to (N, 9): Σ over the 6 permutations p of sign(p)·a₀ₚ₀a₁ₚ₁a₂ₚ₂
_DET_ROW0 = np.array([0, 0, 1, 1, 2, 2])
_DET_ROW1 = 3 + np.array([1, 2, 0, 2, 0, 1])
_DET_ROW2 = 6 + np.array([2, 1, 2, 0, 1, 0])
_DET_SIGN = np.array([1.0, -1.0, -1.0, 1.0, 1.0, -1.0])


def determinants(a: np.ndarray) -> np.ndarray:
    """(N,) determinants of ``a`` (N, 3, 3) by the Leibniz formula (``np.linalg.det`` to round-off)."""
    flat = a.reshape(-1, 9)
    return np.asarray((flat.take(_DET_ROW0, axis=1) * flat.take(_DET_ROW1, axis=1) * flat.take(_DET_ROW2, axis=1)) @ _DET_SIGN)
