"""Rigidity and stiffness analysis: the paper's DoF claims (Sec. II-B, II-D) with the project's code."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from trussbot_core import analysis, geometry, springs, topology
from trussbot_core.params import ModelParams
from trussbot_core.topology import HARDWARE_SIDE

S = HARDWARE_SIDE
P = ModelParams()
EPS = float(np.finfo(float).eps)


def helix(n: int) -> tuple[topology.Truss, np.ndarray]:
    return topology.chain(n, S), geometry.helix_chain_vertices(n, S)


@pytest.fixture(scope="module")
def ring31() -> tuple[topology.Truss, np.ndarray]:
    return topology.ring(31, S), geometry.ring_vertices(31, S)


@pytest.fixture(scope="module")
def ring24() -> tuple[topology.Truss, np.ndarray]:
    return topology.ring(24, S), geometry.ring_vertices(24, S, allow_overlap=True)


@pytest.fixture(scope="module")
def two_dof() -> tuple[topology.Truss, np.ndarray]:
    truss = topology.two_chain(S)
    return truss, geometry.helix_chain_vertices(10, S)


def dense_rank_nullity(truss: topology.Truss, q: np.ndarray) -> int:
    """Reference: 12N − rank(R) from numpy's SVD of the dense R (eq. 1–2, unnormalised rows)."""
    r = analysis.rigidity_matrix(truss, analysis.welded(truss, q)).toarray()
    return int(r.shape[1] - np.linalg.matrix_rank(r))


def subspace_sin(u: np.ndarray, v: np.ndarray) -> float:
    """Largest sine of the principal angles between the column spans of u and v."""
    return float(np.max(np.sin(scipy.linalg.subspace_angles(u, v)))) if u.size else 0.0


# ---------------------------------------------------------------------------------------------
# R (eq. 1-2)


@pytest.mark.parametrize("n", [3, 8])
def test_rigidity_matrix_shape_and_rigid_motions(n: int) -> None:
    truss, q = helix(n)
    r = analysis.rigidity_matrix(truss, q)
    m = truss.n_connections
    assert r.shape == (6 * n + 3 * m, 12 * n)
    # edge rows are (p_a − p_b) / (p_b − p_a); connection rows I3 / −I3
    e = truss.edges()
    row0 = r.getrow(0).toarray().reshape(-1, 3)
    assert np.allclose(row0[e[0, 0]], q[e[0, 0]] - q[e[0, 1]])
    assert np.allclose(row0[e[0, 1]], q[e[0, 1]] - q[e[0, 0]])
    c = truss.connection_pairs()[0]
    conn = r[6 * n : 6 * n + 3].toarray().reshape(3, -1, 3)
    assert np.allclose(conn[:, c[0]], np.eye(3)) and np.allclose(conn[:, c[1]], -np.eye(3))
    # R q̇ = 0 for every rigid motion q̇ = v + ω × p
    rng = np.random.default_rng(0)
    for _ in range(3):
        v, w = rng.standard_normal(3), rng.standard_normal(3)
        qdot = v + np.cross(w, q)
        assert np.abs(r @ qdot.reshape(-1)).max() < 1e-13 * np.abs(qdot).max()
    basis = analysis.rigid_body_modes(q)
    assert basis.shape == (12 * n, 6)
    assert np.allclose(basis.T @ basis, np.eye(6), atol=1e-12)
    assert np.abs(r @ basis).max() < 1e-14


@pytest.mark.parametrize("n", range(4, 41))
def test_chain_nullity_is_9(n: int) -> None:
    """Paper Sec. II-B: a chain has 3 DoF (+6 rigid) regardless of the number of modules."""
    truss, q = helix(n)
    assert analysis.rigidity_nullity(truss, q) == 9


@pytest.mark.parametrize("n", [4, 5, 9, 16])
def test_chain_nullity_matches_dense_rank(n: int) -> None:
    truss, q = helix(n)
    assert dense_rank_nullity(truss, q) == analysis.rigidity_nullity(truss, q) == 9


