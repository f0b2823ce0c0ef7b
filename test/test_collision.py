"""Tests of trussbot_core.collision: geometry backends, barrier, broad phase, forces, dynamics."""

from __future__ import annotations

import copy
import dataclasses
import pickle
from collections.abc import Callable
from typing import Any, cast

import numpy as np
import pytest
from collision_backends import HAVE_FCL, narrow
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from trussbot_core.barrier import DEFAULT_BETA_MAX, barrier
from trussbot_core.collision import (
    SelfCollision,
    barycentric_weights,
    brute_force_pairs,
    closest_vertex_sets,
    regular_barycentric_weights,
    segment_closest_points,
    separation_lower_bounds,
    tetra_distance_reference,
)
from trussbot_core.reduced import RigidFrame

S = 0.0575  # module side, m
D_MIN, D_MAX = 0.0, 2.0e-3
BACKENDS = [
    "coal",
    pytest.param("fcl", marks=pytest.mark.skipif(not HAVE_FCL, reason="python-fcl missing")),
]

# regular tetrahedron centred at the origin; opposite edges (0,1) and (2,3) are perpendicular and
# lie in the planes x = ±S/√8; face (0,1,2) has outward normal N012 = -corner 3 / |corner 3|
T0 = S / np.sqrt(8.0) * np.array([[1.0, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]])
N012 = -T0[3] / np.linalg.norm(T0[3])
R_CIRC = S * np.sqrt(6.0) / 4.0
R_IN = S / np.sqrt(24.0)


Maker = Callable[[float], tuple[np.ndarray, np.ndarray]]


def rot(seed: int) -> np.ndarray:
    return np.asarray(Rotation.random(random_state=seed).as_matrix())


def edge_edge(gap: float) -> tuple[np.ndarray, np.ndarray]:
    """A = T0; B = T0 shifted along x: edge (0,1) of A crosses edge (2,3) of B at distance gap."""
    return T0.copy(), T0 + np.array([2 * S / np.sqrt(8.0) + gap, 0.0, 0.0])


def vertex_face(gap: float) -> tuple[np.ndarray, np.ndarray]:
    """Corner 3 of B sits at distance gap above the centre of face (0,1,2) of A."""
    return T0.copy(), T0 + (R_IN + gap + R_CIRC) * N012


