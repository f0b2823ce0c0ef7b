"""Simulator physics: projection, tendons, ground, friction, collision, time-step convergence."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from trussbot_core.collision import tetra_distance_reference
from trussbot_core.config import Scenario, load_scenario, scenario_from_dict
from trussbot_core.forces import ground_contact
from trussbot_core.geometry import edge_lengths
from trussbot_core.integrator import SimulationDiverged, Simulator
from trussbot_core.params import ModelParams
from trussbot_core.reduced import RigidFrame
from trussbot_core.reduced import factorize_sparse as factorize
from trussbot_core.rigid import module_orientations, move_and_project, move_modules, project_modules, regular_template
from trussbot_core.topology import HARDWARE_SIDE, Truss

SIDE = HARDWARE_SIDE
MODULE_WEIGHT = 0.025 * 9.81


def face_down_module(side: float = SIDE) -> np.ndarray:
    """(4, 3) regular tetrahedron resting on its face (0, 1, 2), that face horizontal."""
    t = regular_template(side)
    n = np.cross(t[1] - t[0], t[2] - t[0])
    n /= np.linalg.norm(n)
    z = np.array([0.0, 0.0, 1.0])
    v, c = np.cross(n, z), float(n @ z)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    rot = np.eye(3) + vx + vx @ vx / (1 + c)
    out = t @ rot.T
    assert out[3, 2] > out[:3, 2].max()  # the free corner points up
    return out


def loose_modules(offsets: list[list[float]], **params: object) -> Scenario:
    """Unconnected modules (face down) at the given x/y/z offsets (m)."""
    n = len(offsets)
    truss = Truss(name="loose", n_modules=n, side=SIDE, connections=np.zeros((0, 4), np.int64), module_mass=np.full(n, 0.025))
    base = face_down_module()
    q = np.concatenate([base + np.array(o) for o in offsets])
    q[:, 2] += 1.2e-3 - q[:, 2].min()
    return Scenario(name="loose", truss=truss, params=ModelParams(**params), q0=q)  # type: ignore[arg-type]


def test_projection_restores_edges_and_keeps_orientation() -> None:
    q0 = load_scenario("chain", modules=6).q0
    rng = np.random.default_rng(0)
    noisy = q0 + rng.normal(scale=2e-3, size=q0.shape)
    orient = module_orientations(q0)
    templates = np.where(orient[:, None, None] > 0, regular_template(SIDE)[None], regular_template(SIDE)[[1, 0, 2, 3]][None])
    q = project_modules(noisy, templates)
    assert np.max(np.abs(edge_lengths(q) - SIDE)) < 1e-6 * SIDE
    np.testing.assert_array_equal(module_orientations(q), orient)
    # the closest placement: the projection of an exact module is the module itself
    np.testing.assert_allclose(project_modules(q0, templates), q0, atol=1e-12)


def test_move_and_project_equals_kabsch_of_the_moved_modules() -> None:
    """The step's SVD-free projection (one Newton–Schulz polar step) gives the batched-Kabsch
    result for rigid modules, and falls back to it for deformed ones."""
    q0 = load_scenario("chain", modules=6).q0
    orient = module_orientations(q0)
    templates = np.where(orient[:, None, None] > 0, regular_template(SIDE)[None], regular_template(SIDE)[[1, 0, 2, 3]][None])
    rng = np.random.default_rng(4)
    xi = np.concatenate([rng.normal(scale=1e-3, size=(6, 3)), rng.normal(scale=0.05, size=(6, 3))], axis=1).ravel()
    rigid = project_modules(q0, templates)
    for q in (rigid, rigid + rng.normal(scale=1e-4, size=rigid.shape)):  # rigid to round-off / deformed
        expected = project_modules(move_modules(q, xi), templates)
        np.testing.assert_allclose(move_and_project(RigidFrame(q), xi, templates), expected, atol=1e-15)
    np.testing.assert_array_equal(module_orientations(move_and_project(RigidFrame(rigid), xi, templates)), orient)


def test_every_step_keeps_edges_to_1e6_side() -> None:
    sim = Simulator(load_scenario("two-chain"))
    sim.set_tendon_lengths({"right": 0.03})
    for _ in range(40):
        sim.step()
        assert np.max(sim.edge_errors()) < 1e-6 * SIDE


def test_slack_tendons_change_nothing() -> None:
    """Tendons longer than their end-point distance exert no force: the run equals one without tendons."""
    with_tendons = load_scenario("two-chain")
    without = replace(with_tendons, truss=with_tendons.truss.with_tendons(()))
    a, b = Simulator(with_tendons), Simulator(without)
    a.set_tendon_lengths({"left": 0.14, "right": 0.14})
    for _ in range(30):
        a.step()
        b.step()
    assert np.all(a.tendon_tensions() == 0.0)
    np.testing.assert_allclose(a.q, b.q, atol=1e-12)


def test_contracting_a_tendon_shortens_it_to_its_maximum_length() -> None:
    sim = Simulator(load_scenario("gripper"))
    start = sim.tendon_lengths()[0]
    sim.set_tendon_lengths({"close": 0.8 * start})
    for _ in range(100):
        sim.step()
    length, tension = sim.tendon_lengths()[0], sim.tendon_tensions()[0]
    # a one-sided spring of 50 N/mm: stretched beyond l_k only by tension / gamma_t
    assert length == pytest.approx(0.8 * start + tension / sim.params.gamma_t, rel=1e-6)
    assert length < 0.81 * start


def test_commands_are_validated_and_clipped() -> None:
    sim = Simulator(load_scenario("gripper"))
    with pytest.raises(ValueError, match="unknown tendon"):
        sim.set_tendon_lengths({"nope": 0.1})
    with pytest.raises(ValueError, match="finite"):
        sim.set_tendon_lengths({"close": float("nan")})
    sim.set_tendon_lengths({"close": -1.0})
    assert sim.tendon_targets()[0] == sim.truss.tendons[0].min_length
    sim.set_tendon_lengths({"close": 1.0}, immediately=True)
    assert sim.tendon_max_lengths()[0] == sim.truss.tendons[0].max_length


def test_commanded_lengths_ramp_at_the_tendon_speed() -> None:
    sim = Simulator(load_scenario("gripper"))
    start = sim.tendon_max_lengths()[0]
    reach = sim.params.tendon_speed * sim.params.dt
    sim.set_tendon_lengths({"close": start - 10 * reach})
    for k in range(1, 4):
        sim.step()
        assert sim.tendon_max_lengths()[0] == pytest.approx(start - k * reach, abs=1e-15)
    assert sim.tendon_targets()[0] == pytest.approx(start - 10 * reach)
    # the default speed is the hardware's: TGY-1370A, 60 deg in 0.08 s, on a 6.3 mm spool
    assert sim.params.tendon_speed == pytest.approx(np.radians(60) / 0.08 * 3.15e-3)


def test_a_dropped_truss_comes_to_rest_on_the_ground_without_sinking() -> None:
    sc = scenario_from_dict({"truss": {"builder": "chain", "modules": 4}}, "<test>")
    sc.q0[:, 2] += 0.02  # 2 cm above the floor
    sim = Simulator(sc)
    lowest = []
    for _ in range(300):
        sim.step()
        lowest.append(sim.q[:, 2].min())
    assert min(lowest) > sim.params.ground_d_min  # never through the plane
    q = sim.q.copy()
    for _ in range(20):
        info = sim.step()
    assert info.contacts >= 3
    assert np.max(np.abs(sim.q - q)) < 1e-6  # at rest (sticking contacts do not creep)
    # the ground carries the weight: total normal force = total weight
    from trussbot_core.forces import ground_contact

    p = sim.params
    normal = ground_contact(sim.q, p.gamma_n, p.ground_d_min, p.ground_d_max).normal.sum()
    assert normal == pytest.approx(4 * MODULE_WEIGHT, rel=1e-3)


@pytest.mark.parametrize("fraction", [0.5, 0.8])
def test_friction_holds_a_resting_module_under_a_small_push(fraction: float) -> None:
    sim = Simulator(loose_modules([[0, 0, 0]], self_collision=False))
    for _ in range(60):
        sim.step()
    sim.external_forces[:, 0] = fraction * sim.params.mu * MODULE_WEIGHT / 4
    for _ in range(50):
        sim.step()
    q = sim.q.copy()
    for _ in range(50):
        sim.step()
    assert np.max(np.abs(sim.q - q)) < 1e-7  # no sliding, no creep
    assert sim.last_info is not None and sim.last_info.slipping == 0


def test_friction_gives_way_above_mu_n() -> None:
    sim = Simulator(loose_modules([[0, 0, 0]], self_collision=False))
    for _ in range(60):
        sim.step()
    sim.external_forces[:, 0] = 1.3 * sim.params.mu * MODULE_WEIGHT / 4
    x = sim.q[:, 0].mean()
    for _ in range(100):
        sim.step()
    moved = sim.q[:, 0].mean() - x
    assert moved > 1e-3  # slides along the push
    assert sim.last_info is not None and sim.last_info.slipping >= 3


def test_two_modules_pushed_together_never_interpenetrate() -> None:
    sim = Simulator(loose_modules([[0, 0, 0], [SIDE + 0.01, 0.0, 0.0]], ground=False, gravity=0.0))
    sim.external_forces[4:, 0] = -2.0 / 4  # 2 N on module 1 towards module 0
    sim.external_forces[:4, 0] = 2.0 / 4
    distances = []
    # 120 steps: the gap closes from 10 mm to the barrier's balance by step ~60 and stays there
    # (2.1–2.9e-5 m at every 30th step of a 300-step run). Free in space, the pair is not at
    # equilibrium in any step: the push's torque about the contact turns it against the small
    # drag alone, so every step ends at newton_max_iter (~0.15 s a step).
    for _ in range(120):
        info = sim.step()
        distances.append(info.min_collision_distance)
    assert np.isfinite(distances[-1])
    assert min(distances) > 0.0
    # they end pressed at the barrier's balance: γ_β β(d) = 2 N inside (0, d_max)
    assert distances[-1] < sim.params.collision_d_max


def test_halving_dt_changes_a_short_trajectory_by_under_one_percent() -> None:
    def run(dt: float) -> tuple[np.ndarray, np.ndarray]:
        sc = load_scenario("gripper")
        sc.params = replace(sc.params, dt=dt)
        sim = Simulator(sc)
        sim.set_tendon_lengths({"close": 0.06})
        for _ in range(round(2.0 / dt)):
            sim.step()
        return sim.q, sc.q0

    q_coarse, q0 = run(0.05)
    q_fine, _ = run(0.025)
    q_finer, _ = run(0.0125)
    travel = np.max(np.abs(q_fine - q0))
    assert travel > 5e-3
    assert np.max(np.abs(q_coarse - q_fine)) < 0.01 * travel
    # and the difference shrinks as dt does (a convergent first-order method)
    assert np.max(np.abs(q_fine - q_finer)) < np.max(np.abs(q_coarse - q_fine))


def test_woodbury_friction_solve_equals_a_direct_solve() -> None:
    """The low-rank re-solve for slipping contacts equals factorizing the reduced matrix."""
    import scipy.sparse as sp

    rng = np.random.default_rng(1)
    a = sp.random(30, 30, density=0.2, random_state=1)
    mat = (a @ a.T + 30 * sp.identity(30)).tocsc()
    lu = factorize(mat)
    dofs = np.array([3, 4, 10])
    k = 12.0
    reduced = (mat - sp.csc_matrix((np.full(3, k), (dofs, dofs)), shape=(30, 30))).tocsc()
    rhs = rng.normal(size=30)
    unit = np.zeros((30, 3))
    unit[dofs, np.arange(3)] = 1.0
    a_inv_u = lu.solve(unit)
    x0 = lu.solve(rhs)
    x = x0 + a_inv_u @ np.linalg.solve(np.eye(3) / k - a_inv_u[dofs], x0[dofs])
    np.testing.assert_allclose(x, spla.spsolve(reduced, rhs), rtol=1e-10)


def test_divergence_is_detected_not_propagated() -> None:
    sim = Simulator(load_scenario("gripper"))
    sim.q = sim.q.copy()
    sim.q[0] = np.nan
    with pytest.raises(SimulationDiverged, match="step 1"):
        sim.step()


def test_assigned_states_are_placed_as_rigid_modules() -> None:
    sim = Simulator(load_scenario("ring"))
    rng = np.random.default_rng(3)
    noisy = sim.q + rng.normal(scale=3e-7, size=sim.q.shape)  # e.g. a state stored in float32
    sim.q = noisy
    side = sim.truss.side
    assert np.abs(edge_lengths(sim.q) - side).max() < 1e-12 * side
    assert np.abs(sim.q - noisy).max() < 2e-6  # the closest placement, not another state
    sim.step()  # the collision detector's regular-module path accepts it
    with pytest.raises(ValueError, match="shape"):
        sim.q = noisy[:-1]
    bad = noisy.copy()
    bad[5, 1] = np.inf
    with pytest.raises(ValueError, match="finite"):
        sim.q = bad


def test_a_torn_truss_is_reported() -> None:
    sim = Simulator(load_scenario("gripper"))
    sim.q = sim.q.copy()
    sim.q[:4] += np.array([1.0, 0.0, 0.0])  # pull module 0 off the chain by 1 m
    with pytest.raises(SimulationDiverged, match="came apart"):
        sim.step()


def test_rodrigues_of_the_negated_vector_is_the_exact_transpose() -> None:
    """move_and_project takes Rᵀ as rodrigues(−θ): the same bits as transposing R(θ), which the
    public scipy call also gives."""
    from scipy.spatial.transform import Rotation

    from trussbot_core.rigid import rodrigues

    rng = np.random.default_rng(7)
    for scale in (0.0, 1e-12, 1e-6, 1e-3, 0.3, 3.0):
        theta = rng.normal(scale=scale, size=(31, 3))
        rot = rodrigues(theta)
        assert rot.shape == (31, 3, 3)
        np.testing.assert_array_equal(rot, Rotation.from_rotvec(theta).as_matrix())
        np.testing.assert_array_equal(rodrigues(-theta), np.swapaxes(rot, 1, 2))


def test_move_and_project_with_precomputed_templates_and_mirrored_modules() -> None:
    """The precomputed scales give the same bits; a module mirrored relative to
    its template (orthogonal X with det −1) takes the SVD path (the Kabsch placement of its
    template, not a reflection)."""
    from trussbot_core.rigid import template_scales

    q0 = load_scenario("chain", modules=6).q0
    orient = module_orientations(q0)
    templates = np.where(orient[:, None, None] > 0, regular_template(SIDE)[None], regular_template(SIDE)[[1, 0, 2, 3]][None])
    rigid = project_modules(q0, templates)
    rng = np.random.default_rng(9)
    xi = np.concatenate([rng.normal(scale=1e-3, size=(6, 3)), rng.normal(scale=0.05, size=(6, 3))], axis=1).ravel()
    frame = RigidFrame(rigid)
    plain = move_and_project(frame, xi, templates)
    np.testing.assert_array_equal(move_and_project(frame, xi, templates, template_scales(templates)), plain)
    mirrored = rigid.copy()
    mirrored[4:8] = rigid[[5, 4, 6, 7]]  # module 1 reflected: same corners, opposite orientation
    expected = project_modules(move_modules(mirrored, xi), templates)
    out = move_and_project(RigidFrame(mirrored), xi, templates)
    np.testing.assert_allclose(out, expected, atol=1e-15)
    np.testing.assert_array_equal(module_orientations(out), orient)


def test_step_limits_blas_threads_and_restores_them() -> None:
    from trussbot_core.blas import blas_libraries, limit_blas_threads

    libs = blas_libraries()
    before = [lib.num_threads for lib in libs]
    sim = Simulator(load_scenario("gripper"))
    seen: list[list[int]] = []
    inner = sim._step

    def spy() -> object:
        seen.append([lib.num_threads for lib in libs])
        return inner()

    sim._step = spy  # type: ignore[method-assign]
    sim.step()
    assert seen == [[1] * len(libs)]
    assert [lib.num_threads for lib in libs] == before
    sim.q = sim.q.copy()
    sim._q[0] = np.nan
    with pytest.raises(SimulationDiverged):
        sim.step()
    assert [lib.num_threads for lib in libs] == before  # restored on errors too
    changed = limit_blas_threads(before[0] if libs else 1)
    assert all(count != (before[0] if libs else 1) for _, count in changed)
    for lib, count in changed:
        lib.set_num_threads(count)


def test_largest_norm_and_collision_step_limit_against_explicit_norms() -> None:
    from trussbot_core.newton import largest_norm

    rng = np.random.default_rng(12)
    v = rng.normal(size=(124, 3))
    assert largest_norm(v) == pytest.approx(np.linalg.norm(v, axis=1).max(), rel=1e-15)
    assert largest_norm(np.zeros((0, 3))) == 0.0
    v[7, 1] = np.nan
    assert np.isnan(largest_norm(v))
    plain = load_scenario("ring-mm-gravity")  # the plain model's ring at real gravity: it sags
    sim = Simulator(replace(plain, params=plain.params.with_overrides(gravity=9.81)))
    for _ in range(11):  # the first candidate pair appears at step 11
        sim.step()
    res = sim._collision.result if sim._collision is not None else None
    assert res is not None and len(res.pairs)
    dq = rng.normal(scale=1e-2, size=sim.q.shape)
    motion = np.linalg.norm(dq, axis=1).reshape(-1, 4).max(axis=1)
    closing = motion[res.pairs[:, 0]] + motion[res.pairs[:, 1]]
    # the limit of the exact distances of every candidate (independent numpy geometry), although
    # the detector only bounded the pairs beyond d_max
    mods = sim.q.reshape(-1, 4, 3)
    exact, _, _ = tetra_distance_reference(mods[res.pairs[:, 0]], mods[res.pairs[:, 1]])
    allowed = 0.5 * np.maximum(exact - sim.params.collision_d_min, 0.0)
    assert (~res.exact).any() and np.all(res.distances <= exact + 1e-12)
    assert np.any((closing > 0.5 * res.distances) & ~res.exact)  # a bounded pair had to be resolved
    expected = min(1.0, float(np.min(allowed / closing)))
    assert expected < 1.0  # the limit is active for this motion
    assert sim._collision_step_limit(sim.q, dq, res) == pytest.approx(expected, rel=1e-9)
    assert sim._collision_step_limit(sim.q, np.zeros_like(dq), res) == 1.0


def _resting_chain(drag: float) -> Simulator:
    """A 4-module chain settled on the ground (gravity, friction on) at the given drag: until no
    vertex moves 1e-8 m in a step for 20 steps."""
    sc = scenario_from_dict({"truss": {"builder": "chain", "modules": 4}, "params": {"drag": drag}}, "<test>")
    sim = Simulator(sc)
    quiet = 0
    for _ in range(3000):
        quiet = quiet + 1 if sim.step().max_displacement < 1e-8 else 0
        if quiet == 20:
            return sim
    raise AssertionError("the chain did not come to rest")


def _weight(sim: Simulator) -> float:
    return float(sim.truss.module_mass.sum() * sim.params.gravity)


def _ground_level_load(sim: Simulator, total: float) -> np.ndarray:
    """(V,) x-forces summing to ``total`` N on the vertices touching the ground, each in
    proportion to its normal force (a push in the ground plane: no tipping moment)."""
    p = sim.params
    normal = ground_contact(sim.q, p.gamma_n, p.ground_d_min, p.ground_d_max).normal
    return np.asarray(total * normal / normal.sum())


def test_a_truss_at_rest_on_the_ground_does_not_creep() -> None:
    sim = _resting_chain(1e-3)
    before = sim.q.copy()
    for _ in range(1000):
        info = sim.step()
    assert np.abs(sim.q - before).max() < 1e-4
    assert info.converged


@pytest.mark.parametrize("drag", [1e-4, 1e-3, 1e-2])
def test_friction_holds_below_the_coulomb_limit(drag: float) -> None:
    """Under 0.8 μW in the ground plane the truss does not slide. (A chain that came to rest on
    five corners may first tip onto more of them: the first 20 loaded steps are left out.)"""
    sim = _resting_chain(drag)
    sim.external_forces[:, 0] = _ground_level_load(sim, 0.8 * sim.params.mu * _weight(sim))
    for _ in range(20):
        sim.step()
    start = sim.q.copy()
    for _ in range(200):
        info = sim.step()
    assert np.abs(sim.q - start).max() < 1e-4  # held: only the stick springs' elastic give
    assert info.slipping < info.contacts


def test_sliding_at_a_small_drag_is_fast_not_stuck() -> None:
    sim = _resting_chain(1e-4)
    start = sim.q[:, 0].mean()
    for _ in range(20):
        sim.external_forces[:, 0] = _ground_level_load(sim, 1.3 * sim.params.mu * _weight(sim))
        sim.step()
    assert sim.q[:, 0].mean() - start > 5e-3
