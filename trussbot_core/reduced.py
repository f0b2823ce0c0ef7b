"""Linear algebra in rigid-module coordinates: ξ (6N,) = per module (δt, δθ).

A vertex v of module i moves by δp_v = δt_i + δθ_i × r_v, r_v = p_v − c_i (c_i the centroid),
i.e. δp_v = J_v ξ_i with J_v = [I, −[r_v]×] (3 × 6). Vertex-space stiffness terms are reduced
block by block, JᵀHJ, without forming J: a spring block B (3 × 3) between vertices a (module
i) and b (module j) adds J_aᵀBJ_a to (i, i), J_bᵀBJ_b to (j, j) and −J_aᵀBJ_b to (i, j), where
J_aᵀBJ_b = [[B, −B R_b], [R_a B, −R_a B R_b]] with R = [r]× (antisymmetric, so −Rᵀ = R).

Small systems (≤ ``DENSE_MAX`` unknowns) are assembled dense and Cholesky-factorized (LAPACK);
larger ones go into a fixed sparse pattern and a sparse LU (SuperLU, minimum-degree ordering).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

#: Reduced systems up to this many unknowns (40 modules) use dense Cholesky: measured crossover
#: with the sparse LU on this 2-core machine (bench/bench_sim.py).
DENSE_MAX = 240


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (..., 3) arrays (np.cross without its axis bookkeeping)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def cross_matrices(r: np.ndarray) -> np.ndarray:
    """(V, 3, 3) [r]× for (V, 3) vectors: [r]× x = r × x."""
    out = np.zeros((len(r), 3, 3))
    out[:, 0, 1], out[:, 0, 2] = -r[:, 2], r[:, 1]
    out[:, 1, 0], out[:, 1, 2] = r[:, 2], -r[:, 0]
    out[:, 2, 0], out[:, 2, 1] = -r[:, 1], r[:, 0]
    return out


def reduce_blocks(b: np.ndarray, ra: np.ndarray, rb: np.ndarray) -> np.ndarray:
    """(P, 6, 6) J_aᵀ B J_b for blocks ``b`` (P, 3, 3) and cross matrices ``ra``, ``rb``."""
    out = np.empty((len(b), 6, 6))
    b_rb = b @ rb
    out[:, :3, :3] = b
    out[:, :3, 3:] = -b_rb
    out[:, 3:, :3] = ra @ b
    out[:, 3:, 3:] = -(ra @ b_rb)
    return out


class RigidFrame:
    """Lever arms of every vertex about its module centroid at one configuration ``q`` (4N, 3)."""

    def __init__(self, q: np.ndarray) -> None:
        self.n_modules = len(q) // 4
        centre = q.reshape(-1, 4, 3).mean(axis=1)
        self.r = q - np.repeat(centre, 4, axis=0)
        self.cross = cross_matrices(self.r)

    def reduce_forces(self, f: np.ndarray) -> np.ndarray:
        """Jᵀf (6N,): net force and torque about the centroid per module, for f (V, 3) N."""
        out = np.empty((self.n_modules, 6))
        out[:, :3] = f.reshape(-1, 4, 3).sum(axis=1)
        out[:, 3:] = cross(self.r, f).reshape(-1, 4, 3).sum(axis=1)
        return out.ravel()

    def expand(self, xi: np.ndarray) -> np.ndarray:
        """J ξ (V, 3): linearised vertex displacements of module motions ``xi`` (6N,) or (6N, k)."""
        x = xi.reshape(self.n_modules, 6, -1)
        t = np.repeat(x[:, :3], 4, axis=0)
        w = np.repeat(x[:, 3:], 4, axis=0)
        moved = t + cross(np.moveaxis(w, 1, -1), self.r[:, None, :]).transpose(0, 2, 1)
        return np.asarray(moved[..., 0] if xi.ndim == 1 else moved)

    def rows(self, vertices: np.ndarray, axes: np.ndarray) -> np.ndarray:
        """(6N, K) columns Jᵀe for unit vectors e on coordinate ``axes`` of ``vertices`` (K,)."""
        out = np.zeros((6 * self.n_modules, len(vertices)))
        col = np.arange(len(vertices))
        base = 6 * (vertices // 4)
        out[base + axes, col] = 1.0
        # row `axes` of −[r]×, transposed: the torque of a unit force along `axes`
        out[base[:, None] + 3 + np.arange(3)[None, :], col[:, None]] = -self.cross[vertices, axes, :]
        return out


class Factorization(Protocol):
    def solve(self, rhs: np.ndarray) -> np.ndarray: ...


class _Cholesky:
    def __init__(self, mat: np.ndarray) -> None:
        self._factor = sla.cho_factor(mat, lower=False, check_finite=False)

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        return np.asarray(sla.cho_solve(self._factor, rhs, check_finite=False))


def factorize_sparse(mat: sp.spmatrix) -> spla.SuperLU:
    """Sparse LU of a symmetric positive definite matrix (minimum-degree ordering on AᵀA+A,
    symmetric mode, no pivoting: about twice as fast as SuperLU's defaults here)."""
    return spla.splu(sp.csc_matrix(mat), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})


