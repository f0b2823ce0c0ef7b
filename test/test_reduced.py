"""Rigid-module reduced algebra against explicit dense Jacobians."""

from __future__ import annotations

import numpy as np
import pytest
from blas_kernels import same_as_lapack
from scipy.linalg import lapack as scipy_lapack

from trussbot_core import compiled, reduced
from trussbot_core.reduced import ReducedAssembler, RigidFrame


def explicit_jacobian(frame: RigidFrame) -> np.ndarray:
    """J (3V, 6N) column by column from ``expand`` of unit module motions."""
    n = 6 * frame.n_modules
    return np.column_stack([frame.expand(np.eye(n)[k]).ravel() for k in range(n)])


def test_jacobian_is_the_rigid_motion_of_each_module() -> None:
    rng = np.random.default_rng(0)
    q = rng.normal(size=(12, 3))
    frame = RigidFrame(q)
    xi = rng.normal(size=18)
    x = xi.reshape(3, 6)
    expected = np.repeat(x[:, :3], 4, axis=0) + np.cross(np.repeat(x[:, 3:], 4, axis=0), frame.r)
    np.testing.assert_allclose(frame.expand(xi), expected, atol=1e-14)
    some = np.array([10, 0, 5, 5])
    np.testing.assert_allclose(frame.expand_at(xi, some), expected[some], atol=1e-14)
    jac = explicit_jacobian(frame)
    f = rng.normal(size=(12, 3))
    np.testing.assert_allclose(frame.reduce_forces(f), jac.T @ f.ravel(), atol=1e-13)
    verts, axes = np.array([1, 7, 7]), np.array([0, 1, 2])
    np.testing.assert_allclose(frame.rows(verts, axes), jac[3 * verts + axes].T, atol=1e-14)


