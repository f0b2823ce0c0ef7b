"""BLAS threads for small dense work: the step's matrices are small, so it runs BLAS
single-threaded, and the count is set and restored directly (docs/performance.md)."""

from __future__ import annotations

from functools import lru_cache
from typing import Any

from threadpoolctl import ThreadpoolController

__all__ = ["blas_libraries", "limit_blas_threads"]


@lru_cache(maxsize=1)
def blas_libraries() -> tuple[Any, ...]:
    """threadpoolctl's controllers of the loaded BLAS libraries (found once)."""
    return tuple(lib for lib in ThreadpoolController().lib_controllers if lib.user_api == "blas")


def limit_blas_threads(n: int) -> list[tuple[Any, int]]:
    """Set every BLAS library not at ``n`` threads to ``n``; returns (library, previous count)
    of those changed, for the caller to restore: threadpoolctl's ``limit`` without its per-call
    library lookup and context manager, which cost more than a small step's solve."""
    changed = []
    for lib in blas_libraries():
        count = lib.num_threads
        if count != n:
            lib.set_num_threads(n)
            changed.append((lib, count))
    return changed