def test_ring_nullity_is_6(ring31: tuple[topology.Truss, np.ndarray], ring24: tuple[topology.Truss, np.ndarray]) -> None:
    """Paper Sec. II-B: the ring is rigidly locked; only the 6 rigid-body motions remain."""
    for truss, q in (ring31, ring24):
        assert analysis.rigidity_nullity(truss, q) == 6
        assert dense_rank_nullity(truss, q) == 6


def test_two_dof_truss_nullity_is_12(two_dof: tuple[topology.Truss, np.ndarray]) -> None:
    """notes: two four-bar modes + two end hinges + two junction modes + 6 rigid."""
    truss, q = two_dof
    assert analysis.rigidity_nullity(truss, q) == 12
    assert dense_rank_nullity(truss, q) == 12


@pytest.mark.parametrize("n", [26, 40])
def test_sparse_nullity_path_equals_dense(monkeypatch: pytest.MonkeyPatch, n: int) -> None:
    """The augmented-matrix shift-invert path (rows + cols > DENSE_LIMIT) against the dense SVD."""
    truss, q = helix(n)
    sparse_basis = analysis.rigidity_null_space(truss, q)
    monkeypatch.setattr(analysis, "DENSE_LIMIT", 10**9)
    dense_basis = analysis.rigidity_null_space(truss, q)
    assert sparse_basis.shape == dense_basis.shape == (12 * n, 9)
    assert subspace_sin(sparse_basis, dense_basis) < 1e-8
    r = analysis.rigidity_matrix(truss, analysis.welded(truss, q))
    assert np.abs(r @ sparse_basis).max() < 1e-12


def test_sparse_nullity_path_ring_and_two_dof(
    monkeypatch: pytest.MonkeyPatch, ring24: tuple[topology.Truss, np.ndarray], two_dof: tuple[topology.Truss, np.ndarray]
) -> None:
    monkeypatch.setattr(analysis, "DENSE_LIMIT", 0)
    assert analysis.rigidity_nullity(*ring24) == 6  # 6 states of self-stress in H's null space too
    assert analysis.rigidity_nullity(*two_dof) == 12


# ---------------------------------------------------------------------------------------------
# K (eq. 3-5)


@pytest.mark.parametrize("builder", ["chain", "ring"])
def test_stiffness_matrix_is_atca_symmetric_psd(builder: str, ring24: tuple[topology.Truss, np.ndarray]) -> None:
    truss, q = helix(7) if builder == "chain" else ring24
    qw = analysis.welded(truss, q)
    k = analysis.stiffness_matrix(truss, qw, P.k_edge, P.k_joint)
    a = analysis.adjacency_matrix(truss, qw)
    assert a.shape == (6 * truss.n_modules + 3 * truss.n_connections, 12 * truss.n_modules)
    assert k.shape == (12 * truss.n_modules,) * 2
    c = analysis.spring_constants(truss, P.k_edge, P.k_joint)
    kd = k.toarray()
    assert np.allclose(kd, a.toarray().T @ np.diag(c) @ a.toarray(), rtol=0, atol=1e-9 * P.k_edge)
    assert np.abs(kd - kd.T).max() <= 4 * EPS * np.abs(kd).max()  # symmetric up to rounding of AᵀCA
    # the springs' Hessian without prestress is the same matrix, assembled independently
    hess = springs.spring_hessian(truss, qw, P.k_edge, P.k_joint, geometric=False).toarray()
    assert np.abs(hess - kd).max() < 1e-9 * P.k_edge
    w = np.linalg.eigvalsh(kd)
    assert w.min() > -analysis.zero_mode_tolerance(k)
    # unit edge rows, I3 / −I3 connection rows
    rows = a.toarray()
    assert np.allclose(np.linalg.norm(rows[: 6 * truss.n_modules].reshape(6 * truss.n_modules, -1, 3), axis=2).max(axis=1), 1.0)


def test_zero_tolerance_definition() -> None:
    truss, q = helix(10)
    k = analysis.stiffness_matrix(truss, q, P.k_edge, P.k_joint)
    norm = np.abs(k.toarray()).sum(axis=1).max()
    assert analysis.zero_mode_tolerance(k) == pytest.approx(analysis.ZERO_MODE_EPS_FACTOR * EPS * norm)
    # ‖K‖_∞ bounds ‖K‖_2: the tolerance is at least 10 ε times the largest eigenvalue
    assert analysis.zero_mode_tolerance(k) >= analysis.ZERO_MODE_EPS_FACTOR * EPS * np.linalg.eigvalsh(k.toarray()).max()


