"""Rigidity and stiffness analysis (paper eq. 1–6), sparse.

Rows of R and A: first the 6N module edges (one row each), then 3 rows per connection (one per
axis, eq. 2 and 5). Columns: the 12N coordinates of ``q.reshape(-1)`` (vertex-major, x y z).

Two zero counts (docs/analysis.md):

- **Rigidity nullity** dim null(R), read from the singular values of A (augmented matrix, no
  squaring): exact zeros ~1e-19, the softest bending singular value of a chain ~5e-8 at 4,000
  modules. This is the robust DoF count at every size.
- **Zero modes of K**: eigenvalues below :func:`zero_mode_tolerance` = 10 ε ‖K‖_∞ (≈ 1.4e-9 N/m
  with the paper's stiffnesses). A chain's softest bending eigenvalue falls like N⁻⁴
  (2.1e-6 N/m at 100 modules, 2.0e-10 at 1,000), so it drops below that tolerance near
  600 modules and K then reports more than 9 zero modes: the eigenvalues themselves stay
  accurate (Rayleigh–Ritz on C^½A, ~1e-20 N/m), but no matrix-level tolerance on K can call a
  7.9e-13 N/m mode (4,000 modules) non-zero, because rounding K's entries moves its
  eigenvalues by ~ε‖K‖ ≈ 1.4e-10 N/m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .topology import Truss

#: Eigenvalues of K below ``ZERO_MODE_EPS_FACTOR · ε · ‖K‖_∞`` count as zero modes.
ZERO_MODE_EPS_FACTOR = 10.0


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


def _factor(mat: sp.spmatrix, sigma: float) -> spla.SuperLU:
    """Sparse LU of ``mat − σI``."""
    return spla.splu((mat - sigma * sp.identity(mat.shape[0], format="csc")).tocsc())


def _shift_invert_eigsh(
    mat: sp.spmatrix,
    k: int,
    sigma: float,
    deflate: np.ndarray | None = None,
    lu: spla.SuperLU | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """k eigenpairs of symmetric ``mat`` nearest ``sigma`` (sorted ascending), via splu + eigsh.

    With ``deflate`` (n, d), orthonormal columns spanning an invariant subspace of ``mat`` (e.g.
    its null space), the operator is P (mat − σI)⁻¹ P with P = I − ZZᵀ: that subspace is left out
    of the search, so a large (near-)zero cluster cannot crowd out the wanted eigenvalues.
    ``lu``: a factorization of ``mat − σI`` to reuse.
    """
    n = mat.shape[0]
    if lu is None:
        lu = _factor(mat, sigma)
    v0 = np.random.default_rng(0).standard_normal(n)
    if deflate is None:
        matvec = lu.solve
    else:
        z = np.asarray(deflate, dtype=float)

        def project(x: np.ndarray) -> np.ndarray:
            return np.asarray(x - z @ (z.T @ x))

        def matvec(x: np.ndarray) -> np.ndarray:
            return project(lu.solve(project(np.asarray(x, dtype=float).reshape(-1))))

        v0 = project(v0)
    op = spla.LinearOperator((n, n), matvec=matvec, dtype=float)
    ncv = min(n - 1, max(2 * k + 1, 40))
    mu, vec = spla.eigsh(op, k=k, which="LM", tol=1e-13, ncv=ncv, v0=v0)
    w = sigma + 1.0 / mu
    order = np.argsort(w)
    return w[order], vec[:, order]


#: Systems up to this size are solved densely (exact reference, and faster than ARPACK).
DENSE_LIMIT = 600

#: Extra eigenpairs computed beyond the requested ones and dropped after Rayleigh–Ritz: they keep
#: the wanted upper end of the spectrum converged.
GUARD_MODES = 4
#: Inverse-iteration steps on K applied to the null basis before deflating with it.
POLISH_STEPS = 2


def _null_space(a: sp.csr_matrix, sv_tol: float, max_modes: int) -> np.ndarray:
    """Orthonormal basis (cols, d) of the right null space of ``a`` (singular values ≤ ``sv_tol``)."""
    rows, cols = a.shape
    if rows + cols <= DENSE_LIMIT:
        _, sv, vt = np.linalg.svd(a.toarray(), full_matrices=True)
        rank = int(np.sum(sv > sv_tol))
        return np.ascontiguousarray(vt[rank:].T)
    h = sp.bmat([[None, a], [a.T, None]]).tocsc()
    n = rows + cols
    k = min(24, n - 2)
    while True:
        # The shift sits far below sv_tol, so the k eigenvalues nearest to it are the exact zeros
        # first and only then the smallest singular values; a shift near the soft bending
        # singular values of a long chain (~1e-6 at 1,000 modules) would return those instead.
        w, x = _shift_invert_eigsh(h, k, sigma=0.1 * sv_tol)
        zero = np.abs(w) < sv_tol
        if int(zero.sum()) < k or k >= n - 2:
            break
        if k >= max_modes:
            raise RuntimeError(f"null space larger than max_modes={max_modes}")
        k = min(2 * k, n - 2)
    # The zero eigenvectors of H are [u; v] with Aᵀu = 0 and Av = 0 (a direct sum), so their v-parts
    # span null(A): singular values 1 on null(A), 0 on the null(Aᵀ) (self-stress) part.
    u, s, _ = np.linalg.svd(x[rows:, zero], full_matrices=False)
    return np.ascontiguousarray(u[:, s > 0.5])


def rigidity_null_space(truss: Truss, q: np.ndarray, sv_tol: float = 1e-9, max_modes: int = 512) -> np.ndarray:
    """Orthonormal basis (12N, d) of null(R) at the welded geometry: the infinitesimal rigid motions.

    R's edge rows are normalised (A; the null space is unchanged), so singular values are
    scale-free. The null space is read from the augmented matrix H = [[0, A], [Aᵀ, 0]], whose
    eigenvalues are ±σ_i(A) plus |rows − cols| extra zeros: unlike AᵀA it does not square the
    small singular values, so exact zeros (~1e-19) stay far apart from the soft bending modes of
    long chains (σ ≈ 7.7e-7 at 1,000 modules, 4.8e-8 at 4,000; they fall like N⁻², and reach
    ``sv_tol`` only near 3e4 modules). Dense SVD for small systems.
    """
    return _null_space(adjacency_matrix(truss, welded(truss, q)), sv_tol, max_modes)


def rigidity_nullity(truss: Truss, q: np.ndarray, sv_tol: float = 1e-9, max_modes: int = 512) -> int:
    """dim null(R) at the welded geometry (the paper's DoF count); see :func:`rigidity_null_space`."""
    return int(rigidity_null_space(truss, q, sv_tol, max_modes).shape[1])


def zero_mode_tolerance(stiff: sp.spmatrix) -> float:
    """Threshold (N/m) below which an eigenvalue of K counts as zero: 10 ε ‖K‖_∞.

    ‖K‖_∞ (largest absolute row sum, ≥ ‖K‖₂) is ≈ 6.2 k_edge for the standard truss, so with the
    paper's stiffnesses the tolerance is ≈ 1.4e-9 N/m. It is the matrix-level resolution of K:
    rounding K's entries perturbs its eigenvalues by up to ~ε‖K‖, so a backward-stable eigensolver
    working on K (numpy's ``eigh`` gives ~1e-10 N/m for the exact zeros) cannot tell smaller
    eigenvalues from zero. Chains of 4..40 modules have exactly 9 eigenvalues below it and their
    10th eigenvalue ≥ 8.4e-5 N/m, > 1e4 × the tolerance. Limitation: a chain's softest bending
    eigenvalue falls like N⁻⁴ (≈ 2.1e-6 N/m · (100/N)⁴), so from ≈ 600 modules on it is below the
    tolerance and the zero count of K exceeds the rigidity nullity; use :func:`rigidity_nullity`
    as the DoF count (docs/analysis.md).
    """
    norm = float(abs(stiff).sum(axis=1).max()) if stiff.shape[0] else 0.0
    return ZERO_MODE_EPS_FACTOR * float(np.finfo(float).eps) * norm


def _rayleigh_ritz(a: sp.spmatrix, c_sqrt: np.ndarray, basis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenpairs of K = AᵀCA within span(``basis``), ascending, in square-root form.

    The eigenvalues are the squared singular values of C^½ A Q (Q an orthonormal basis of the
    span): no cancellation, so the exact zeros come out ~1e-20 N/m and soft modes keep their
    relative accuracy far below ε‖K‖. Ritz values never undershoot the true eigenvalues.
    """
    qb, _ = np.linalg.qr(basis)
    b = c_sqrt[:, None] * np.asarray(a @ qb)
    _, sv, vt = np.linalg.svd(b, full_matrices=False)
    order = np.argsort(sv)
    return np.asarray(sv[order] ** 2), np.asarray(qb @ vt[order].T)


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
    truss: Truss,
    q: np.ndarray,
    k_edge: float,
    k_joint: float,
    k: int = 12,
    zero_tol: float | None = None,
    null_basis: np.ndarray | None = None,
) -> ModeAnalysis:
    """The ``k`` lowest eigenpairs of K at the welded geometry, split into zero and soft modes.

    Systems with 12N ≤ ``DENSE_LIMIT``: dense ``eigh``. Larger ones: the null space of R
    (``null_basis`` if given, else :func:`rigidity_null_space`), which is K's null space, polished
    by two inverse-iteration steps on K, plus shift-invert on its complement with a shift
    (ε‖K‖/100) far below the softest modes; without the
    deflation the zero cluster either stalls ARPACK (shift below the soft modes) or makes
    convergence crawl (shift above them: > 6 min at 4,000 modules). Both paths end with a
    Rayleigh–Ritz step in square-root form (:func:`_rayleigh_ritz`). ``zero_tol`` (N/m)
    defaults to :func:`zero_mode_tolerance`; see there for its N⁻⁴ limitation on long chains.
    """
    qw = welded(truss, q)
    a = adjacency_matrix(truss, qw)
    c = spring_constants(truss, k_edge, k_joint)
    stiff = (a.T @ sp.diags(c) @ a).tocsr()
    tol = zero_mode_tolerance(stiff) if zero_tol is None else float(zero_tol)
    n = stiff.shape[0]
    k = min(k, n)
    if n <= DENSE_LIMIT:
        _, vecs = np.linalg.eigh(stiff.toarray())
        basis = vecs[:, :k]
    else:
        z = rigidity_null_space(truss, q) if null_basis is None else np.asarray(null_basis, dtype=float)
        extra = min(max(k - z.shape[1], 0) + GUARD_MODES, n - z.shape[1] - 2)
        eps = float(np.finfo(float).eps)
        norm = float(abs(stiff).sum(axis=1).max())
        scale = eps * norm
        shift = 1e-2 * scale
        while True:
            try:
                lu = _factor(stiff, -shift)
                break
            except RuntimeError:  # numerically singular factor: move the shift up
                if shift >= 1e3 * scale:
                    raise
                shift *= 1e2
        # Polish the null basis by inverse iteration on K + √ε‖K‖ I: from the augmented matrix it
        # carries stiff components of ~1e-10 (ring: residuals |Kz| ~ 1e-5 N/m), and any part of the
        # null space missing from span(Z) is amplified ~1/shift by the deflated operator. The
        # moderate polishing shift damps stiff components (λ ≳ 1 N/m) by ≥ 1e2 per step but treats
        # null and soft bending directions alike, so it cannot mix them.
        if z.shape[1]:
            polish = _factor(stiff, -np.sqrt(eps) * norm)
            for _ in range(POLISH_STEPS):
                z = np.linalg.qr(polish.solve(z))[0]
        _, soft = _shift_invert_eigsh(stiff, extra, -shift, deflate=z, lu=lu)
        basis = np.hstack([z, soft])
    w, v = _rayleigh_ritz(a, np.sqrt(c), basis)
    w, v = w[:k], v[:, :k]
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