class ReducedAssembler:
    """Assembles JᵀHJ for fixed vertex pairs (springs) plus per-vertex diagonal blocks.

    ``pairs`` (P, 2) vertex indices whose 3×3 spring blocks are given at every ``assemble``;
    extra rank-one terms (collisions) can be added per call.
    """

    def __init__(self, pairs: np.ndarray, n_modules: int, reuse: bool = True) -> None:
        self.n = 6 * n_modules
        self.dense = self.n <= DENSE_MAX
        self.reuse = reuse
        self._stale: StaleFactorization | None = None
        self.pairs = pairs
        mi, mj = pairs[:, 0] // 4, pairs[:, 1] // 4
        modules = np.arange(n_modules)
        # block list: diagonal per module, then (i,i), (j,j), (i,j), (j,i) per pair
        bi = np.concatenate([modules, mi, mj, mi, mj])
        bj = np.concatenate([modules, mi, mj, mj, mi])
        rows = (6 * bi)[:, None, None] + np.arange(6)[None, :, None]
        cols = (6 * bj)[:, None, None] + np.arange(6)[None, None, :]
        rows = np.broadcast_to(rows, (len(bi), 6, 6)).ravel()
        cols = np.broadcast_to(cols, (len(bi), 6, 6)).ravel()
        keys = rows.astype(np.int64) * self.n + cols
        if self.dense:
            self._keys = keys
        else:
            unique, self._inverse = np.unique(keys, return_inverse=True)
            self._indices = (unique % self.n).astype(np.int32)
            self._indptr = np.searchsorted(unique // self.n, np.arange(self.n + 1)).astype(np.int32)
            self._size = len(unique)

    def assemble(
        self,
        frame: RigidFrame,
        pair_blocks: np.ndarray,
        diag_blocks: np.ndarray,
        rank_one: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
        reuse: bool = True,
    ) -> Factorization:
        """Factorization of JᵀHJ (``reuse``: may be a stale LU + CG, see ``StaleFactorization``;
        pass False for one-off matrices so they do not displace the step's cached LU). ``pair_blocks`` (P, 3, 3) N/m for ``pairs``; ``diag_blocks``
        (V, 3, 3) N/m; ``rank_one`` = (module pairs (K, 2), g (K, 12) reduced gradients, k (K,)
        N/m) adds k·g gᵀ on the two modules' 12 unknowns."""
        a, b = self.pairs[:, 0], self.pairs[:, 1]
        ra, rb = frame.cross[a], frame.cross[b]
        module_diag = reduce_blocks(diag_blocks, frame.cross, frame.cross).reshape(-1, 4, 6, 6).sum(axis=1)
        ab = reduce_blocks(pair_blocks, ra, rb)
        vals = np.concatenate(
            [module_diag, reduce_blocks(pair_blocks, ra, ra), reduce_blocks(pair_blocks, rb, rb), -ab, -ab.transpose(0, 2, 1)]
        ).ravel()
        if self.dense:
            mat = np.bincount(self._keys, weights=vals, minlength=self.n * self.n).reshape(self.n, self.n)
            if rank_one is not None:
                _add_rank_one(mat, *rank_one)
            return _Cholesky(mat)
        data = np.bincount(self._inverse, weights=vals, minlength=self._size)
        sparse = sp.csc_matrix((data, self._indices, self._indptr), shape=(self.n, self.n))
        if rank_one is not None:
            sparse = (sparse + _rank_one_sparse(self.n, *rank_one)).tocsc()
        return self._reusing(sparse) if (self.reuse and reuse) else factorize_sparse(sparse)

    def _reusing(self, mat: sp.csc_matrix) -> Factorization:
        """Reuse the last sparse LU across steps as a preconditioner (see ``StaleFactorization``)."""
        if self._stale is None or self._stale.age >= REFACTOR_EVERY or self._stale.failed:
            self._stale = StaleFactorization(mat, factorize_sparse(mat))
        else:
            self._stale = StaleFactorization(mat, self._stale.lu, self._stale.age + 1)
        return self._stale


#: A reused factorization is renewed after this many steps even if it still converges.
REFACTOR_EVERY = 10
#: Conjugate-gradient iterations allowed with a stale factorization before refactorizing.
STALE_MAX_ITER = 12


class StaleFactorization:
    """Solves ``mat x = b`` with the LU of a nearby earlier matrix as CG preconditioner.

    Between steps the reduced matrix changes little (geometry moves by < 2 mm per step), so a
    few preconditioned CG iterations (each one sparse product + one triangular solve pair)
    replace a new factorization. If CG does not reach ``rtol`` within ``STALE_MAX_ITER``
    iterations the matrix is factorized afresh (``failed`` then tells the assembler).
    """

    def __init__(self, mat: sp.csc_matrix, lu: spla.SuperLU, age: int = 0, rtol: float = 1e-10) -> None:
        self.mat, self.lu, self.age, self.rtol = mat, lu, age, rtol
        self.failed = False
        self.iterations = 0

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        if self.age == 0:
            return np.asarray(self.lu.solve(rhs))
        if rhs.ndim == 2:
            return np.column_stack([self.solve(rhs[:, k]) for k in range(rhs.shape[1])])
        op = spla.LinearOperator(self.mat.shape, matvec=self.lu.solve, dtype=float)
        count = [0]

        def tick(_: np.ndarray) -> None:
            count[0] += 1

        x, info = spla.cg(self.mat, rhs, x0=self.lu.solve(rhs), rtol=self.rtol, atol=0.0, maxiter=STALE_MAX_ITER, M=op, callback=tick)
        self.iterations += count[0]
        if info == 0:
            return np.asarray(x)
        self.failed = True
        self.lu, self.age = factorize_sparse(self.mat), 0
        return np.asarray(self.lu.solve(rhs))


def _rank_one_dofs(pairs: np.ndarray) -> np.ndarray:
    return np.concatenate([6 * pairs[:, [0]] + np.arange(6), 6 * pairs[:, [1]] + np.arange(6)], axis=1)


def _add_rank_one(mat: np.ndarray, pairs: np.ndarray, g: np.ndarray, k: np.ndarray) -> None:
    dofs = _rank_one_dofs(pairs)
    vals = k[:, None, None] * g[:, :, None] * g[:, None, :]
    flat = (dofs[:, :, None] * mat.shape[0] + dofs[:, None, :]).ravel()
    np.add.at(mat.reshape(-1), flat, vals.ravel())


def _rank_one_sparse(n: int, pairs: np.ndarray, g: np.ndarray, k: np.ndarray) -> sp.csc_matrix:
    dofs = _rank_one_dofs(pairs)
    vals = k[:, None, None] * g[:, :, None] * g[:, None, :]
    rows = np.broadcast_to(dofs[:, :, None], vals.shape).ravel()
    cols = np.broadcast_to(dofs[:, None, :], vals.shape).ravel()
    return sp.csc_matrix((vals.ravel(), (rows, cols)), shape=(n, n))