@pytest.mark.parametrize("n", range(4, 41))
def test_chain_has_9_zero_modes_with_a_clear_gap(n: int) -> None:
    """Paper Sec. II-D: nine zero eigenvalues (6 rigid, 2 end rotations, 1 four-bar), then a gap."""
    truss, q = helix(n)
    modes = analysis.stiffness_modes(truss, q, P.k_edge, P.k_joint)
    w, tol = modes.eigenvalues, modes.zero_tolerance
    assert np.all(np.diff(w) >= 0)
    assert modes.n_zero == 9
    assert np.all(np.abs(w[:9]) < tol)
    assert w[9] >= 1e4 * tol, f"gap: 10th eigenvalue {w[9]:.3g} N/m vs tolerance {tol:.3g} N/m"
    assert (modes.n_rigid, modes.n_internal) == (6, 3)


@pytest.mark.parametrize("n", [4, 12, 40])
def test_zero_modes_split_into_rigid_and_internal(n: int) -> None:
    truss, q = helix(n)
    modes = analysis.stiffness_modes(truss, q, P.k_edge, P.k_joint)
    rigid = analysis.rigid_body_modes(q)
    zero = modes.eigenvectors[:, :9]
    # the zero space contains all rigid motions, and the internal modes complete it (to the
    # Davis–Kahan accuracy ε‖K‖ / λ₁₀ of a backward-stable dense eigensolver)
    kmat = analysis.stiffness_matrix(truss, q, P.k_edge, P.k_joint)
    bound = 10 * EPS * np.abs(kmat).sum(axis=1).max() / modes.eigenvalues[9]
    assert subspace_sin(rigid, zero) < bound
    internal = modes.internal_modes
    assert internal.shape == (12 * n, 3)
    assert np.abs(rigid.T @ internal).max() < 1e-10
    assert np.allclose(internal.T @ internal, np.eye(3), atol=1e-10)
    assert subspace_sin(np.hstack([rigid, internal]), zero) < bound
    # the internal modes are mechanisms: their strain energy is below the zero tolerance, and
    # they change edges and joints (R q̇) far less than the softest non-zero mode does
    rayleigh = np.einsum("ij,ij->j", internal, kmat @ internal)
    assert np.all(rayleigh < modes.zero_tolerance)
    r = analysis.rigidity_matrix(truss, q)
    softest = modes.eigenvectors[:, 9]
    assert np.linalg.norm(r @ internal, axis=0).max() < 1e-3 * np.linalg.norm(r @ softest)


def test_ring_and_two_dof_zero_modes(ring31: tuple[topology.Truss, np.ndarray], two_dof: tuple[topology.Truss, np.ndarray]) -> None:
    truss, q = ring31
    modes = analysis.stiffness_modes(truss, q, P.k_edge, P.k_joint)
    assert (modes.n_zero, modes.n_rigid, modes.n_internal) == (6, 6, 0)
    assert modes.eigenvalues[6] >= 1e4 * modes.zero_tolerance
    truss, q = two_dof
    modes = analysis.stiffness_modes(truss, q, P.k_edge, P.k_joint, k=16)
    assert (modes.n_zero, modes.n_rigid, modes.n_internal) == (12, 6, 6)
    assert modes.eigenvalues[12] >= 1e4 * modes.zero_tolerance


def _dense_reference(truss: topology.Truss, q: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, float]:
    kd = analysis.stiffness_matrix(truss, analysis.welded(truss, q), P.k_edge, P.k_joint).toarray()
    w, v = np.linalg.eigh(kd)
    return w[: k + 1], v[:, : k + 1], float(np.abs(kd).sum(axis=1).max())