@pytest.mark.parametrize("dense", [True, False])
def test_assembled_matrix_equals_jt_h_j(dense: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(reduced, "DENSE_MAX", 10**6 if dense else 0)
    rng = np.random.default_rng(1)
    n_mod = 5
    q = rng.normal(size=(4 * n_mod, 3))
    frame = RigidFrame(q)
    pairs = np.array([[2, 5], [7, 9], [3, 17], [12, 19]])
    blocks = rng.normal(size=(4, 3, 3))
    blocks = blocks @ blocks.transpose(0, 2, 1)
    diag = np.broadcast_to(3.0 * np.eye(3), (4 * n_mod, 3, 3)).copy()
    g = rng.normal(size=(2, 12))
    k = np.array([2.0, 0.5])
    mod_pairs = np.array([[0, 3], [1, 4]])
    # explicit vertex-space H, then JᵀHJ
    h = np.zeros((12 * n_mod, 12 * n_mod))
    for (a, b), blk in zip(pairs, blocks, strict=True):
        for (u, v), sgn in (((a, a), 1), ((b, b), 1), ((a, b), -1), ((b, a), -1)):
            h[3 * u : 3 * u + 3, 3 * v : 3 * v + 3] += sgn * blk
    h += np.kron(np.eye(4 * n_mod), 3.0 * np.eye(3))
    jac = explicit_jacobian(frame)
    expected = jac.T @ h @ jac
    for (i, j), gi, ki in zip(mod_pairs, g, k, strict=True):
        dofs = np.concatenate([6 * i + np.arange(6), 6 * j + np.arange(6)])
        expected[np.ix_(dofs, dofs)] += ki * np.outer(gi, gi)
    assembler = ReducedAssembler(pairs, n_mod)
    assert assembler.dense is dense
    fac = assembler.assemble(frame, blocks, diag, (mod_pairs, g, k))
    rhs = rng.normal(size=6 * n_mod)
    np.testing.assert_allclose(fac.solve(rhs), np.linalg.solve(expected, rhs), rtol=1e-9, atol=1e-12)


def test_reused_factorization_across_steps_matches_fresh_ones(monkeypatch: pytest.MonkeyPatch) -> None:
    """A 60-module chain in free space (sparse path): steps that reuse the previous LU as a
    CG preconditioner give the same trajectory as steps that factorize afresh."""
    from dataclasses import replace

    monkeypatch.setattr(reduced, "BANDED_RATIO", 10**6)  # a chain is banded otherwise

    from trussbot_core.config import scenario_from_dict
    from trussbot_core.integrator import Simulator
    from trussbot_core.reduced import StaleFactorization

    data = {"truss": {"builder": "chain", "modules": 60}, "tendons": [{"name": "t", "a": [1, 1], "b": [6, 2]}]}
    runs = []
    for reuse in (False, True):
        sc = scenario_from_dict(data, "<test>")
        sc.params = replace(sc.params, ground=False, gravity=0.0)
        sim = Simulator(sc)
        assert not sim._assembler.dense and not sim._assembler.banded
        sim._assembler.reuse = reuse
        sim.set_tendon_lengths({"t": 0.7 * sc.truss.tendons[0].length})
        for _ in range(8):
            sim.step()
        runs.append(sim.q)
        if reuse:
            stale = sim._assembler._stale
            assert isinstance(stale, StaleFactorization) and stale.age > 0 and stale.iterations > 0
    np.testing.assert_allclose(runs[1], runs[0], atol=1e-9)


def _ring_like_system(rng: np.random.Generator, n_mod: int = 31) -> tuple[RigidFrame, np.ndarray, int, np.ndarray, np.ndarray, np.ndarray]:
    """Modules joined in a ring (corner 2 of i to corner 1 of i+1, 3 of i to 0 of i+2) plus three
    tendons: one between neighbours (inside the band), two across the ring (far), as in the 31-ring. Returns
    (frame, pairs, joints, tendon blocks (3, 3, 3), vertex stiffness (V, 3), explicit H (3V, 3V))."""
    q = rng.normal(size=(4 * n_mod, 3))
    frame = RigidFrame(q)
    mods = np.arange(n_mod)
    joints = np.concatenate(
        [np.column_stack([4 * mods + 2, 4 * ((mods + 1) % n_mod) + 1]), np.column_stack([4 * mods + 3, 4 * ((mods + 2) % n_mod)])]
    )
    tendons = np.array([[4 * 1 + 1, 4 * 2 + 3], [4 * 0 + 1, 4 * 16 + 2], [4 * 3 + 0, 4 * 24 + 3]])
    pairs = np.concatenate([joints, tendons])
    blocks = rng.normal(size=(3, 3, 3))
    blocks = blocks @ blocks.transpose(0, 2, 1)
    k_joint = 140.0
    diag = rng.uniform(10.0, 50.0, size=(4 * n_mod, 3))
    h = np.zeros((12 * n_mod, 12 * n_mod))
    for (a, b), blk in zip(pairs, [k_joint * np.eye(3)] * len(joints) + list(blocks), strict=True):
        for (u, v), sgn in (((a, a), 1), ((b, b), 1), ((a, b), -1), ((b, a), -1)):
            h[3 * u : 3 * u + 3, 3 * v : 3 * v + 3] += sgn * blk
    h += np.diag(diag.ravel())
    return frame, pairs, len(joints), blocks, diag, h


def test_banded_assembly_with_far_couplings_equals_jt_h_j() -> None:
    """A ring's joints give a band (modules interleaved); tendons across it and collision terms
    go to the low-rank part: the factorization still solves JᵀHJ (+ rank-one terms) exactly."""
    rng = np.random.default_rng(2)
    frame, pairs, joints, blocks, diag, h = _ring_like_system(rng)
    assembler = ReducedAssembler(pairs, 31, joints=joints, k_joint=140.0)
    assert assembler.banded and assembler.kd == 6 * 4 + 5  # interleaved ring order: bandwidth 4 modules
    jac = explicit_jacobian(frame)
    expected = jac.T @ h @ jac
    g = rng.normal(size=(1, 12))
    mod_pairs = np.array([[2, 20]])
    dofs = np.concatenate([6 * 2 + np.arange(6), 6 * 20 + np.arange(6)])
    expected[np.ix_(dofs, dofs)] += 0.7 * np.outer(g[0], g[0])
    fac = assembler.assemble(frame, blocks, diag, (mod_pairs, g, np.array([0.7])))
    assert isinstance(fac, reduced.BandedCholesky) and fac.u.shape[1] == 2 * 3 + 1
    rhs = rng.normal(size=(186, 2))
    np.testing.assert_allclose(fac.solve(rhs), np.linalg.solve(expected, rhs), rtol=1e-9, atol=1e-12)
    # only some tendons taut: the others add nothing
    fac = assembler.assemble(frame, blocks[[2]], diag, which=np.array([2]))
    h_one = h.copy()
    for (a, b), blk in zip(pairs[joints:][:2], blocks[:2], strict=True):
        for (u, v), sgn in (((a, a), 1), ((b, b), 1), ((a, b), -1), ((b, a), -1)):
            h_one[3 * u : 3 * u + 3, 3 * v : 3 * v + 3] -= sgn * blk
    np.testing.assert_allclose(fac.solve(rhs), np.linalg.solve(jac.T @ h_one @ jac, rhs), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("banded", [True, False])
def test_a_shift_series_is_the_first_definite_of_jt_h_j_plus_sigma_jt_j(banded: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    """``assemble(shifts=…)`` factorizes JᵀHJ + σJᵀJ for the first σ that is positive definite:
    checked against the explicit matrices, with H made indefinite so that the first shifts fail."""
    if not banded:
        monkeypatch.setattr(reduced, "BANDED_RATIO", 10**6)
    rng = np.random.default_rng(4)
    frame, pairs, joints, blocks, diag, h = _ring_like_system(rng)
    assembler = ReducedAssembler(pairs, 31, joints=joints, k_joint=140.0)
    assert assembler.banded is banded
    jac = explicit_jacobian(frame)
    modules = np.zeros((31, 6, 6))
    modules[5, 3:, 3:] = -1e4 * np.eye(3)  # a negative rotational block: indefinite without a shift
    expected = jac.T @ h @ jac
    expected[33:36, 33:36] += -1e4 * np.eye(3)
    assert np.linalg.eigvalsh(expected).min() < 0.0
    shifts = (0.0, 1e-3, 1e4, 1e5)
    first = next(s for s in shifts if np.linalg.eigvalsh(expected + s * jac.T @ jac).min() > 0.0)
    assert shifts.index(first) == 2  # the series really skips its first two
    fac = assembler.assemble(frame, blocks, diag, module_blocks=modules, shifts=shifts)
    rhs = rng.normal(size=186)
    np.testing.assert_allclose(fac.solve(rhs), np.linalg.solve(expected + first * jac.T @ jac, rhs), rtol=1e-9, atol=1e-12)
    with pytest.raises(np.linalg.LinAlgError):
        assembler.assemble(frame, blocks, diag, module_blocks=modules, shifts=(0.0, 1e-3))


@pytest.mark.parametrize("path", ["banded", "dense", "sparse"])
def test_joint_gap_blocks_join_each_joints_spring(path: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """``joint_gap_blocks`` G_m (the bands' preload): a stiffness on each joint's gap p_a − p_b,
    so H gains [[G, −G], [−G, G]] on the joint's two vertices: the factorization solves that
    JᵀHJ on the band (either end of a joint first in the band order), the dense and the sparse
    paths alike."""
    if path != "banded":
        monkeypatch.setattr(reduced, "BANDED_RATIO", 10**6)
        monkeypatch.setattr(reduced, "DENSE_MAX", 10**6 if path == "dense" else 0)
    rng = np.random.default_rng(5)
    frame, pairs, joints, blocks, diag, h = _ring_like_system(rng)
    assembler = ReducedAssembler(pairs, 31, joints=joints, k_joint=140.0)
    assert assembler.banded is (path == "banded")
    if path == "banded":
        assert assembler._joint_swapped.any() and not assembler._joint_swapped.all()
    else:
        assert assembler.dense is (path == "dense")
    gaps = rng.normal(size=(joints, 3, 3))
    gaps = 30.0 * gaps @ gaps.transpose(0, 2, 1)  # symmetric, N/m
    for (a, b), blk in zip(pairs[:joints], gaps, strict=True):
        for (u, v), sgn in (((a, a), 1), ((b, b), 1), ((a, b), -1), ((b, a), -1)):
            h[3 * u : 3 * u + 3, 3 * v : 3 * v + 3] += sgn * blk
    jac = explicit_jacobian(frame)
    fac = assembler.assemble(frame, blocks, diag, joint_gap_blocks=gaps)
    rhs = rng.normal(size=186)
    np.testing.assert_allclose(fac.solve(rhs), np.linalg.solve(jac.T @ h @ jac, rhs), rtol=1e-9, atol=1e-12)


def _numpy_band(assembler: ReducedAssembler, frame: RigidFrame, blocks: np.ndarray, diag: np.ndarray, rank_one: tuple[np.ndarray, np.ndarray, np.ndarray],
                which: np.ndarray, modules: np.ndarray, gaps: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """The band, Uᵀ and C as ``ReducedAssembler._assemble_banded`` made them before its one
    compiled call: numpy selections and fills around the split and scatter kernels."""
    a = assembler
    is_far = a._far.take(which)
    far_at, near_at = is_far.nonzero()[0], (~is_far).nonzero()[0]
    pairs, grads, k = rank_one
    n_low = 3 * len(far_at) + len(k)
    ut, c = np.zeros((n_low, a.n)), np.zeros((n_low, n_low))
    full = reduced.diagonal_blocks(diag) if diag.ndim == 2 else diag.copy()
    far = which.take(far_at)
    compiled.split_far_pairs(full, a._block_pairs.take(far, axis=0), np.ascontiguousarray(blocks.take(far_at, axis=0)), frame.jac, a._pair_positions.take(far, axis=0), ut, c)
    own = np.array(modules, order="C")
    compiled.add_split_rank_one(own, pairs, grads, k)
    band = np.zeros(a._spare_slot + 1)
    near = which.take(near_at)
    compiled.scatter_reduced_blocks(
        band, frame.jac, full, a._joint_diag, own, a._lower_joint_ends, a.k_joint, a._no_joint_blocks, a._joint_swapped, gaps, False,
        a._block_pairs.take(near, axis=0), np.ascontiguousarray(blocks.take(near_at, axis=0)), a._band.fixed, a._band.pairs.take(near, axis=0), a._spare_slot,
    )  # fmt: skip
    single = 3 * len(far_at) + np.arange(len(k))
    ut[single[:, None], a._pair_dofs(pairs)] = np.concatenate([grads[:, :6], -grads[:, 6:]], axis=1)
    c[single, single] = -k
    return band, ut, c


@pytest.mark.parametrize("full_blocks", [False, True])
def test_the_compiled_band_assembly_is_the_numpy_one_to_the_bit(full_blocks: bool) -> None:
    """``compiled.assemble_band`` (the band, Uᵀ and C in one call) equals the numpy composition
    it replaced to the bit: far and near tendons, rank-one terms, module and gap blocks, vertex
    stiffness per axis or as full blocks; over the low-rank limit it makes nothing."""
    rng = np.random.default_rng(11)
    frame, pairs, joints, blocks, diag, _ = _ring_like_system(rng)
    assembler = ReducedAssembler(pairs, 31, joints=joints, k_joint=140.0)
    assert assembler.banded and assembler._far.tolist() == [False, True, True]
    vertex = reduced.diagonal_blocks(diag) + (0.1 * rng.normal(size=(len(diag), 3, 3)) if full_blocks else 0.0)
    modules, gaps = rng.normal(size=(31, 6, 6)), rng.normal(size=(joints, 3, 3))
    gaps = gaps + gaps.transpose(0, 2, 1)
    rank_one = (np.array([[2, 20], [7, 8]]), rng.normal(size=(2, 12)), np.array([0.7, 3.0]))
    which = np.array([0, 2])
    arguments = (frame.jac, np.zeros((0, 3)) if full_blocks else diag, vertex if full_blocks else np.zeros((0, 3, 3)), assembler._joint_diag, modules,
                 assembler._lower_joint_ends, 140.0, assembler._no_joint_blocks, assembler._joint_swapped, gaps, assembler._block_pairs, assembler._far,
                 which, np.ascontiguousarray(blocks[which]), assembler._pair_positions, *rank_one, assembler._dof_position, assembler._band.fixed,
                 assembler._band.pairs, assembler._spare_slot)  # fmt: skip
    fitted, band, ut, c = compiled.assemble_band(*arguments, 5)
    expected = _numpy_band(assembler, frame, blocks[which], vertex if full_blocks else diag, rank_one, which, modules, gaps)
    assert fitted and ut.shape == (5, 186)
    for ours, theirs in zip((band, ut, c), expected, strict=True):
        assert np.array_equal(ours, theirs)
    assert not compiled.assemble_band(*arguments, 4)[0]  # 3 rows for the far tendon and 2 rank-one terms: over a limit of 4


def _scipy_factors(band: np.ndarray, kd: int, ut: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The factorization the band's compiled call replaces, in scipy and numpy (what
    ``BandedCholesky`` computed before it): L by scipy's dpbtrf, V = L⁻¹U, VᵀV as numpy's product,
    the low-rank part's definiteness (``reduced._capacitance_definite``) and K by scipy's dgesv;
    None where any of them refuses."""
    n, r = ut.shape[1], ut.shape[0]
    factor, info = scipy_lapack.dpbtrf(band[: (kd + 1) * n].reshape(n, kd + 1).T, lower=1)  # the band's Fortran layout
    if info != 0:
        return None
    vt = np.array(ut, dtype=float, order="C")
    if not r:
        return factor, vt, np.zeros((0, 0))
    compiled.banded_forward(factor, vt)
    gram = vt @ vt.T
    capacitance = np.eye(r) + c @ gram
    if not reduced._capacitance_definite(capacitance, gram, c):
        return None
    _, _, k, info = scipy_lapack.dgesv(capacitance, c)
    return (factor, vt, np.ascontiguousarray(k)) if info == 0 else None


def test_the_compiled_factorization_is_scipys_to_the_bit(monkeypatch: pytest.MonkeyPatch) -> None:
    """``BandedCholesky`` (one compiled call: LAPACK's band Cholesky and scipy's own LAPACK
    routines, the shift added to the module diagonals inside it) gives the factors scipy's
    wrappers give on the shifted band to the bit (where scipy runs OpenBLAS's Haswell kernels;
    elsewhere to round-off: ``blas_kernels``), and refuses what they refuse: every
    factorization of a shift series with far tendons and a negative module block (shifts that
    fail and succeed), fewer low-rank columns, a low-rank part that makes the matrix
    indefinite, and one whose VᵀV is singular (decided by the eigenvalues, in numpy)."""
    rng = np.random.default_rng(6)
    frame, pairs, joints, blocks, diag, _ = _ring_like_system(rng)
    assembler = ReducedAssembler(pairs, 31, joints=joints, k_joint=140.0)
    calls: list[tuple[np.ndarray, np.ndarray, np.ndarray, float]] = []
    constructor = reduced.BandedCholesky.__init__

    def recording(self: reduced.BandedCholesky, band: np.ndarray, kd: int, dofs: np.ndarray, u: np.ndarray, c: np.ndarray, shift: float = 0.0,
                  shift_at: tuple[np.ndarray, np.ndarray] | None = None) -> None:  # fmt: skip
        calls.append((band.copy(), np.array(u.T), c.copy(), shift))
        constructor(self, band, kd, dofs, u, c, shift, shift_at)

    monkeypatch.setattr(reduced.BandedCholesky, "__init__", recording)
    modules = np.zeros((31, 6, 6))
    modules[5, 3:, 3:] = -1e4 * np.eye(3)
    assembler.assemble(frame, blocks, diag, module_blocks=modules, shifts=(0.0, 1e-3, 1e4, 1e5))
    assembler.assemble(frame, blocks, diag, shifts=(0.0,))
    monkeypatch.undo()
    assert len(calls) >= 4 and {call[3] for call in calls} >= {0.0, 1e4} and all(len(call[1]) == 6 for call in calls)
    kd, dofs, shift_at = assembler.kd, assembler._dofs, (assembler._band_diagonals, frame.module_gram())
    band, ut, c, _ = calls[-1]
    fewer = [(band, ut[:rows], np.ascontiguousarray(c[:rows, :rows]), shift) for rows in (1, 2, 4) for shift in (0.0, 1e4)]  # one collision term, ...
    cases = [*calls, *fewer, (band, ut, -10.0 * np.abs(c) - 1e6 * np.eye(len(c)), 0.0), (band, np.vstack([ut[:3], ut[:3]]), c, 0.0)]
    refused = []
    for band, ut, c, shift in cases:
        expected = _scipy_factors(assembler._shifted(band, frame, shift, assembler._band), kd, ut, c)
        try:
            made = reduced.BandedCholesky(band, kd, dofs, ut.T, c, shift, shift_at)
        except np.linalg.LinAlgError:
            assert expected is None
            refused.append(True)
            continue
        assert expected is not None and made.shift == shift
        for ours, theirs in zip((made._factor, made._vt, made._k), expected, strict=True):
            assert same_as_lapack(ours, theirs)
        refused.append(False)
    assert True in refused and False in refused
    kernel = [compiled.banded_cholesky(band, kd, ut, c, 0.0, shift_at[0], shift_at[1])[0] for band, ut, c, _ in cases[-2:]]
    assert kernel == [compiled.LOW_RANK_NOT_DEFINITE, compiled.GRAM_SINGULAR]


def test_banded_factorization_refuses_a_low_rank_part_that_makes_it_indefinite() -> None:
    """A = B + UCUᵀ with B definite (the band) but C negative enough is indefinite: the
    factorization says so (it used to factorize B and hand ascent directions to the line search)."""
    n, kd = 12, 2
    band = np.zeros((kd + 1) * n + 1)
    band[: (kd + 1) * n : kd + 1] = 2.0  # B = 2I: the diagonal, the band's first row (Fortran order)
    u = np.zeros((n, 1))
    u[[3, 8], 0] = 1.0  # |u|² = 2
    dofs = np.arange(n)
    with pytest.raises(np.linalg.LinAlgError, match="indefinite"):
        reduced.BandedCholesky(band, kd, dofs, u, np.array([[-1.5]]))  # 2 − 1.5·2 < 0
    fac = reduced.BandedCholesky(band, kd, dofs, u, np.array([[-0.5]]))  # 2 − 0.5·2 > 0
    a = 2.0 * np.eye(n) - 0.5 * (u @ u.T)
    rhs = np.arange(n, dtype=float)
    np.testing.assert_allclose(fac.solve(rhs), np.linalg.solve(a, rhs), rtol=1e-12)


@pytest.mark.parametrize("rank", [6, 4])
def test_capacitance_check_is_the_eigenvalue_test(rank: int) -> None:
    """The Cholesky decision on I + R C Rᵀ (G = RᵀR) is the sign of I + C G's eigenvalues, for a
    full-rank G and (by the fallback) a singular one, over symmetric C of both signs."""
    rng = np.random.default_rng(rank)
    decided = set()
    for _ in range(200):
        v = rng.normal(size=(30, rank)) @ rng.normal(size=(rank, 6))  # rank-deficient for rank < 6
        gram = v.T @ v
        m = rng.normal(size=(6, 6))
        c = 0.5 * (m + m.T) / np.linalg.norm(gram, 2) * rng.uniform(0.1, 20.0)
        capacitance = np.eye(6) + c @ gram
        expected = bool(np.linalg.eigvals(capacitance).real.min() > 0.0)
        assert reduced._capacitance_definite(capacitance, gram, c) == expected
        decided.add(expected)
    assert decided == {True, False}


def test_woodbury_is_the_low_rank_solve() -> None:
    rng = np.random.default_rng(5)
    m = rng.normal(size=(20, 20))
    a = m @ m.T + 20.0 * np.eye(20)
    u, c, rhs = rng.normal(size=(20, 3)), np.array([0.5, 2.0, 7.0]), rng.normal(size=20)
    fac = reduced.DenseCholesky(a)
    solved = reduced.woodbury(fac.solve(rhs), fac.solve(u), u, c)
    np.testing.assert_allclose(solved, np.linalg.solve(a + u @ np.diag(c) @ u.T, rhs), rtol=1e-10)


def test_rigid_frame_centres_arms_and_jacobian_blocks() -> None:
    """RigidFrame's products give the centroids (the corners' sum times ¼, same bits here; at
    worst round-off elsewhere), exact lever arms and the blocks [I, −[r]×] exactly."""
    rng = np.random.default_rng(11)
    q = rng.normal(size=(4 * 31, 3))
    frame = RigidFrame(q)
    mods = q.reshape(-1, 4, 3)
    np.testing.assert_allclose(frame.centre, mods.sum(axis=1) * 0.25, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(frame.r, (mods - frame.centre[:, None, :]).reshape(-1, 3))
    assert frame.jac.shape == (4 * 31, 3, 6)
    x, y, z = frame.r.T
    zero = np.zeros_like(x)
    skew = np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1), np.stack([-y, x, zero], -1)], 1)
    np.testing.assert_array_equal(frame.jac[:, :, :3], np.broadcast_to(np.eye(3), (4 * 31, 3, 3)))
    np.testing.assert_array_equal(frame.jac[:, :, 3:], -skew)
    np.testing.assert_array_equal(frame.jac.reshape(31, 12, 6), frame._module_jac)
    # the shift metric Σ_v J_vᵀJ_v per module: the product the shifts took each time, kept
    gram = frame.module_gram()
    np.testing.assert_array_equal(gram, np.swapaxes(frame._module_jac, 1, 2) @ frame._module_jac)
    assert frame.module_gram() is gram


@pytest.mark.parametrize("first", range(8))
def test_shift_bisection_finds_the_first_definite_shift_of_the_series(first: int) -> None:
    """``_first_definite`` returns the first shift that factorizes, as the plain scan in turn
    does, for increasing shifts where definiteness, once reached, stays (first = 7: none, the
    largest shift's error raised), with the first shift, then at most ⌈log2(6)⌉ = 3 others."""
    shifts = (0.0, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0)
    tried: list[float] = []

    def factorize(shift: float) -> float:
        tried.append(shift)
        if shifts.index(shift) < first:
            raise np.linalg.LinAlgError(f"shift {shift}")
        return shift

    if first == len(shifts):
        with pytest.raises(np.linalg.LinAlgError, match=r"shift 10\.0"):
            reduced._first_definite(shifts, factorize)
    else:
        assert reduced._first_definite(shifts, factorize) == shifts[first]
    assert tried[0] == 0.0 and len(tried) <= (1 if first == 0 else 4)
    tried.clear()
    decreasing = shifts[::-1]  # not increasing: tried in turn
    if first < len(shifts):
        assert reduced._first_definite(decreasing, factorize) == next(s for s in decreasing if shifts.index(s) >= first)
        assert tried == list(decreasing[: len(tried)])
