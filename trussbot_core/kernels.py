"""Row-wise vector kernels for the small arrays of a simulation step.

Each gives the bits of the numpy form it names (the same floating-point operations in the same
order) for less call overhead: on arrays of tens to a few hundred 3-vectors the axis handling
of ``np.linalg.norm`` and ``np.cross`` costs more than their arithmetic.
bench/bench_kernels.py measures both forms in one process.
"""

from __future__ import annotations

import numpy as np

__all__ = ["cross", "norms"]


def norms(a: np.ndarray) -> np.ndarray:
    """Euclidean norms along the last axis of ``a`` (..., n): ``np.linalg.norm(a, axis=-1)``'s bits."""
    return np.asarray(np.sqrt(np.add.reduce(a * a, axis=-1)))


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products along the last axis of ``a``, ``b`` (..., 3) (broadcast): ``np.cross(a, b)``'s
    bits (each component a product difference, as np.cross computes it)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)

