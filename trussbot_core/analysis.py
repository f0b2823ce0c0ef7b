"""Rigidity and stiffness analysis (paper eq. 1–6), sparse.

Rows of R and A: first the 6N module edges (one row each), then 3 rows per connection (one per
axis, eq. 2 and 5). Columns: the 12N coordinates of ``q.reshape(-1)`` (vertex-major, x y z).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .topology import Truss

#: Eigenvalues of K below this fraction of the joint stiffness count as zero modes.
ZERO_MODE_RTOL = 1e-8


def _edge_rows(truss: Truss, q: np.ndarray, normalise: bool) -> sp.csr_matrix:
    e = truss.edges()
    d = q[e[:, 0]] - q[e[:, 1]]
    if normalise:
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
    n_rows = len(e)
    rows = np.repeat(np.arange(n_rows), 6)
    cols = np.concatenate([3 * e[:, [0]] + np.arange(3), 3 * e[:, [1]] + np.arange(3)], axis=1).ravel()
    vals = np.concatenate([d, -d], axis=1).ravel()
    return sp.csr_matrix((vals, (rows, cols)), shape=(n_rows, 3 * truss.n_vertices))


def _connection_rows(truss: Truss) -> sp.csr_matrix:
    c = truss.connection_pairs()
    m = len(c)
    rows = np.repeat(np.arange(3 * m), 2)
    axis = np.tile(np.arange(3), m)
    cols = np.stack([3 * np.repeat(c[:, 0], 3) + axis, 3 * np.repeat(c[:, 1], 3) + axis], axis=1).ravel()
    vals = np.tile([1.0, -1.0], 3 * m)
    return sp.csr_matrix((vals, (rows, cols)), shape=(3 * m, 3 * truss.n_vertices))


def rigidity_matrix(truss: Truss, q: np.ndarray) -> sp.csr_matrix:
    """R, shape (6N + 3M, 12N): eq. 1 for edges (rows p_a − p_b, m) and eq. 2 for connections."""
    return sp.vstack([_edge_rows(truss, q, normalise=False), _connection_rows(truss)]).tocsr()


def adjacency_matrix(truss: Truss, q: np.ndarray) -> sp.csr_matrix:
    """A, shape (6N + 3M, 12N): eq. 4 (unit edge directions) and eq. 5 (I3 / −I3 per connection)."""
    return sp.vstack([_edge_rows(truss, q, normalise=True), _connection_rows(truss)]).tocsr()


def spring_constants(truss: Truss, k_edge: float, k_joint: float) -> np.ndarray:
    """Diagonal of C, shape (6N + 3M,): ``k_edge`` per edge then ``k_joint`` per connection axis (N/m)."""
    return np.concatenate([np.full(6 * truss.n_modules, k_edge), np.full(3 * truss.n_connections, k_joint)])


def stiffness_matrix(truss: Truss, q: np.ndarray, k_edge: float, k_joint: float) -> sp.csr_matrix:
    """K = AᵀCA (eq. 3), shape (12N, 12N), N/m."""
    a = adjacency_matrix(truss, q)
    c = sp.diags(spring_constants(truss, k_edge, k_joint))
    return (a.T @ c @ a).tocsr()


def rigid_body_modes(q: np.ndarray) -> np.ndarray:
    """Orthonormal basis (12N, 6) of the infinitesimal rigid motions of ``q`` (V, 3)."""
    v = len(q)
    p = q - q.mean(axis=0)
    basis = np.zeros((v, 3, 6))
    basis[:, :, :3] = np.eye(3)[None]
    for k, axis in enumerate(np.eye(3)):
        basis[:, :, 3 + k] = np.cross(axis, p)
    flat = basis.reshape(3 * v, 6)
    u, _, _ = np.linalg.svd(flat, full_matrices=False)
    return np.asarray(u)


def welded(truss: Truss, q: np.ndarray) -> np.ndarray:
    """Copy of ``q`` (V, 3) with the two corners of every connection moved to their midpoint.

    The paper's matrices assume coincident connected vertices; a prestressed truss (the ring)
    has small joint gaps, so it is analysed at its welded geometry. Joints shared by several
    connections are averaged over all copies.
    """
    pairs = truss.connection_pairs()
    n = truss.n_vertices
    graph = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, label = sp.csgraph.connected_components(graph, directed=False)
    counts = np.bincount(label)
    sums = np.zeros((label.max() + 1, 3))
    np.add.at(sums, label, q)
    return np.asarray((sums / counts[:, None])[label])


def _shift_invert_eigsh(mat: sp.spmatrix, k: int, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """k eigenpairs of symmetric ``mat`` nearest ``sigma`` (sorted ascending), via splu + eigsh."""
    n = mat.shape[0]
    lu = spla.splu((mat - sigma * sp.identity(n, format="csc")).tocsc())
    op = spla.LinearOperator((n, n), matvec=lu.solve, dtype=float)
    ncv = min(n - 1, max(2 * k + 1, 40))
    v0 = np.random.default_rng(0).standard_normal(n)
    mu, vec = spla.eigsh(op, k=k, which="LM", tol=1e-13, ncv=ncv, v0=v0)
    w = sigma + 1.0 / mu
    order = np.argsort(w)
    return w[order], vec[:, order]


def _smallest_eigenpairs(mat: sp.spmatrix, k: int, shift: float) -> tuple[np.ndarray, np.ndarray]:
    """k smallest eigenpairs of a symmetric PSD sparse matrix (shift-invert at −shift)."""
    n = mat.shape[0]
    k = min(k, n - 1)
    if n <= DENSE_LIMIT:
        w, v = np.linalg.eigh(mat.toarray())
        return w[:k], v[:, :k]
    return _shift_invert_eigsh(mat, k, -shift)


#: Systems up to this size are solved densely (exact reference, and faster than ARPACK).
DENSE_LIMIT = 600


def rigidity_nullity(truss: Truss, q: np.ndarray, sv_tol: float = 1e-9, max_modes: int = 256) -> int:
    """dim null(R) at the welded geometry.

    R's edge rows are normalised (A; the null space is unchanged), so singular values are
    scale-free. Rank is read from the augmented matrix H = [[0, A], [Aᵀ, 0]], whose eigenvalues
    are ±σ_i(A) plus |rows − cols| extra zeros: unlike AᵀA it does not square the small singular
    values, so exact zeros (~1e-15) stay well apart from the very soft bending modes of long
    chains (σ ~ 1e-7 at 1,000 modules). Zero eigenvalues of H = nullity(A) + nullity(Aᵀ).
    """
    a = adjacency_matrix(truss, welded(truss, q))
    rows, cols = a.shape
    if rows + cols <= DENSE_LIMIT:
        sv = np.linalg.svd(a.toarray(), compute_uv=False)
        return int(cols - np.sum(sv > sv_tol))
    h = sp.bmat([[None, a], [a.T, None]]).tocsc()
    k = 24
    while True:
        w, _ = _shift_invert_eigsh(h, k, sigma=1e-5)
        zeros = int(np.sum(np.abs(w) < sv_tol))
        if zeros < k or k >= max_modes:
            break
        k *= 2
    rank = (rows + cols - zeros) // 2
    return int(cols - rank)


@dataclass(frozen=True)
class ModeAnalysis:
    """Lowest eigenpairs of K and their classification.

    ``eigenvalues`` (k,) N/m ascending; ``eigenvectors`` (12N, k); ``zero_tolerance`` N/m;
    ``n_zero`` modes below it, of which ``n_rigid`` rigid-body motions and ``n_internal`` internal
    mechanisms; ``internal_modes`` (12N, n_internal) orthonormal, orthogonal to rigid motions.
    """

    eigenvalues: np.ndarray
    eigenvectors: np.ndarray
    zero_tolerance: float
    n_zero: int
    n_rigid: int
    n_internal: int
    internal_modes: np.ndarray


def stiffness_modes(
    truss: Truss, q: np.ndarray, k_edge: float, k_joint: float, k: int = 12, zero_rtol: float = ZERO_MODE_RTOL
) -> ModeAnalysis:
    """The ``k`` lowest eigenpairs of K by shift-invert (dense eigh for small systems)."""
    qw = welded(truss, q)
    stiff = stiffness_matrix(truss, qw, k_edge, k_joint)
    w, v = _smallest_eigenpairs(stiff, k, shift=1e-8 * k_joint)
    tol = zero_rtol * k_joint
    zero = v[:, w < tol]
    rigid = rigid_body_modes(qw)
    # principal angles between the zero space and the rigid motions: cosines ≈ 1 are rigid
    cosines = np.linalg.svd(zero.T @ rigid, compute_uv=False) if zero.size else np.zeros(0)
    n_zero = zero.shape[1]
    n_rigid = int(np.sum(cosines > 1 - 1e-6))
    residual = zero - rigid @ (rigid.T @ zero)
    u = np.linalg.svd(residual, full_matrices=False)[0] if zero.size else zero
    n_internal = n_zero - n_rigid
    return ModeAnalysis(
        eigenvalues=w,
        eigenvectors=v,
        zero_tolerance=tol,
        n_zero=n_zero,
        n_rigid=n_rigid,
        n_internal=n_internal,
        internal_modes=u[:, :n_internal],
    )
