"""LAPACK and BLAS called from compiled code: scipy's own routines, the ones ``scipy.linalg``'s
wrappers call, so a compiled kernel factorizes to the bit as ``scipy.linalg.lapack`` does.

numba cannot cache a kernel that holds a ctypes function pointer (its address changes from one
process to the next), so each routine's address (``scipy.linalg.cython_lapack`` /
``cython_blas``) is registered with LLVM under a name of its own when this module is imported,
and the kernels call it by that name (``numba.types.ExternalFunction``): cached machine code
finds the routine again in every process. Fortran conventions: every argument by pointer,
matrices column-major. numba checks a cached kernel against its own source file only, so a
change here also calls for compiled.py's cache to be made again (scripts/setup.sh drops both).
"""

from __future__ import annotations

from typing import Any

import llvmlite.binding as llvm
import numba
import numpy as np
from numba.core import types
from numba.extending import get_cython_function_address

__all__ = ["gesv", "potrf", "syrk_gram"]

_POINTER = types.voidptr


def _external(module: str, name: str, arguments: int) -> Any:
    """``name`` of scipy's ``module`` (``cython_lapack`` or ``cython_blas``) as a function of
    compiled code taking ``arguments`` pointers and returning nothing."""
    symbol = f"trussbot_{name}"
    llvm.add_symbol(symbol, get_cython_function_address(f"scipy.linalg.{module}", name))
    return types.ExternalFunction(symbol, types.void(*([_POINTER] * arguments)))


_dpotrf = _external("cython_lapack", "dpotrf", 5)
_dgesv = _external("cython_lapack", "dgesv", 8)
_dsyrk = _external("cython_blas", "dsyrk", 10)

_L, _U, _T = ord("L"), ord("U"), ord("T")


@numba.njit(cache=True, nogil=True)
def _int(value: int) -> np.ndarray:
    """A Fortran INTEGER argument."""
    return np.full(1, value, np.int32)


@numba.njit(cache=True, nogil=True)
def _char(value: int) -> np.ndarray:
    """A Fortran CHARACTER argument (its code)."""
    return np.full(1, value, np.uint8)


@numba.njit(cache=True, nogil=True)
def potrf(matrix: np.ndarray, upper: bool) -> int:
    """In place, the Cholesky factor of the symmetric ``matrix`` (r, r), Fortran order, in its
    upper (``upper``) or lower triangle (the other triangle left as it was); returns ``info``:
    ``scipy.linalg.lapack.dpotrf``."""
    info = _int(0)
    n = matrix.shape[0]
    _dpotrf(_char(_U if upper else _L).ctypes, _int(n).ctypes, matrix.ctypes, _int(max(n, 1)).ctypes, info.ctypes)
    return int(info[0])


@numba.njit(cache=True, nogil=True)
def gesv(matrix: np.ndarray, rhs: np.ndarray) -> int:
    """In place, ``rhs`` (r, m) ← ``matrix``⁻¹ ``rhs`` by LU with partial pivoting (``matrix``
    (r, r) overwritten by its factors), both Fortran order; returns ``info``:
    ``scipy.linalg.lapack.dgesv``."""
    info = _int(0)
    n = matrix.shape[0]
    pivots = np.empty(max(n, 1), np.int32)
    _dgesv(_int(n).ctypes, _int(rhs.shape[1]).ctypes, matrix.ctypes, _int(max(n, 1)).ctypes, pivots.ctypes, rhs.ctypes, _int(max(n, 1)).ctypes, info.ctypes)
    return int(info[0])


@numba.njit(cache=True, nogil=True)
def syrk_gram(rows: np.ndarray) -> np.ndarray:
    """(r, r) ``rows`` @ ``rows``ᵀ for C-ordered ``rows`` (r, n) as numpy's matmul makes it, to the
    bit: BLAS dsyrk on one triangle mirrored to the other, and for one row its dot product
    (numpy's matmul takes BLAS ddot there)."""
    r, n = rows.shape
    gram = np.zeros((r, r))
    if r == 0:
        return gram
    if r == 1:
        gram[0, 0] = np.dot(rows[0], rows[0])
        return gram
    one, zero = np.ones(1), np.zeros(1)
    # row-major rows (r, n) is column-major rowsᵀ (n, r): gram = (rowsᵀ)ᵀ rowsᵀ, its column-major lower triangle
    _dsyrk(_char(_L).ctypes, _char(_T).ctypes, _int(r).ctypes, _int(n).ctypes, one.ctypes, rows.ctypes, _int(max(n, 1)).ctypes, zero.ctypes, gram.ctypes, _int(r).ctypes)
    for a in range(r):  # row-major: the upper triangle holds it
        for b in range(a):
            gram[a, b] = gram[b, a]
    return gram