def _assert_matches_dense(w: np.ndarray, v: np.ndarray, wd: np.ndarray, vd: np.ndarray, norm: float, tol: float) -> None:
    """Eigenvalues within the dense solver's accuracy (ε‖K‖ per eigenvalue, backward stable), and
    eigenvectors / invariant subspaces within the Davis–Kahan bound ε‖K‖ / gap."""
    k = len(w)
    assert np.abs(w - wd[:k]).max() < 10 * EPS * norm
    zero = wd[:k] < tol
    nz = int(zero.sum())
    gap = wd[nz] - wd[nz - 1] if nz else np.inf
    if nz:
        assert subspace_sin(v[:, :nz], vd[:, :nz]) < 10 * EPS * norm / gap
    for j in range(nz, k):
        sep = min(wd[j] - wd[j - 1], wd[j + 1] - wd[j]) if j + 1 < len(wd) else wd[j] - wd[j - 1]
        assert subspace_sin(v[:, [j]], vd[:, [j]]) < 10 * EPS * norm / sep


@pytest.mark.parametrize("n", [6, 12, 30])
def test_sparse_eigenpairs_equal_dense(monkeypatch: pytest.MonkeyPatch, n: int) -> None:
    truss, q = helix(n)
    wd, vd, norm = _dense_reference(truss, q, 12)
    monkeypatch.setattr(analysis, "DENSE_LIMIT", 0)
    modes = analysis.stiffness_modes(truss, q, P.k_edge, P.k_joint)
    assert modes.n_zero == 9 and (modes.n_rigid, modes.n_internal) == (6, 3)
    _assert_matches_dense(modes.eigenvalues, modes.eigenvectors, wd, vd, norm, modes.zero_tolerance)


def test_sparse_eigenpairs_equal_dense_ring_and_two_dof(
    monkeypatch: pytest.MonkeyPatch, ring24: tuple[topology.Truss, np.ndarray], two_dof: tuple[topology.Truss, np.ndarray]
) -> None:
    refs = {name: _dense_reference(*case, 14) for name, case in (("ring", ring24), ("two", two_dof))}
    monkeypatch.setattr(analysis, "DENSE_LIMIT", 0)
    for name, case in (("ring", ring24), ("two", two_dof)):
        wd, vd, norm = refs[name]
        modes = analysis.stiffness_modes(*case, P.k_edge, P.k_joint, k=14)
        assert modes.n_zero == (6 if name == "ring" else 12)
        _assert_matches_dense(modes.eigenvalues, modes.eigenvectors, wd, vd, norm, modes.zero_tolerance)


@pytest.mark.parametrize("n", [10, 25])
def test_deflated_shift_invert_primitive(n: int) -> None:
    """``_shift_invert_eigsh`` with the null space deflated returns the softest modes of K."""
    truss, q = helix(n)
    kmat = analysis.stiffness_matrix(truss, q, P.k_edge, P.k_joint)
    wd, vd, norm = _dense_reference(truss, q, 12)
    z = analysis.rigidity_null_space(truss, q)
    w, v = analysis._shift_invert_eigsh(kmat, 3, sigma=-1e-12, deflate=z)
    assert np.abs(z.T @ v).max() < 1e-10
    assert np.allclose(w, wd[9:12], rtol=1e-6, atol=10 * EPS * norm)
    for j in range(3):
        assert subspace_sin(v[:, [j]], vd[:, [9 + j]]) < 1e-6


def test_softest_bending_mode_falls_like_n_to_the_minus_4(monkeypatch: pytest.MonkeyPatch) -> None:
    """The documented limitation of K's zero count: λ₁₀ ∝ N⁻⁴ for long chains."""
    monkeypatch.setattr(analysis, "DENSE_LIMIT", 0)
    lam = {}
    for n in (100, 200):
        truss, q = helix(n)
        lam[n] = analysis.stiffness_modes(truss, q, P.k_edge, P.k_joint, k=10).eigenvalues[9]
    assert lam[100] / lam[200] == pytest.approx(16.0, rel=0.05)
    # extrapolated, it crosses the zero tolerance (~1.4e-9 N/m) at about 600 modules
    truss, q = helix(100)
    tol = analysis.zero_mode_tolerance(analysis.stiffness_matrix(truss, q, P.k_edge, P.k_joint))
    crossing = 100 * (lam[100] / tol) ** 0.25
    assert 400 < crossing < 900
