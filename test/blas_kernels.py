"""Which of OpenBLAS's kernels scipy runs on this machine, for tests that compare a compiled
kernel with scipy's LAPACK to the bit.

``compiled.band_cholesky`` is LAPACK's ``dpbtf2`` with the rounding of OpenBLAS's Haswell
``daxpy`` (fused multiply-adds on each multiple of 16 entries): where scipy's OpenBLAS runs its
Haswell kernels (Haswell and Zen processors) its factors are scipy's to the bit; on other
processors they agree to round-off, and the tests compare them so. Import as
``from blas_kernels import same_as_lapack`` (pytest puts test/ on sys.path).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg  # noqa: F401  (loads scipy's OpenBLAS, so that threadpoolctl lists it)
from threadpoolctl import threadpool_info

__all__ = ["SCIPY_RUNS_HASWELL_KERNELS", "same_as_lapack"]

#: scipy's OpenBLAS runs its Haswell kernels here (the architecture OpenBLAS reports)
SCIPY_RUNS_HASWELL_KERNELS = any(
    info.get("internal_api") == "openblas" and "scipy" in info.get("filepath", "") and info.get("architecture") in {"Haswell", "Zen"}
    for info in threadpool_info()
)


def same_as_lapack(ours: np.ndarray, theirs: np.ndarray, rtol: float = 1e-12) -> bool:
    """``ours`` equals scipy's LAPACK result ``theirs`` to the bit where scipy runs OpenBLAS's
    Haswell kernels, else to ``rtol`` of its largest entry."""
    if ours.shape != theirs.shape:
        return False
    if SCIPY_RUNS_HASWELL_KERNELS:
        return bool(np.array_equal(ours, theirs))
    return bool(np.allclose(ours, theirs, rtol=0.0, atol=rtol * max(float(np.abs(theirs).max(initial=0.0)), 1e-300)))