def face_face(gap: float, slide: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """B = -T0 (point reflection) with its face (0,1,2) parallel to A's face (0,1,2) at gap."""
    side = np.cross(N012, T0[0] - T0[1])
    side /= np.linalg.norm(side)
    return T0.copy(), -T0 + (2 * R_IN + gap) * N012 + slide * S * side


def random_pairs(k: int, seed: int, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    a = np.stack([T0 @ rot(seed * 10_000 + n).T for n in range(k)])
    off = rng.normal(size=(k, 3))
    off *= rng.uniform(lo, hi, (k, 1)) / np.linalg.norm(off, axis=1, keepdims=True)
    b = np.stack([T0 @ rot(seed * 10_000 + k + n).T for n in range(k)]) + off[:, None]
    return a, b


def run_backend(
    name: str, a: np.ndarray, b: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distances and closest points of pairs (a[k], b[k]) through a SelfCollision backend."""
    k = a.shape[0]
    sc = SelfCollision(2 * k, np.zeros((0, 2)), D_MIN, D_MAX, 1.0, backend=narrow(name))
    q = np.concatenate([a, b]).reshape(-1, 3)
    pairs = np.stack([np.arange(k), np.arange(k, 2 * k)], axis=1)
    return sc.narrow_phase(q, pairs)


def qp_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Independent check: min ‖Aᵀλ − Bᵀμ‖ over the two simplices (SLSQP)."""

    def obj(x: np.ndarray) -> float:
        diff = x[:4] @ a - x[4:] @ b
        return float(diff @ diff)

    cons = [
        {"type": "eq", "fun": lambda x: x[:4].sum() - 1.0},
        {"type": "eq", "fun": lambda x: x[4:].sum() - 1.0},
    ]
    res = minimize(
        obj,
        np.full(8, 0.25),
        bounds=[(0.0, 1.0)] * 8,
        constraints=cons,
        method="SLSQP",
        options={"ftol": 1e-16, "maxiter": 500},
    )
    return float(np.sqrt(max(res.fun, 0.0)))


# ---------------------------------------------------------------------------------------------
# exact reference


def test_segment_closest_points_cases() -> None:
    o = np.zeros(3)
    x = np.array([1.0, 0, 0])
    # crossing at distance 1
    c1, c2, d = segment_closest_points(o, x, np.array([0.5, -1, 1]), np.array([0.5, 1, 1]))
    assert d == pytest.approx(1.0)
    np.testing.assert_allclose(c1, [0.5, 0, 0], atol=1e-15)
    np.testing.assert_allclose(c2, [0.5, 0, 1], atol=1e-15)
    # parallel, overlapping: distance between the lines
    _, _, d = segment_closest_points(o, x, np.array([0.2, 2, 0]), np.array([3.0, 2, 0]))
    assert d == pytest.approx(2.0)
    # collinear, disjoint: endpoint to endpoint
    _, _, d = segment_closest_points(o, x, np.array([3.0, 0, 0]), np.array([5.0, 0, 0]))
    assert d == pytest.approx(2.0)


def test_reference_matches_independent_qp() -> None:
    a, b = random_pairs(20, seed=3, lo=0.06, hi=0.09)
    d, pa, pb = tetra_distance_reference(a, b)
    assert np.all(d > 0)
    np.testing.assert_allclose(np.linalg.norm(pa - pb, axis=1), d, atol=1e-12)
    for k in range(a.shape[0]):
        assert d[k] == pytest.approx(qp_distance(a[k], b[k]), abs=1e-6)
        # closest points lie in their tetrahedra
        for tet, p in ((a[k], pa[k]), (b[k], pb[k])):
            assert barycentric_weights(tet[None], p[None]).min() > -1e-9


@pytest.mark.parametrize(
    ("make", "gap"),
    [
        (edge_edge, 3e-3),
        (edge_edge, 1e-5),
        (vertex_face, 3e-3),
        (vertex_face, 1e-5),
        (face_face, 3e-3),
    ],
)
def test_reference_constructed_cases(make: Maker, gap: float) -> None:
    a, b = make(gap)
    d, _, _ = tetra_distance_reference(a[None], b[None])
    assert d[0] == pytest.approx(gap, abs=1e-14)


def test_reference_overlap_is_minus_penetration_depth() -> None:
    for make in (edge_edge, vertex_face, face_face):
        a, b = make(-1e-3)
        d, _, _ = tetra_distance_reference(a[None], b[None])
        assert d[0] == pytest.approx(-1e-3, abs=1e-12)


# ---------------------------------------------------------------------------------------------
# coal and fcl against the reference


@pytest.mark.parametrize("backend", BACKENDS)
def test_backend_random_pairs_match_reference(backend: str) -> None:
    a, b = random_pairs(400, seed=1, lo=0.02, hi=0.09)  # separated and overlapping
    dr, par, pbr = tetra_distance_reference(a, b)
    d, pa, pb = run_backend(backend, a, b)
    sep = dr > 0
    assert 50 < sep.sum() < 390  # both kinds present
    np.testing.assert_allclose(d, dr, atol=1e-9)  # signed: penetration depth too
    np.testing.assert_allclose(pa[sep], par[sep], atol=1e-8)
    np.testing.assert_allclose(pb[sep], pbr[sep], atol=1e-8)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("gap", [2e-3, 1e-6, 0.0])
def test_backend_edge_edge(backend: str, gap: float) -> None:
    a, b = edge_edge(gap)
    d, pa, pb = run_backend(backend, a[None], b[None])
    assert d[0] == pytest.approx(gap, abs=1e-9)
    x = S / np.sqrt(8.0)
    np.testing.assert_allclose(pa[0], [x, 0, 0], atol=1e-8)
    np.testing.assert_allclose(pb[0], [x + gap, 0, 0], atol=1e-8)
    np.testing.assert_array_equal(closest_vertex_sets(a[None], pa), [[True, True, False, False]])
    np.testing.assert_array_equal(closest_vertex_sets(b[None], pb), [[False, False, True, True]])


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("gap", [2e-3, 1e-6, 0.0])
def test_backend_vertex_face(backend: str, gap: float) -> None:
    a, b = vertex_face(gap)
    d, pa, pb = run_backend(backend, a[None], b[None])
    assert d[0] == pytest.approx(gap, abs=1e-9)
    np.testing.assert_allclose(pa[0], R_IN * N012, atol=1e-8)
    np.testing.assert_allclose(pb[0], b[3], atol=1e-8)
    np.testing.assert_array_equal(closest_vertex_sets(a[None], pa), [[True, True, True, False]])
    np.testing.assert_array_equal(closest_vertex_sets(b[None], pb), [[False, False, False, True]])


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("slide", [0.0, 0.2])
def test_backend_face_face(backend: str, slide: float) -> None:
    gap = 1.5e-3
    a, b = face_face(gap, slide)
    dr, _, _ = tetra_distance_reference(a[None], b[None])
    d, pa, pb = run_backend(backend, a[None], b[None])
    assert d[0] == pytest.approx(gap, abs=1e-9) and dr[0] == pytest.approx(gap, abs=1e-12)
    # closest points are not unique: they lie on the two facing planes, straight across
    assert pa[0] @ N012 == pytest.approx(R_IN, abs=1e-9)
    assert pb[0] @ N012 == pytest.approx(R_IN + gap, abs=1e-9)
    np.testing.assert_allclose(pb[0] - pa[0], gap * N012, atol=1e-9)


@pytest.mark.parametrize("backend", BACKENDS)
def test_backend_overlap_signed(backend: str) -> None:
    for make in (edge_edge, vertex_face):
        a, b = make(-5e-4)
        d, _, _ = run_backend(backend, a[None], b[None])
        assert d[0] == pytest.approx(-5e-4, abs=1e-9)


# ---------------------------------------------------------------------------------------------
# forces


def two_module_q(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.concatenate([a, b])


@pytest.mark.parametrize("backend", [*BACKENDS, "numpy"])
@pytest.mark.parametrize("direction", ["centroid", "witness"])
def test_pair_forces_equal_and_opposite(backend: str, direction: str) -> None:
    for make in (edge_edge, vertex_face, face_face):
        a, b = make(0.7e-3)
        sc = SelfCollision(
            2, np.zeros((0, 2)), D_MIN, D_MAX, 1.0, backend=narrow(backend), direction=direction
        )
        f = sc.forces(two_module_q(a, b))
        fa, fb = f[:4].sum(axis=0), f[4:].sum(axis=0)
        np.testing.assert_allclose(fa, -fb, atol=1e-12)
        mag = float(barrier(0.7e-3, D_MIN, D_MAX))
        assert np.linalg.norm(fa) == pytest.approx(mag, rel=1e-9)
        # repulsive: A is pushed away from B
        assert fa @ (b.mean(0) - a.mean(0)) < 0


def test_force_distribution_on_closest_features() -> None:
    gap = 0.5e-3
    a, b = vertex_face(gap)
    sc = SelfCollision(2, np.zeros((0, 2)), D_MIN, D_MAX, 2.0)
    f = sc.forces(two_module_q(a, b))
    r = sc.result
    assert r is not None
    np.testing.assert_array_equal(r.vertices_i, [[True, True, True, False]])
    np.testing.assert_array_equal(r.vertices_j, [[False, False, False, True]])
    mag = 2.0 * float(barrier(gap, D_MIN, D_MAX))
    # module A: split over the face's three corners (|V_pi| = 3), corner 3 untouched
    np.testing.assert_allclose(np.linalg.norm(f[:3], axis=1), mag / 3, rtol=1e-9)
    np.testing.assert_array_equal(f[3], 0.0)
    # module B: the whole f_ji on its single closest corner (|V_pj| = 1, eq. 11 corrected)
    np.testing.assert_allclose(np.linalg.norm(f[7]), mag, rtol=1e-9)
    np.testing.assert_array_equal(f[4:7], 0.0)
    # here the centroid axis is the face normal: force on B along +N012
    np.testing.assert_allclose(f[7] / mag, N012, atol=1e-9)


def test_witness_direction_is_contact_normal() -> None:
    a, b = face_face(1e-3, slide=0.3)
    q = two_module_q(a, b)
    fw = SelfCollision(2, np.zeros((0, 2)), direction="witness").forces(q)
    fc = SelfCollision(2, np.zeros((0, 2)), direction="centroid").forces(q)
    na = fw[:4].sum(0) / np.linalg.norm(fw[:4].sum(0))
    np.testing.assert_allclose(na, -N012, atol=1e-9)
    uc = fc[:4].sum(0) / np.linalg.norm(fc[:4].sum(0))
    assert uc @ -N012 < 0.99  # the centroid axis is tilted by the sideways offset
    np.testing.assert_allclose(
        np.linalg.norm(fw[:4].sum(0)), np.linalg.norm(fc[:4].sum(0)), rtol=1e-12
    )


@pytest.mark.parametrize("backend", BACKENDS)
def test_no_force_beyond_dmax(backend: str) -> None:
    for gap in (D_MAX, D_MAX + 1e-6, 0.01):
        a, b = edge_edge(gap)
        sc = SelfCollision(2, np.zeros((0, 2)), D_MIN, D_MAX, 1.0, backend=narrow(backend))
        np.testing.assert_array_equal(sc.forces(two_module_q(a, b)), 0.0)
        assert sc.min_distance == pytest.approx(gap, abs=1e-9) or sc.min_distance == np.inf


def test_excluded_pairs_produce_nothing() -> None:
    a, b = edge_edge(0.0)  # touching, like modules sharing a joint
    for ex in (np.array([[0, 1]]), np.array([[1, 0]])):
        sc = SelfCollision(2, ex, D_MIN, D_MAX, 1.0)
        np.testing.assert_array_equal(sc.forces(two_module_q(a, b)), 0.0)
        assert sc.result is not None and len(sc.result.pairs) == 0
        assert sc.min_distance == np.inf


def test_penetration_is_flagged_capped_and_finite() -> None:
    a, b = vertex_face(-2e-3)
    sc = SelfCollision(2, np.zeros((0, 2)), D_MIN, D_MAX, 1.0, beta_max=500.0)
    f = sc.forces(two_module_q(a, b))
    r = sc.result
    assert r is not None and r.n_penetrating == 1 and r.n_capped == 1
    assert r.min_distance < 0
    assert np.all(np.isfinite(f))
    assert np.linalg.norm(f[:4].sum(0)) == pytest.approx(500.0)
    np.testing.assert_allclose(f[:4], np.repeat(f[:1], 4, axis=0))  # all four corners
    np.testing.assert_allclose(f[:4].sum(0), -f[4:].sum(0))
    assert f[:4].sum(0) @ N012 < 0  # A pushed away from B


@pytest.mark.parametrize("backend", [*BACKENDS, "numpy"])
@pytest.mark.parametrize("direction", ["centroid", "witness"])
def test_overlap_inside_negative_dmin_stays_repulsive(backend: str, direction: str) -> None:
    """With d_min < 0 a slight overlap is still in the barrier range: the push must separate."""
    for make in (edge_edge, vertex_face):
        a, b = make(-5e-4)
        sc = SelfCollision(
            2, np.zeros((0, 2)), -1e-3, D_MAX, 1.0, backend=narrow(backend), direction=direction
        )
        f = sc.forces(two_module_q(a, b))
        assert sc.result is not None and sc.result.n_penetrating == 0
        fa = f[:4].sum(0)
        assert np.linalg.norm(fa) == pytest.approx(float(barrier(-5e-4, -1e-3, D_MAX)))
        assert fa @ (b.mean(0) - a.mean(0)) < 0


def test_coincident_modules_give_finite_forces() -> None:
    q = np.concatenate([T0, T0])
    f = SelfCollision(2, np.zeros((0, 2))).forces(q)
    assert np.all(np.isfinite(f)) and np.linalg.norm(f) > 0
    np.testing.assert_allclose(f.sum(0), 0.0, atol=1e-12)


def random_cloud(n: int, seed: int, box: float) -> np.ndarray:
    rng = np.random.default_rng(seed)
    cent = rng.uniform(0.0, box, (n, 3))
    return np.concatenate([T0 @ rot(seed * 1000 + k).T + cent[k] for k in range(n)])


def chain_excl(n: int) -> np.ndarray:
    i = np.arange(n)
    return np.concatenate([np.stack([i[:-1], i[:-1] + 1], 1), np.stack([i[:-2], i[:-2] + 2], 1)])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_broad_phase_equals_brute_force(seed: int) -> None:
    n = 50
    q = random_cloud(n, seed, box=0.35)
    ex = chain_excl(n)
    sc = SelfCollision(n, ex, D_MIN, D_MAX, 1.0)
    pairs = sc.broad_phase(q)
    brute = brute_force_pairs(q, sc.cutoff(q), ex)
    assert len(pairs) > 20
    np.testing.assert_array_equal(pairs, brute)
    assert sc.cutoff(q) == pytest.approx(2 * R_CIRC + D_MAX, rel=1e-12)
    # conservative: every non-excluded pair closer than d_max is a candidate
    i, j = np.triu_indices(n, 1)
    mods = q.reshape(n, 4, 3)
    d, _, _ = tetra_distance_reference(mods[i], mods[j])
    close = {(a, b) for a, b, dd in zip(i, j, d, strict=True) if dd < D_MAX} - {
        tuple(p) for p in ex
    }
    assert close <= {tuple(p) for p in pairs.tolist()}


@pytest.mark.parametrize("direction", ["centroid", "witness"])
def test_many_modules_backends_agree_and_conserve_momentum(direction: str) -> None:
    n = 50
    q = random_cloud(n, 7, box=0.3)
    ex = chain_excl(n)
    out = {}
    for backend in ("coal", "fcl", "numpy") if HAVE_FCL else ("coal", "numpy"):
        sc = SelfCollision(n, ex, D_MIN, 5e-3, 1.0, backend=narrow(backend), direction=direction)
        out[backend] = sc.forces(q)
        assert np.all(np.isfinite(out[backend]))
        np.testing.assert_allclose(out[backend].sum(axis=0), 0.0, atol=1e-9)
    assert sc.result is not None and sc.result.active.sum() >= 1
    np.testing.assert_allclose(out["coal"], out["numpy"], atol=1e-9)
    if HAVE_FCL:
        np.testing.assert_allclose(out["fcl"], out["numpy"], atol=1e-9)


def test_separation_bound_is_a_lower_bound_and_tight_for_corner_face() -> None:
    a, b = random_pairs(300, 3, 0.9 * R_CIRC, 3.0 * R_CIRC)
    mods = np.concatenate([a, b])
    pairs = np.column_stack([np.arange(300), 300 + np.arange(300)])
    bound = separation_lower_bounds(mods, mods.mean(axis=1), pairs)
    exact, _, _ = tetra_distance_reference(a, b)
    disjoint = exact > 0
    assert disjoint.sum() > 100 and (bound > 0).sum() > 50
    assert np.all(bound[disjoint] <= exact[disjoint] + 1e-12)
    assert np.all(bound[~disjoint] <= 1e-12)  # overlapping pairs never get a positive bound
    # corner 3 of B straight above the centre of A's face (0, 1, 2): the centroid axis is the
    # face normal, and the bound is the distance
    a1, b1 = vertex_face(4e-3)
    one = separation_lower_bounds(np.stack([a1, b1]), np.stack([a1, b1]).mean(axis=1), np.array([[0, 1]]))
    assert one[0] == pytest.approx(4e-3, abs=1e-12)


@pytest.mark.parametrize("seed", [4, 5])
def test_exact_within_skips_only_pairs_proven_far(seed: int) -> None:
    n = 50
    q = random_cloud(n, seed, box=0.3)
    ex = chain_excl(n)
    full = SelfCollision(n, ex, D_MIN, D_MAX, 1.0)
    fast = SelfCollision(n, ex, D_MIN, D_MAX, 1.0, exact_within=8e-3)
    f_full, f_fast = full.forces(q), fast.forces(q)
    r_full, r_fast = full.result, fast.result
    assert r_full is not None and r_fast is not None
    np.testing.assert_array_equal(r_full.pairs, r_fast.pairs)
    assert r_full.exact.all() and 0 < r_fast.exact.sum() < len(r_fast.pairs)
    # resolved pairs: the same distances; skipped ones: a bound ≥ exact_within, below the truth
    np.testing.assert_array_equal(r_fast.distances[r_fast.exact], r_full.distances[r_fast.exact])
    skipped = ~r_fast.exact
    assert np.all(r_fast.distances[skipped] >= 8e-3)
    assert np.all(r_fast.distances[skipped] <= r_full.distances[skipped] + 1e-12)
    assert np.isnan(r_fast.points_i[skipped]).all()
    assert r_full.active.any()
    np.testing.assert_array_equal(f_fast, f_full)
    with pytest.raises(ValueError, match="exact_within"):
        SelfCollision(n, ex, D_MIN, D_MAX, 1.0, exact_within=1e-3)


def test_barycentric_weights_solve_the_corner_system() -> None:
    rng = np.random.default_rng(12)
    tets = rng.normal(scale=S, size=(300, 4, 3))
    tets = tets[np.abs(np.linalg.det(tets[:, 1:] - tets[:, :1])) > 1e-3 * S**3]  # not flat
    points = rng.normal(scale=S, size=(len(tets), 3))
    w = barycentric_weights(tets, points)
    system = np.concatenate([tets.transpose(0, 2, 1), np.ones((len(tets), 1, 4))], axis=1)  # (K, 4, 4)
    expected = np.linalg.solve(system, np.concatenate([points, np.ones((len(tets), 1))], axis=1)[:, :, None])[:, :, 0]
    np.testing.assert_allclose(w, expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.einsum("kv,kvc->kc", w, tets), points, rtol=0, atol=1e-14)


def test_regular_barycentric_weights_equal_cramer() -> None:
    rng = np.random.default_rng(11)
    for side in (S, 0.01, 1.3):
        tets = np.stack([T0 @ rot(500 + n).T for n in range(200)]) * (side / S) + rng.normal(size=(200, 1, 3))
        points = tets.mean(axis=1) + rng.normal(scale=side, size=(200, 3))  # inside and outside
        cent = tets.mean(axis=1)
        closed = regular_barycentric_weights(tets - cent[:, None], points - cent, side)
        np.testing.assert_allclose(closed, barycentric_weights(tets, points), rtol=0, atol=1e-12)
        np.testing.assert_allclose(closed.sum(axis=1), 1.0, rtol=0, atol=1e-12)


@pytest.mark.parametrize("direction", ["centroid", "witness"])
@pytest.mark.parametrize("exact_within", [np.inf, 8e-3])
@pytest.mark.parametrize(("n", "seed"), [(30, 3), (50, 7)])  # brute-force and k-d tree broad phase
def test_regular_side_gives_the_general_result(direction: str, exact_within: float, n: int, seed: int) -> None:
    q = random_cloud(n, seed, box=0.3 * (n / 50) ** (1 / 3))
    ex = chain_excl(n)
    general = SelfCollision(n, ex, D_MIN, 5e-3, 1.0, direction=direction, exact_within=exact_within)
    regular = SelfCollision(n, ex, D_MIN, 5e-3, 1.0, direction=direction, exact_within=exact_within, regular_side=S)
    fg, fr = general.contact_forces(q), regular.contact_forces(q)
    rg, rr = general.result, regular.result
    assert rg is not None and rr is not None and len(fg.pairs) >= 2
    np.testing.assert_array_equal(rr.vertices_i, rg.vertices_i)
    np.testing.assert_array_equal(rr.vertices_j, rg.vertices_j)
    for name in ("forces", "pairs", "slopes", "directions", "shares_i", "shares_j"):
        np.testing.assert_array_equal(getattr(fr, name), getattr(fg, name))
    # the public two-step route gives the same forces as contact_forces
    np.testing.assert_array_equal(regular.forces_from(q, regular.detect(q)), fr.forces)
    np.testing.assert_array_equal(general.forces_from(q, general.detect(q)), fg.forces)


def straightforward_forces(q: np.ndarray, pairs: np.ndarray, d_min: float, d_max: float, beta_max: float) -> np.ndarray:
    """Eq. 8–11 (corrected) pair by pair from the numpy reference: γ_β = 1 N, centroid axis,
    closest features, or all four corners for penetrating pairs (d ≤ d_min)."""
    mods = q.reshape(-1, 4, 3)
    f = np.zeros_like(q)
    for i, j in pairs:
        d, pi, pj = tetra_distance_reference(mods[i][None], mods[j][None])
        if not d[0] < d_max:
            continue
        axis = mods[i].mean(axis=0) - mods[j].mean(axis=0)
        push = barrier(d, d_min, d_max, beta_max)[0] * axis / np.linalg.norm(axis)
        for m, point, sign in ((i, pi, 1.0), (j, pj, -1.0)):
            corners = closest_vertex_sets(mods[m][None], point)[0] if d[0] > d_min else np.ones(4, bool)
            f[4 * m : 4 * m + 4][corners] += sign * push / corners.sum()
    return f


@pytest.mark.parametrize("backend", ["coal", "numpy"])
@pytest.mark.parametrize("exact_within", [np.inf, 8e-3])
@pytest.mark.parametrize("seed", [0, 1])
def test_contact_forces_equal_the_straightforward_pair_formula(backend: str, exact_within: float, seed: int) -> None:
    """Penetrating pairs, pairs pushed at their features and pairs beyond d_max in one step."""
    n = 20
    q = random_cloud(n, seed, box=0.2)
    ex = chain_excl(n)
    for regular_side in (None, S):
        sc = SelfCollision(n, ex, D_MIN, 6e-3, 1.0, backend=narrow(backend), exact_within=exact_within, regular_side=regular_side)
        contact = sc.contact_forces(q)
        r = sc.result
        assert r is not None and 0 < r.n_penetrating < len(contact.pairs) < r.exact.sum()
        np.testing.assert_allclose(contact.forces, straightforward_forces(q, r.pairs, D_MIN, 6e-3, DEFAULT_BETA_MAX), rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(sc.forces_from(q, sc.detect(q)), contact.forces)


@pytest.mark.parametrize("backend", [*BACKENDS, "numpy"])
def test_result_fields_of_the_pairs_in_range(backend: str) -> None:
    """Closest points, feature corners and n_capped of a SelfCollision result, derived on first
    read from its contacts: those of the pairs within d_max (NaN / all corners for the others)."""
    n = 20
    q = random_cloud(n, 0, box=0.2)
    sc = SelfCollision(n, chain_excl(n), D_MIN, 6e-3, 1.0, backend=narrow(backend), exact_within=8e-3, beta_max=50.0)
    contact = sc.contact_forces(q)
    r = sc.result
    assert r is not None
    exact, active = r.exact, r.active
    assert 0 < active.sum() < exact.sum() < len(r.pairs)
    _, pi, pj = sc.narrow_phase(q, r.pairs[active])
    np.testing.assert_array_equal(r.points_i[active], pi)
    np.testing.assert_array_equal(r.points_j[active], pj)
    assert np.isnan(r.points_i[~active]).all() and np.isnan(r.points_j[~active]).all()
    mods = q.reshape(n, 4, 3)
    featured = active & (r.distances > D_MIN)
    np.testing.assert_array_equal(r.vertices_i[featured], closest_vertex_sets(mods[r.pairs[featured, 0]], r.points_i[featured]))
    np.testing.assert_array_equal(r.vertices_j[featured], closest_vertex_sets(mods[r.pairs[featured, 1]], r.points_j[featured]))
    assert r.vertices_i[~featured].all() and r.vertices_j[~featured].all()
    assert r.n_capped == np.count_nonzero(barrier(r.distances[active], D_MIN, 6e-3, 50.0) >= 50.0) > 0
    assert r.n_penetrating == np.count_nonzero(r.distances[active] <= D_MIN)
    np.testing.assert_array_equal(contact.shares_i > 0, r.vertices_i[active])
    # copies, pickles and dataclasses.replace keep every value, read before the copy or not
    names = ("pairs", "distances", "exact", "points_i", "points_j", "vertices_i", "vertices_j", "n_penetrating", "n_capped", "d_max")
    unread = sc.detect(q)
    for original in (r, unread):
        for other in (copy.deepcopy(original), pickle.loads(pickle.dumps(original)), dataclasses.replace(original)):
            for name in names:
                np.testing.assert_array_equal(getattr(other, name), getattr(r, name))
    with pytest.raises(AttributeError):
        _ = r.no_such_field
    # a result does not see later changes of the caller's q
    sc.contact_forces(q)
    fresh = sc.result
    assert fresh is not None
    q += 1.0
    np.testing.assert_array_equal(fresh.points_i[active], pi)
    np.testing.assert_array_equal(fresh.points_j[active], pj)


@pytest.mark.parametrize("regular_side", [None, S])
def test_given_centroids_and_arms_give_the_same_result(regular_side: float | None) -> None:
    n = 20
    q = random_cloud(n, 1, box=0.2)
    sc = SelfCollision(n, chain_excl(n), D_MIN, 6e-3, 1.0, exact_within=8e-3, regular_side=regular_side)
    frame = RigidFrame(q)
    plain, given = sc.contact_forces(q), sc.contact_forces(q, frame.centre, frame.r)
    assert len(plain.pairs) > 2
    for f in dataclasses.fields(plain):
        np.testing.assert_array_equal(getattr(given, f.name), getattr(plain, f.name))
    with pytest.raises(ValueError, match="centroids"):
        sc.contact_forces(q, frame.centre[1:])
    with pytest.raises(ValueError, match="arms"):
        sc.contact_forces(q, frame.centre, frame.r[1:])


def test_regular_side_rejects_other_shapes() -> None:
    a, b = vertex_face(1e-3)
    q = two_module_q(a, b)
    with pytest.raises(ValueError, match="regular_side"):
        SelfCollision(2, np.zeros((0, 2)), regular_side=0.0)
    with pytest.raises(ValueError, match="regular_side"):
        SelfCollision(2, np.zeros((0, 2)), regular_side=1.01 * S).forces(q)
    stretched = q.copy()
    stretched[0] *= 1.01  # one corner moved away from the centroid
    with pytest.raises(ValueError, match="regular_side"):
        SelfCollision(2, np.zeros((0, 2)), regular_side=S).forces(stretched)
    f = SelfCollision(2, np.zeros((0, 2)), regular_side=S).forces(q)
    np.testing.assert_array_equal(f, SelfCollision(2, np.zeros((0, 2))).forces(q))
    assert np.abs(f).max() > 0


def test_input_validation() -> None:
    with pytest.raises(ValueError):
        SelfCollision(2, np.zeros((0, 2)), 2e-3, 1e-3, 1.0)
    with pytest.raises(ValueError):
        SelfCollision(2, np.zeros((0, 2)), backend="bullet")
    with pytest.raises(ValueError, match="narrow-phase callable"):  # python-fcl: injected, never by name
        SelfCollision(2, np.zeros((0, 2)), backend="fcl")
    with pytest.raises(ValueError, match="narrow-phase callable"):
        SelfCollision(2, np.zeros((0, 2)), backend=cast(Any, 3))
    with pytest.raises(ValueError):
        SelfCollision(2, np.array([[0, 5]]))
    sc = SelfCollision(2, np.zeros((0, 2)))
    with pytest.raises(ValueError):
        sc.forces(np.zeros((7, 3)))
    with pytest.raises(ValueError):
        sc.forces(np.full((8, 3), np.nan))


# ---------------------------------------------------------------------------------------------
# dynamics: push module B against module A


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(("push", "mobility"), [(1.0, 1e-4), (50.0, 2e-6)])
def test_push_together_never_interpenetrates(backend: str, push: float, mobility: float) -> None:
    """Overdamped x += dt/η (F_push + F_collision) on B (rigid translation), A fixed."""
    a = T0 @ rot(11).T
    b = T0 @ rot(12).T + np.array([0.08, 0.01, -0.005])
    towards = a.mean(0) - b.mean(0)
    towards /= np.linalg.norm(towards)
    sc = SelfCollision(2, np.zeros((0, 2)), D_MIN, D_MAX, 1.0, backend=narrow(backend))
    q = two_module_q(a, b)
    dists = []
    for _ in range(1500):
        f = sc.forces(q)
        dists.append(sc.min_distance)
        net = push * towards + f[4:].sum(axis=0)  # total force on B, N
        q[4:] += mobility * net
    d = np.array(dists)
    assert d.min() > D_MIN
    assert sc.result is not None and sc.result.n_penetrating == 0
    # settles at the barrier equilibrium gap: β(d) = push/γ_β
    d_eq = (D_MAX - D_MIN) / (1.0 + np.sqrt(push))
    assert d[-1] == pytest.approx(d_eq, rel=1e-3)


def test_contact_gradients_with_no_pair_in_range_store_the_candidates_and_push_nothing() -> None:
    """Candidates beyond d_max (and none at all): no force, no gradient row, the detection's
    candidate pairs and distances stored as ``contact_forces`` stores them, and the shared empty
    result read-only (no caller can change the next call's)."""
    sc = SelfCollision(2, np.zeros((0, 2)), D_MIN, D_MAX, 1.0, "coal", direction="contact", regular_side=S)
    a, b = edge_edge(5.0 * D_MAX)
    for candidates, q in ((1, np.concatenate([a, b])), (0, np.concatenate([a, b + np.array([0.0, 0.0, 10.0 * S])]))):
        frame = RigidFrame(q)
        forces, grads = sc.contact_gradients(q, frame.centre, frame.r)
        fast_result = sc.result
        general = sc.contact_forces(q, frame.centre, frame.r)
        assert fast_result is not None and sc.result is not None
        assert grads.shape == (0, 12) and len(forces.pairs) == 0 and not forces.forces.any()
        assert forces.forces.shape == general.forces.shape
        np.testing.assert_array_equal(fast_result.pairs, sc.result.pairs)
        np.testing.assert_array_equal(fast_result.distances, sc.result.distances)
        assert len(fast_result.pairs) == candidates and len(fast_result.contacts.rows) == 0
        with pytest.raises(ValueError, match="read-only"):
            forces.forces[0, 0] = 1.0


@pytest.mark.parametrize("maker", [edge_edge, vertex_face, face_face], ids=["edge-edge", "vertex-face", "face-face"])
def test_contact_gradients_compiled_path_is_the_general_path(maker: Maker) -> None:
    """Regular modules pushed along the contact normal with no pair penetrating take one
    compiled loop (``compiled.open_barrier_contacts``): its contacts, forces and gap gradients
    equal the general path's (``contact_forces`` and ``gap_gradients``) to round-off, for three
    contact features at gaps across (d_min, d_max), each turned as a whole, with a third module
    out of range. A penetrating pair takes the general path (the same results by construction);
    the gradient rows are the gap's derivative (a small rigid move, except for parallel faces)."""
    from trussbot_core.collision.contact import gap_gradients

    sc = SelfCollision(3, np.zeros((0, 2)), D_MIN, D_MAX, 1.0, "coal", direction="contact", regular_side=S)
    for k, gap in enumerate((1e-5, 4e-4, 1.5e-3, -1e-4)):
        a, b = maker(gap)
        turn = rot(40 + k)
        third = b + np.array([0.0, 0.0, 3.0 * S])  # out of range of both
        q = np.concatenate([a, b, third]) @ turn.T
        frame = RigidFrame(q)
        fast, grads = sc.contact_gradients(q, frame.centre, frame.r)
        fast_result = sc.result
        general = sc.contact_forces(q, frame.centre, frame.r)
        assert fast_result is not None and sc.result is not None
        assert len(fast.pairs) == 1 and (gap > 0) == (fast_result.n_penetrating == 0)
        np.testing.assert_array_equal(fast.pairs, general.pairs)
        for got, want in (
            (fast.forces, general.forces),
            (fast.directions, general.directions),
            (fast.shares_i, general.shares_i),
            (fast.shares_j, general.shares_j),
            (fast.slopes, general.slopes),
            (fast_result.contacts.beta, sc.result.contacts.beta),
            (fast_result.contacts.masks, sc.result.contacts.masks),
            (grads, gap_gradients(general, frame.r.reshape(-1, 4, 3))),
        ):
            np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-14 * max(float(np.abs(want).max()), 1e-300))
        if maker is face_face:  # parallel faces: the gap is not differentiable in a rotation
            continue
        # the gradient is the gap's: a small rigid move ξ changes the distance by g·ξ
        xi = np.random.default_rng(k).normal(scale=1e-7, size=18)
        moved = RigidFrame(q).expand(xi) + q
        d0 = fast_result.distances[0]
        sc.detect(moved)
        assert sc.result is not None
        if gap > 0:
            np.testing.assert_allclose(sc.result.distances[0] - d0, grads[0] @ np.concatenate([xi[:6], xi[6:12]]), rtol=1e-3, atol=1e-12)


def test_no_candidate_pair_gives_the_shared_empty_distances() -> None:
    """Modules too far apart for any candidate: the result's arrays are the shared read-only
    empties, equal in shape and dtype to what the general path makes."""
    from trussbot_core.rigid import regular_template

    t = regular_template(0.0575)
    q = np.concatenate([t, t + np.array([1.0, 0.0, 0.0])])
    res = SelfCollision(2, np.zeros((0, 2), np.int64), backend="numpy", exact_within=2e-3, regular_side=0.0575).detect(q)
    assert len(res.pairs) == 0 and res.min_distance == np.inf
    for got, dtype in ((res.distances, float), (res.exact, bool)):
        assert got.shape == (0,) and got.dtype == dtype and not got.flags.writeable
