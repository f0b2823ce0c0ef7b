"""The compiled kernels compute what their numpy forms compute: forces to the bit where no sum is
reordered, energies and products to round-off (trussbot_core/compiled.py)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from trussbot_core import compiled
from trussbot_core.barrier import DEFAULT_BETA_MAX, barrier_potential
from trussbot_core.config import load_scenario
from trussbot_core.forces import TendonForces, anchored_friction, ground_contact, tendon_forces
from trussbot_core.forcing import STICK_STIFFNESS
from trussbot_core.geometry import edge_lengths
from trussbot_core.integrator import Simulator
from trussbot_core.reduced import RigidFrame
from trussbot_core.rigid import (
    extrapolate_motion,
    extrapolate_motion_quadratic,
    kabsch_extrapolation,
    kabsch_quadratic_extrapolation,
    module_orientations,
    move_and_project,
    move_modules,
    project_modules,
    regular_template,
    template_scales,
)
from trussbot_core.springs import SpringModel

D_MIN, D_MAX = 1e-4, 2e-3


def _heights(rng: np.random.Generator) -> np.ndarray:
    """(V, 3) vertices whose heights cover every branch: below d_min, capped, open, beyond d_max."""
    z = np.concatenate([[D_MIN - 1e-3, D_MIN, D_MIN + 1e-7, D_MAX, D_MAX + 1e-9, 1.0], rng.uniform(-1e-3, 4e-3, size=118)])
    return np.column_stack([rng.normal(size=(len(z), 2)), z])


def test_ground_barrier_is_ground_contact_and_its_potential() -> None:
    q = _heights(np.random.default_rng(1))
    gamma_n, height = 0.7, 1e-4
    normal, stiffness, energy = compiled.ground_barrier(q, height, gamma_n, D_MIN, D_MAX, DEFAULT_BETA_MAX)
    ref = ground_contact(q, gamma_n, D_MIN, D_MAX, height)
    np.testing.assert_array_equal(normal, ref.normal)
    np.testing.assert_array_equal(stiffness, ref.stiffness)
    assert (normal[q[:, 2] - height >= D_MAX] == 0.0).all() and normal.max() == gamma_n * DEFAULT_BETA_MAX
    assert energy == pytest.approx(gamma_n * float(barrier_potential(ref.heights, D_MIN, D_MAX).sum()), rel=1e-13)


def test_ground_barrier_into_and_summed_loads_are_their_two_step_forms() -> None:
    """The ground's normals added into the total inside the kernel, and the loads summed in the
    loop, to the bit against ``total[:, 2] += normal`` after ``ground_barrier`` and
    ``constant_loads(gravity + external, ...)``."""
    rng = np.random.default_rng(24)
    q = _heights(rng)
    start = rng.normal(size=q.shape)
    want, got = start.copy(), start.copy()
    normal, stiffness, energy = compiled.ground_barrier(q, 1e-4, 0.7, D_MIN, D_MAX, DEFAULT_BETA_MAX)
    want[:, 2] += normal
    got_stiffness, got_energy = compiled.ground_barrier_into(q, 1e-4, 0.7, D_MIN, D_MAX, DEFAULT_BETA_MAX, got)
    assert got.tobytes() == want.tobytes() and got_stiffness.tobytes() == stiffness.tobytes() and got_energy == energy
    gravity, external = rng.normal(size=q.shape), rng.normal(size=q.shape)
    want, got = start.copy(), start.copy()
    energy = compiled.constant_loads(gravity + external, q, want)
    assert compiled.summed_constant_loads(gravity, external, q, got) == energy and got.tobytes() == want.tobytes()


@pytest.mark.parametrize("n_tendons", [0, 1, 10])
def test_tendon_pull_is_tendon_forces(n_tendons: int) -> None:
    rng = np.random.default_rng(n_tendons)
    q = rng.normal(scale=0.1, size=(40, 3))
    pairs = np.array([rng.choice(40, size=2, replace=False) for _ in range(n_tendons)], np.int64).reshape(-1, 2)
    ref = tendon_forces(q, pairs, np.full(n_tendons, 0.0), 50.0)
    max_lengths = ref.lengths * rng.uniform(0.8, 1.2, size=n_tendons)  # some taut, some slack
    ref = tendon_forces(q, pairs, max_lengths, 50.0)
    total = np.ones_like(q)
    forces, tensions, lengths, directions, energy = compiled.tendon_pull(q, pairs, max_lengths, 50.0, 0.0, total)
    for got, want in ((forces, ref.forces), (tensions, ref.tensions), (lengths, ref.lengths), (directions, ref.directions), (total, 1.0 + ref.forces)):
        np.testing.assert_array_equal(got, want)
    stretch = np.maximum(ref.lengths - max_lengths, 0.0)
    assert energy == pytest.approx(25.0 * float(stretch @ stretch), rel=1e-14, abs=0.0)
    assert n_tendons < 2 or 0 < np.count_nonzero(tensions) < n_tendons


def test_torque_limited_tendon_pull_is_tendon_forces() -> None:
    """With a torque limit: tensions on the linear branch, at the knee and saturated, and the
    energy of forces.saturated_tension."""
    from trussbot_core.forces import saturated_tension

    rng = np.random.default_rng(21)
    q = rng.normal(scale=0.1, size=(40, 3))
    pairs = np.array([rng.choice(40, size=2, replace=False) for _ in range(12)], np.int64)
    lengths = tendon_forces(q, pairs, np.zeros(12), 5e4).lengths
    max_lengths = lengths - rng.uniform(-2.0, 4.0, size=12) * 25.0 / 5e4  # slack, linear and saturated
    ref = tendon_forces(q, pairs, max_lengths, 5e4, 25.0)
    total = np.zeros_like(q)
    forces, tensions, got_lengths, directions, energy = compiled.tendon_pull(q, pairs, max_lengths, 5e4, 25.0, total)
    np.testing.assert_array_equal(directions, ref.directions)
    np.testing.assert_allclose(tensions, ref.tensions, rtol=1e-14, atol=1e-13)
    np.testing.assert_allclose(forces, ref.forces, rtol=1e-14, atol=1e-12)
    np.testing.assert_array_equal(got_lengths, ref.lengths)
    stretch = np.maximum(ref.lengths - max_lengths, 0.0)
    assert energy == pytest.approx(float(saturated_tension(stretch, 5e4, 25.0)[2].sum()), rel=1e-13)
    assert (tensions == 0).any() and (tensions > 0.9 * 25.0).any() and ((tensions > 0) & (tensions < 0.9 * 25.0)).any()


def test_band_preload_is_the_joints_numpy_form() -> None:
    from trussbot_core.joints import band_preload

    rng = np.random.default_rng(22)
    q = rng.normal(scale=1e-3, size=(40, 3))
    pairs = np.array([[0, 1], [2, 5], [7, 3], [10, 11], [20, 30]], np.int64)
    ref = band_preload(q[pairs[:, 0]] - q[pairs[:, 1]], 3.0, 1e-4)
    total = np.zeros_like(q)
    energy, forces, blocks = compiled.band_preload(q, pairs, 3.0, 1e-4, total)
    assert energy == pytest.approx(ref.energy, rel=1e-13)
    np.testing.assert_allclose(forces, ref.forces, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(blocks, ref.blocks, rtol=1e-13, atol=1e-10)
    expected = np.zeros_like(q)
    np.add.at(expected, pairs[:, 0], ref.forces)
    np.add.at(expected, pairs[:, 1], -ref.forces)
    np.testing.assert_allclose(total, expected, rtol=1e-14, atol=1e-15)


def _random_tendons(rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, TendonForces]:
    """``count`` tendons between random vertices of 40 (q (40, 3) m, pairs, maximum lengths
    0.8–1.2 of their lengths: some taut, some slack) and their numpy ``tendon_forces`` at γ_t 50."""
    q = rng.normal(scale=0.1, size=(40, 3))
    pairs = np.array([rng.choice(40, size=2, replace=False) for _ in range(count)], np.int64)
    lengths = tendon_forces(q, pairs, np.zeros(count), 50.0).lengths
    max_lengths = lengths * rng.uniform(0.8, 1.2, size=count)
    return q, pairs, max_lengths, tendon_forces(q, pairs, max_lengths, 50.0)


def test_taut_tendon_blocks_are_the_tendon_hessian() -> None:
    """γ_t ûûᵀ + γ_t max(1 − l/L, 0)(I − ûûᵀ) for the taut tendons, written out in numpy here,
    and the blocks of the torque-limited form where that is still linear (tension below its knee)."""
    from trussbot_core.forcing import tendon_blocks

    q, pairs, max_lengths, ref = _random_tendons(np.random.default_rng(11), 12)
    taut, blocks = compiled.taut_tendon_blocks(ref.tensions, ref.lengths, ref.directions, max_lengths, 50.0, 0.0)
    expected_taut = (ref.tensions > 0).nonzero()[0]
    np.testing.assert_array_equal(taut, expected_taut)
    u = ref.directions[expected_taut]
    outer = u[:, :, None] * u[:, None, :]
    geo = 50.0 * np.maximum(1.0 - max_lengths[expected_taut] / ref.lengths[expected_taut], 0.0)
    np.testing.assert_allclose(blocks, 50.0 * outer + geo[:, None, None] * (np.eye(3) - outer), rtol=1e-14, atol=1e-14)
    assert 0 < len(taut) < 12
    limited = tendon_forces(q, pairs, max_lengths, 50.0, max_tension=1e6)
    np.testing.assert_allclose(tendon_blocks(limited, max_lengths, 50.0, 1e6)[1], blocks, rtol=1e-12, atol=1e-12)


def test_stretched_slack_is_the_linearised_stretch_test() -> None:
    """The slack tendons whose linearised length change under a move exceeds their slack,
    û·(δp_b − δp_a) + (L − l) > 0, written out in numpy, with their stretches L − l."""
    rng = np.random.default_rng(12)
    q, pairs, max_lengths, ref = _random_tendons(rng, 30)
    for scale in (1e-3, 3e-2, 1.0):
        dq = rng.normal(scale=scale, size=q.shape)
        taken, stretch = compiled.stretched_slack(ref.tensions, ref.lengths, ref.directions, max_lengths, pairs, dq)
        rate = np.einsum("kc,kc->k", ref.directions, dq[pairs[:, 1]] - dq[pairs[:, 0]])
        expected = ((ref.tensions <= 0.0) & (ref.lengths - max_lengths + rate > 0.0)).nonzero()[0]
        np.testing.assert_array_equal(taken, expected)
        np.testing.assert_array_equal(stretch, ref.lengths[expected] - max_lengths[expected])
        assert np.all(stretch <= 0.0)
    assert 0 < len(taken) < (ref.tensions <= 0.0).sum()  # the largest move stretches some slack tendons, not all


def test_joint_springs_is_the_spring_model() -> None:
    scenario = load_scenario("ring")
    springs = SpringModel(scenario.truss, 1e5, 300.0)
    q = scenario.q0 + np.random.default_rng(2).normal(scale=1e-4, size=scenario.q0.shape)  # edges stretched too
    energy, grad = springs.energy_gradient(q, edge_forces=False)
    total = np.zeros_like(q)
    assert springs.add_joint_forces(q, total) == pytest.approx(energy, rel=1e-13)
    np.testing.assert_array_equal(total, -grad)


def test_anchored_friction_is_the_numpy_form() -> None:
    rng = np.random.default_rng(3)
    q = rng.normal(scale=1e-3, size=(30, 3))
    at = np.sort(rng.choice(30, size=12, replace=False)).astype(np.int64)
    anchors = q[at, :2] + rng.normal(scale=1e-4, size=(12, 2))
    caps = rng.uniform(0.1, 1.0, size=12)
    k_f = 1e4  # stick range caps/k_f ~ 1e-4 m: about half the contacts slip
    ref = anchored_friction(q[at, :2], anchors, caps, k_f)
    total = np.zeros_like(q)
    forces, hessian, energy, slipping = compiled.anchored_friction(q, at, anchors, caps, k_f, total)
    np.testing.assert_array_equal(forces, ref.forces)
    np.testing.assert_array_equal(hessian, ref.stiffness)
    np.testing.assert_array_equal(slipping, ref.slipping)
    np.testing.assert_array_equal(total[at, :2], ref.forces)
    assert 0 < slipping.sum() < 12
    assert energy == pytest.approx(ref.energy, rel=1e-14)


def _sliding_back_numpy(at: np.ndarray, slipping: np.ndarray, centre: np.ndarray, r: np.ndarray, anchors: np.ndarray, caps: np.ndarray, dq: np.ndarray, k_f: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The numpy form of ``compiled.sliding_back`` (GroundFriction.activations before it was compiled)."""
    sliding = slipping.nonzero()[0]
    vertices = at.take(sliding)
    slip = (centre.take(vertices // 4, axis=0) + r.take(vertices, axis=0))[:, :2] - anchors.take(sliding, axis=0)
    size = np.sqrt(np.einsum("ck,ck->c", slip, slip))
    hat = slip / size[:, None]
    reach = caps.take(sliding) / k_f
    back = size + np.einsum("ck,ck->c", hat, dq.take(vertices, axis=0)[:, :2]) < reach
    return vertices[back], hat[back], size[back] - reach[back]


def test_sliding_back_is_the_numpy_form() -> None:
    """The sliding contacts a move takes back to (or through) their stick range: the same
    contacts, directions and offsets to the bit, on moves that take some back and leave others."""
    rng = np.random.default_rng(5)
    q = rng.normal(scale=1e-2, size=(40, 3))
    frame = RigidFrame(q)
    at = np.sort(rng.choice(40, size=16, replace=False)).astype(np.int64)
    caps = rng.uniform(0.1, 1.0, size=16)
    k_f = 1e4
    planar = (frame.centre[at // 4] + frame.r[at])[:, :2]
    direction = rng.normal(size=(16, 2))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    anchors = planar - direction * (caps / k_f * rng.uniform(0.5, 3.0, size=16))[:, None]  # some within the range, most beyond
    slipping = np.linalg.norm(planar - anchors, axis=1) > caps / k_f
    dq = rng.normal(scale=2e-4, size=(40, 3))
    got = compiled.sliding_back(at, slipping, frame.centre, frame.r, anchors, caps, dq, k_f)
    want = _sliding_back_numpy(at, slipping, frame.centre, frame.r, anchors, caps, dq, k_f)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a, b)
    assert 0 < len(got[0]) < slipping.sum() < 16  # some taken back, some not; some sticking


@pytest.mark.parametrize("scale", [0.0, 1e-9, 1e-4, 9e-4, 2e-3, 0.3, 3.0])
def test_rotation_is_scipys_rotvec(scale: float) -> None:
    """Both branches of the quaternion's scale (the series below 1e-3 rad)."""
    rng = np.random.default_rng(int(scale * 1e4))
    out = np.empty((3, 3))
    for theta in rng.normal(size=(20, 3)) * scale / np.sqrt(3.0):
        compiled._rotation_transposed(theta, out)
        np.testing.assert_allclose(out, Rotation.from_rotvec(-theta).as_matrix(), rtol=0.0, atol=4e-16)


def test_polar_move_is_kabsch_of_the_moved_ring() -> None:
    q0 = load_scenario("ring").q0
    orient = module_orientations(q0)
    side = float(np.linalg.norm(q0[1] - q0[0]))
    base = regular_template(side)
    templates = np.where(orient[:, None, None] > 0, base[None], base[[1, 0, 2, 3]][None])
    rigid = project_modules(q0, templates)
    rng = np.random.default_rng(5)
    xi = np.concatenate([rng.normal(scale=1e-3, size=(31, 3)), rng.normal(scale=0.05, size=(31, 3))], axis=1).ravel()
    frame = RigidFrame(rigid)
    placed, polar = compiled.polar_move(frame.centre, frame.r, xi, templates, template_scales(templates).ravel(), 1e-8)
    assert polar
    np.testing.assert_allclose(placed, project_modules(move_modules(rigid, xi), templates), rtol=0.0, atol=1e-15)
    deformed = RigidFrame(rigid + rng.normal(scale=1e-4, size=rigid.shape))
    assert not compiled.polar_move(deformed.centre, deformed.r, xi, templates, template_scales(templates).ravel(), 1e-8)[1]
    np.testing.assert_array_equal(move_and_project(frame, xi, templates), placed)


def _ring_templates() -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """The default ring's start q0 (4N, 3) m, its side m, its modules' templates (N, 4, 3) with
    their orientations and their template_scales (N, 1, 1)."""
    q0 = load_scenario("ring").q0
    orient = module_orientations(q0)
    side = float(np.linalg.norm(q0[1] - q0[0]))
    base = regular_template(side)
    templates = np.where(orient[:, None, None] > 0, base[None], base[[1, 0, 2, 3]][None])
    return q0, side, templates, template_scales(templates)


def test_polar_extrapolation_is_the_svd_extrapolation() -> None:
    """The compiled extrapolation (one Newton–Schulz step) against the numpy form (Kabsch SVD of
    the moved corners) on a ring moved by a random rigid motion, and the SVD fallback where a
    module is not rigid."""
    q0, side, templates, scales = _ring_templates()
    before = project_modules(q0, templates)
    rng = np.random.default_rng(9)
    xi = np.concatenate([rng.normal(scale=1e-3, size=(31, 3)), rng.normal(scale=0.05, size=(31, 3))], axis=1).ravel()
    now = project_modules(move_modules(before, xi), templates)
    placed, polar = compiled.polar_extrapolation(before, now, templates, scales.ravel(), 1e-8)
    assert polar
    np.testing.assert_allclose(placed, kabsch_extrapolation(before, now, templates, scales), rtol=0.0, atol=1e-15)
    np.testing.assert_array_equal(extrapolate_motion(before, now, templates, scales), placed)
    c0, c1 = before.reshape(-1, 4, 3).mean(axis=1), now.reshape(-1, 4, 3).mean(axis=1)
    np.testing.assert_allclose(placed.reshape(-1, 4, 3).mean(axis=1), 2.0 * c1 - c0, rtol=0.0, atol=1e-15)
    deformed = now + rng.normal(scale=1e-4, size=now.shape)
    assert not compiled.polar_extrapolation(before, deformed, templates, scales.ravel(), 1e-8)[1]
    fallback = extrapolate_motion(before, deformed, templates, scales)
    np.testing.assert_array_equal(fallback, kabsch_extrapolation(before, deformed, templates, scales))
    np.testing.assert_allclose(edge_lengths(fallback), side, rtol=1e-12)


def test_rigid_frame_is_centroids_arms_and_jacobians() -> None:
    """c = the corners' mean, r = p − c, and J_v = [I, −[r]×]: J_v ξ = δt + δθ × r."""
    rng = np.random.default_rng(8)
    q = rng.normal(size=(124, 3))
    centre, arms, jac = compiled.rigid_frame(q)
    np.testing.assert_allclose(centre, q.reshape(-1, 4, 3).mean(axis=1), rtol=0.0, atol=1e-15)
    np.testing.assert_allclose(arms, q - np.repeat(centre, 4, axis=0), rtol=0.0, atol=1e-15)
    xi = rng.normal(size=(31, 6))
    moved = np.einsum("vij,vj->vi", jac, np.repeat(xi, 4, axis=0))
    np.testing.assert_allclose(moved, np.repeat(xi[:, :3], 4, axis=0) + np.cross(np.repeat(xi[:, 3:], 4, axis=0), arms), rtol=0.0, atol=1e-14)


def test_loads_and_drag_are_their_formulas() -> None:
    rng = np.random.default_rng(14)
    q, q0, loads = rng.normal(size=(3, 124, 3))
    total = np.ones((124, 3))
    energy = compiled.constant_loads(loads, q, total)
    np.testing.assert_array_equal(total, 1.0 + loads)
    assert energy == pytest.approx(-float(np.sum(loads * q)), rel=1e-13)
    drag = compiled.viscous_drag(q, q0, 40.0, total)
    np.testing.assert_array_equal(total, (1.0 + loads) - 40.0 * (q - q0))
    assert drag == pytest.approx(20.0 * float(np.sum((q - q0) ** 2)), rel=1e-13)


def test_smallest_is_numpys_min() -> None:
    """``smallest`` is ``values.min()`` (a collision result's ``min_distance``), inf for none and
    NaN where numpy's is."""
    values = np.random.default_rng(3).normal(size=57)
    assert compiled.smallest(values) == values.min()
    assert compiled.smallest(np.zeros(0)) == np.inf
    values[20] = np.nan
    assert np.isnan(compiled.smallest(values)) and np.isnan(values.min())


def test_largest_row_norm_is_numpys() -> None:
    rng = np.random.default_rng(12)
    v = rng.normal(size=(50, 3)) * rng.uniform(1e-9, 1e3, size=(50, 1))
    assert compiled.largest_row_norm(v) == np.linalg.norm(v, axis=1).max()
    assert compiled.largest_row_norm(np.zeros((0, 3))) == 0.0
    v[7, 1] = np.nan
    assert np.isnan(compiled.largest_row_norm(v))


@pytest.mark.parametrize("planar", [False, True])
def test_vertex_direction_rows_are_direction_rows(planar: bool) -> None:
    """J_vᵀd per vertex, to the bit, against ``RigidFrame.direction_rows`` (repeated vertices,
    vertices of one module, none)."""
    rng = np.random.default_rng(29)
    q = rng.normal(scale=0.2, size=(40, 3))
    frame = RigidFrame(q)
    vertices = np.ascontiguousarray(np.concatenate([[3, 3, 0, 1], rng.integers(0, 40, size=12)]), dtype=np.int64)
    directions = rng.normal(size=(len(vertices), 3))
    if planar:
        directions[:, 2] = 0.0  # friction's directions lie in the ground plane
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    want = frame.direction_rows(vertices, directions)
    got = compiled.vertex_direction_rows(frame.jac, vertices, directions, 10)
    assert got.shape == want.shape and got.tobytes() == want.tobytes()
    assert compiled.vertex_direction_rows(frame.jac, vertices[:0], directions[:0], 10).shape == (60, 0)


@pytest.mark.parametrize("planar", [False, True])
def test_pair_direction_rows_are_the_difference_of_direction_rows(planar: bool) -> None:
    """J_bᵀd − J_aᵀd per taken pair, to the bit (zeros' signs too), against the difference of
    two ``RigidFrame.direction_rows`` (pairs within one module and across modules)."""
    rng = np.random.default_rng(23)
    q = rng.normal(scale=0.2, size=(40, 3))
    frame = RigidFrame(q)
    pairs = np.ascontiguousarray(np.concatenate([[[1, 2], [4, 4 * 9 + 3]], rng.integers(0, 40, size=(20, 2))]), dtype=np.int64)
    directions = rng.normal(size=(len(pairs), 3))
    if planar:
        directions[:, 2] = 0.0
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    taken = np.array([0, 1, 3, 7, 8, 15, 21], np.int64)
    a, b = pairs[taken].T
    want = frame.direction_rows(b, directions[taken]) - frame.direction_rows(a, directions[taken])
    got = compiled.pair_direction_rows(frame.jac, pairs, taken, directions, 10)
    assert got.shape == want.shape and got.tobytes() == want.tobytes()
    assert compiled.pair_direction_rows(frame.jac, pairs, taken[:0], directions, 10).shape == (60, 0)


def test_all_finite_and_state_extent_are_their_numpy_forms() -> None:
    """The finiteness test and the state check's drift and widest joint gap, to the bit, against
    ``np.isfinite(...).all()``, ``np.abs(q − c).max()`` and the gaps' largest row norm."""
    rng = np.random.default_rng(22)
    q = rng.normal(scale=0.3, size=(32, 3))
    centre = q.mean(axis=0)
    first, second = (np.ascontiguousarray(x, dtype=np.int64) for x in rng.integers(0, 32, size=(2, 9)))
    assert compiled.all_finite(q) and compiled.all_finite(np.zeros((0, 3)))
    drift, gap = compiled.state_extent(q, centre, first, second)
    assert drift == float(np.abs(q - centre).max())
    assert gap == float(np.linalg.norm(q[first] - q[second], axis=1).max())
    assert compiled.state_extent(q, centre, first[:0], second[:0])[1] == 0.0
    for bad in (np.nan, np.inf, -np.inf):
        broken = q.copy()
        broken[17, 2] = bad
        assert not compiled.all_finite(broken) and not np.isfinite(broken).all()
        assert np.isnan(compiled.state_extent(broken, centre, first, second)[0]) == np.isnan(np.abs(broken - centre).max())


def numpy_step_fraction(dq: np.ndarray, pairs: np.ndarray, distances: np.ndarray, exact: np.ndarray, d_min: float) -> tuple[float, bool]:
    """``Simulator._collision_step_limit``'s numpy form with every distance taken as it is, and
    whether a bounded (not exact) pair limits the move."""
    motion = np.sqrt(((dq * dq) @ np.ones(3)).reshape(-1, 4).max(axis=1))
    ends = motion.take(pairs)
    closing = ends[:, 0] + ends[:, 1]
    allowed = 0.5 * np.maximum(distances - d_min, 0.0)
    limited = (closing > allowed).nonzero()[0]
    bounded = bool((~exact.take(limited)).any())
    if not len(limited):
        return 1.0, bounded
    return float(min(1.0, (allowed[limited] / closing[limited]).min())), bounded


@pytest.mark.parametrize("case", ["plain", "nan move", "none limits", "bounded", "no pairs"])
def test_collision_step_fraction_is_its_numpy_form(case: str) -> None:
    """The collision-safe step fraction, to the bit, against the numpy form it replaced."""
    rng = np.random.default_rng(21)
    n = 8
    dq = rng.normal(scale=1e-3, size=(4 * n, 3)) * rng.uniform(0.0, 2.0, size=(4 * n, 1))
    first, second = np.triu_indices(n, 1)
    pairs = np.ascontiguousarray(np.column_stack([first, second]), dtype=np.int64)
    distances = rng.uniform(-1e-4, 4e-3, size=len(pairs))
    distances[:3] = [1e-4, 0.0, -0.0]  # at d_min, at and below zero
    exact = np.ones(len(pairs), bool)
    if case == "nan move":
        dq[5, 1] = np.nan
    elif case == "none limits":
        dq *= 1e-9
        distances = np.abs(distances) + 1e-3
    elif case == "bounded":
        exact[rng.choice(len(pairs), size=6, replace=False)] = False
    elif case == "no pairs":
        pairs, distances, exact = pairs[:0], distances[:0], exact[:0]
    got = compiled.collision_step_fraction(dq, pairs, distances, exact, 1e-4)
    want = numpy_step_fraction(dq, pairs, distances, exact, 1e-4)
    assert got[1] == want[1] and (got[1] or case != "bounded")
    assert np.array_equal(np.float64(got[0]), np.float64(want[0])) and np.signbit(got[0]) == np.signbit(want[0])
    assert (got[0] < 1.0) == (case in ("plain", "nan move", "bounded"))


def test_close_pairs_and_axis_gaps_are_their_numpy_forms() -> None:
    """The brute-force broad phase's filter and the centroid-axis separation bound, against the
    numpy forms they replaced (written out here)."""
    rng = np.random.default_rng(13)
    modules = rng.normal(scale=0.02, size=(31, 4, 3)) + rng.uniform(-0.2, 0.2, size=(31, 1, 3))
    centres = modules.mean(axis=1)
    first, second = (np.ascontiguousarray(x, dtype=np.int64) for x in np.triu_indices(31, 1))
    keep, offsets, lengths2 = compiled.close_pairs(centres, first, second, 0.15)
    all_offsets = centres[first] - centres[second]
    all_lengths2 = np.einsum("kc,kc->k", all_offsets, all_offsets)
    expected = (all_lengths2 <= 0.15**2).nonzero()[0]
    np.testing.assert_array_equal(keep, expected)
    np.testing.assert_array_equal(offsets, all_offsets[expected])
    np.testing.assert_allclose(lengths2, all_lengths2[expected], rtol=4e-16, atol=0.0)  # einsum sums in its own order
    assert 0 < len(keep) < len(first)
    pairs = np.column_stack([first[keep], second[keep]])
    u = offsets / np.sqrt(lengths2)[:, None]
    proj = np.einsum("kpvc,kc->pvk", modules[pairs], u)
    np.testing.assert_allclose(compiled.centroid_axis_gaps(modules, pairs, offsets, lengths2), proj[0].min(axis=0) - proj[1].max(axis=0), rtol=0.0, atol=1e-16)


@pytest.mark.parametrize("witness_above", [0.0, np.inf])
def test_barrier_pushes_are_the_numpy_scatter(witness_above: float) -> None:
    """Directions (closest points for separated pairs, centroid axis otherwise, a fixed axis for
    coincident centroids), corner shares and the scattered forces, against their numpy form."""
    rng = np.random.default_rng(15)
    a, n_modules = 6, 5
    offsets = rng.normal(size=(a, 3))
    offsets[2] = 0.0  # coincident centroids
    points = rng.normal(size=(2 * a, 3))
    distances = np.array([1e-3, -1e-4, 5e-4, 0.0, 2e-3, 1e-4])
    beta = rng.uniform(0.5, 3.0, size=a)
    masks = rng.integers(0, 2, size=(2 * a, 4)).astype(float)
    masks[:, 0] = 1.0
    sides = rng.integers(0, n_modules, size=2 * a).astype(np.int64)
    forces, u, shares = compiled.barrier_pushes(offsets, points, distances, beta, masks, sides, 0.7, witness_above, n_modules)
    axis = offsets.copy()
    axis[2] = (1.0, 0.0, 0.0)
    expected_u = axis / np.linalg.norm(axis, axis=1)[:, None]
    w = points[:a] - points[a:]
    use = distances > witness_above
    expected_u[use] = w[use] / np.linalg.norm(w[use], axis=1)[:, None]
    np.testing.assert_allclose(u, expected_u, rtol=0.0, atol=1e-15)
    np.testing.assert_array_equal(shares, masks / masks.sum(axis=1, keepdims=True))
    f = 0.7 * beta[:, None] * expected_u
    expected = np.zeros((4 * n_modules, 3))
    for row in range(2 * a):
        expected[4 * sides[row] : 4 * sides[row] + 4] += shares[row][:, None] * (f[row] if row < a else -f[row - a])[None, :]
    np.testing.assert_allclose(forces, expected, rtol=0.0, atol=1e-14)


def _geometric_formula(force: np.ndarray, arms: np.ndarray) -> np.ndarray:
    """(N, 3, 3) G = Σ (f·r)I − ½(f rᵀ + r fᵀ) per module, written out in numpy."""
    f, r = force.reshape(-1, 4, 3), arms.reshape(-1, 4, 3)
    outer = np.einsum("nvi,nvj->nij", f, r)
    return np.asarray(np.einsum("nvk,nvk->n", f, r)[:, None, None] * np.eye(3) - 0.5 * (outer + np.swapaxes(outer, 1, 2)))


def test_quadratic_extrapolation_continues_a_path_of_constant_acceleration() -> None:
    """Modules turning about fixed axes by angles a + bk + ck² and moving their centroids as
    u + vk + wk²: from the placements k = 0, 1, 2 the compiled second-order extrapolation lands
    on the placement k = 3 itself (an independent construction), agrees with the numpy form,
    and a module that is not rigid takes the SVD fallback."""
    q0, side, templates, scales = _ring_templates()
    start = project_modules(q0, templates).reshape(-1, 4, 3)
    centres = start.mean(axis=1)
    rng = np.random.default_rng(21)
    axes = rng.normal(size=(31, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    a, b, c = (rng.normal(scale=s, size=(31, 1)) for s in (0.3, 0.05, 0.01))
    u, v, w = (rng.normal(scale=s, size=(31, 3)) for s in (0.0, 2e-3, 3e-4))

    def placement(k: int) -> np.ndarray:
        turn = Rotation.from_rotvec(axes * (a + b * k + c * k * k)).as_matrix()  # (31, 3, 3)
        arms = np.einsum("nij,nvj->nvi", turn, start - centres[:, None, :])
        return (arms + (centres + u + v * k + w * k * k)[:, None, :]).reshape(-1, 3)

    older, before, now, after = (placement(k) for k in range(4))
    placed, polar = compiled.quadratic_extrapolation(older, before, now, templates, scales.ravel(), 1e-8)
    assert polar
    np.testing.assert_allclose(placed, after, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(placed, kabsch_quadratic_extrapolation(older, before, now, templates, scales), rtol=0.0, atol=1e-14)
    np.testing.assert_array_equal(extrapolate_motion_quadratic(older, before, now, templates, scales), placed)
    linear = extrapolate_motion(before, now, templates, scales)
    assert np.abs(linear - after).max() > 1e3 * np.abs(placed - after).max()  # the curvature is what it adds
    deformed = now + rng.normal(scale=1e-4, size=now.shape)
    assert not compiled.quadratic_extrapolation(older, before, deformed, templates, scales.ravel(), 1e-8)[1]
    fallback = extrapolate_motion_quadratic(older, before, deformed, templates, scales)
    np.testing.assert_array_equal(fallback, kabsch_quadratic_extrapolation(older, before, deformed, templates, scales))
    np.testing.assert_allclose(edge_lengths(fallback), side, rtol=1e-12)


def test_add_rank_one_is_np_add_at() -> None:
    """Pairs that share unknowns (repeated modules) sum in np.add.at's order: the same bits."""
    rng = np.random.default_rng(12)
    modules = np.array([[0, 3], [3, 0], [1, 3], [0, 3]])
    dofs = np.concatenate([6 * modules[:, [0]] + np.arange(6), 6 * modules[:, [1]] + np.arange(6)], axis=1)
    g, k = rng.normal(size=(4, 12)), rng.uniform(0.1, 10.0, size=4)
    start = rng.normal(size=(24, 24))
    expected = start.copy()
    np.add.at(expected.reshape(-1), (dofs[:, :, None] * 24 + dofs[:, None, :]).ravel(), (k[:, None, None] * g[:, :, None] * g[:, None, :]).ravel())
    got = start.copy()
    compiled.add_rank_one(got, dofs, g, k)
    assert np.array_equal(got, expected)


def test_add_planar_blocks_is_the_numpy_sum() -> None:
    """The contacts' (2, 2) tangential blocks added into their vertices' blocks: numpy's
    ``blocks[at, :2, :2] += stiffness``, to the bit."""
    rng = np.random.default_rng(14)
    at = np.array([7, 2, 11, 0])
    stiffness = rng.normal(size=(4, 2, 2))
    start = rng.normal(size=(12, 3, 3))
    expected = start.copy()
    expected[at, :2, :2] += stiffness
    got = start.copy()
    compiled.add_planar_blocks(got, at, stiffness)
    assert np.array_equal(got, expected)


def test_add_split_rank_one_is_np_add_at() -> None:
    """The band's share 2k g_s g_sᵀ of split rank-one couplings, with modules repeated within and
    across the two sides: ``np.add.at`` of the first halves, then the second, to the bit."""
    rng = np.random.default_rng(13)
    pairs = np.array([[0, 3], [3, 0], [1, 3], [0, 3]])
    g, k = rng.normal(size=(4, 12)), rng.uniform(0.1, 10.0, size=4)
    start = rng.normal(size=(5, 6, 6))
    expected = start.copy()
    for side, part in ((pairs[:, 0], g[:, :6]), (pairs[:, 1], g[:, 6:])):
        np.add.at(expected, side, 2.0 * k[:, None, None] * part[:, :, None] * part[:, None, :])
    got = start.copy()
    compiled.add_split_rank_one(got, pairs, g, k)
    assert np.array_equal(got, expected)


def test_geometric_stiffness_is_its_formula() -> None:
    rng = np.random.default_rng(6)
    force, arms = rng.normal(size=(124, 3)), rng.normal(scale=0.02, size=(124, 3))
    expected = _geometric_formula(force, arms)
    blocks = compiled.geometric_stiffness(force, arms)
    np.testing.assert_allclose(blocks[:, 3:, 3:], expected, rtol=1e-14, atol=1e-16)
    assert not blocks[:, :3].any() and not blocks[:, :, :3].any()
    # rigid.geometric_stiffness(project=True): the PSD part of each block, by its eigenvalues
    from trussbot_core.rigid import geometric_stiffness

    frame = RigidFrame(rng.normal(scale=0.02, size=(124, 3)))
    expected = _geometric_formula(force, frame.r)
    projected = geometric_stiffness(frame, force, project=True)
    w, v = np.linalg.eigh(expected)
    assert (w < -1e-6).any()  # the forces make some blocks indefinite: the projection acts
    np.testing.assert_allclose(projected[:, 3:, 3:], (v * np.maximum(w, 0.0)[:, None, :]) @ np.swapaxes(v, 1, 2), rtol=0.0, atol=1e-14)
    assert np.linalg.eigvalsh(projected[:, 3:, 3:]).min() > -1e-14 and not projected[:, :3].any()


def test_a_simulated_step_matches_the_numpy_forces() -> None:
    """One everting-ring iterate: the simulator's compiled forces are the numpy forms' sum."""
    sim = Simulator(load_scenario("ring-mm-gravity"))
    for _ in range(3):
        sim.step()
    q = sim.q
    for force in sim.forces:
        force.begin_step(q)
    it = sim._evaluate(q)
    p = sim.params
    reference = sim._loads.gravity + sim._springs.energy_gradient(q, edge_forces=False)[1] * -1.0
    reference = reference + tendon_forces(q, sim._tendons, sim._max_lengths, p.gamma_t).forces
    reference[:, 2] += ground_contact(q, p.gamma_n, p.ground_d_min, p.ground_d_max, p.ground_height).normal
    assert sim._friction is not None and sim._contact is not None
    start = sim._friction.start
    reference[start.at, :2] += anchored_friction(q[start.at, :2], start.anchors, start.caps, STICK_STIFFNESS).forces
    contact = sim._contact_state(it)
    assert contact is not None
    reference += sim._contact.detector.contact_forces(q, it.frame.centre, it.frame.r).forces
    np.testing.assert_allclose(it.force, reference, rtol=0.0, atol=1e-15 * np.abs(reference).max())


def _random_band(rng: np.random.Generator, n: int, kd: int) -> np.ndarray:
    """(kd + 1, n) the lower band (LAPACK's layout) of a symmetric, diagonally dominant matrix
    of half-bandwidth ``kd``, with exact zeros below the first diagonals (skipped updates)."""
    band = np.zeros((kd + 1, n))
    width = min(kd, n - 1)  # the diagonals below it lie outside the matrix
    for d in range(1, width + 1):
        band[d, : n - d] = rng.uniform(-1.0, 1.0, n - d)
    band[1:, :3] = 0.0  # the first columns of L are zero below their pivots
    band[width, n // 2 : n // 2 + 5] = 0.0
    rows = np.zeros(n)
    for d in range(1, width + 1):  # |a_ij| summed over row i, both triangles
        rows[: n - d] += np.abs(band[d, : n - d])
        rows[d:] += np.abs(band[d, : n - d])
    band[0] = rows + rng.uniform(0.5, 2.0, n)
    return band


@pytest.mark.parametrize(("n", "kd"), [(40, 5), (60, 17), (186, 29), (7, 12), (90, 64), (150, 70)])
def test_band_cholesky_is_lapacks_dpbtrf(n: int, kd: int) -> None:
    """``band_cholesky`` factorizes as ``scipy.linalg.lapack.dpbtrf(·, lower=1)`` does: to the
    bit where scipy's OpenBLAS runs its Haswell kernels and LAPACK its unblocked ``dpbtf2``
    (kd ≤ 64), else to round-off (kd 70: LAPACK's blocked path sums in another order), for
    bands narrower and wider than the 16 entries an axpy fuses, one wider than the matrix, and
    zero entries; it reports the first leading minor that is not positive definite as LAPACK's
    ``info`` (and lets a NaN pivot through, as LAPACK does)."""
    import scipy.linalg.lapack as scipy_lapack
    from blas_kernels import same_as_lapack

    band = _random_band(np.random.default_rng(n + kd), n, kd)
    expected, info = scipy_lapack.dpbtrf(band, lower=1)
    ours = np.asfortranarray(band)
    assert info == 0 and compiled.band_cholesky(ours) == 0
    if kd <= 64:
        assert same_as_lapack(ours, expected)
    np.testing.assert_allclose(ours, expected, rtol=0.0, atol=1e-13 * np.abs(expected).max())
    lower = sum(np.diag(ours[d, : n - d], -d) for d in range(min(kd, n - 1) + 1))
    full = sum(np.diag(band[d, : n - d], -d) for d in range(1, min(kd, n - 1) + 1))
    np.testing.assert_allclose(lower @ lower.T, np.diag(band[0]) + full + full.T, rtol=0.0, atol=1e-12 * band[0].max())
    for at, value in ((n // 3, -1.0), (n - 1, 0.0)):
        broken = band.copy()
        broken[0, at] = value
        assert compiled.band_cholesky(np.asfortranarray(broken)) == scipy_lapack.dpbtrf(broken, lower=1)[1] == at + 1
    broken = band.copy()
    broken[0, n // 2] = np.nan  # LAPACK's pivot test lets a NaN through: so does ours, and the pivots are NaN from there
    ours = np.asfortranarray(broken)
    assert compiled.band_cholesky(ours) == scipy_lapack.dpbtrf(broken, lower=1)[1] == 0
    assert np.isnan(ours[0, n // 2 :]).all() and np.isfinite(ours[0, : n // 2]).all()


def test_banded_solves_are_lapacks_triangular_solves_and_woodbury() -> None:
    """``banded_forward`` is L⁻¹U (dtbtrs "N") and ``banded_solve`` the permuted
    L⁻ᵀ(y − V K Vᵀy), y = L⁻¹b, both against dense triangular solves of the same factor, for a
    band with a zero entry in the right-hand side (the skipped branch) and with r = 0."""
    import scipy.linalg as sla

    rng = np.random.default_rng(7)
    n, kd, r = 30, 5, 3
    dense = np.zeros((n, n))
    for d in range(kd + 1):
        dense += np.diag(rng.uniform(-1.0, 1.0, n - d), -d)
    a = dense @ dense.T + 2.0 * np.eye(n)  # SPD with half-bandwidth 2·kd: take its band
    a = np.where(np.abs(np.subtract.outer(np.arange(n), np.arange(n))) <= kd, a, 0.0) + 10.0 * np.eye(n)
    band = np.array([np.concatenate([np.diag(a, -d), np.zeros(d)]) for d in range(kd + 1)])
    factor, info = sla.lapack.dpbtrf(band, lower=1)
    assert info == 0
    lower = sum(np.diag(factor[d, : n - d], -d) for d in range(kd + 1))
    u = rng.normal(size=(n, r))
    u[:4] = 0.0  # leading zeros: the forward pass skips them
    vt = np.array(u.T)
    compiled.banded_forward(factor, vt)
    np.testing.assert_allclose(vt.T, sla.solve_triangular(lower, u, lower=True), rtol=1e-12, atol=1e-14)
    dofs = rng.permutation(n)
    k = rng.normal(size=(r, r))
    rhs = rng.normal(size=(n, 2))
    for vvt, kk in ((vt, k), (np.zeros((0, n)), np.zeros((0, 0)))):
        y = sla.solve_triangular(lower, rhs[dofs], lower=True)
        x = sla.solve_triangular(lower.T, y - vvt.T @ (kk @ (vvt @ y)), lower=False)
        expected = np.empty_like(x)
        expected[dofs] = x
        np.testing.assert_allclose(compiled.banded_solve(factor, dofs, vvt, np.ascontiguousarray(kk), rhs), expected, rtol=1e-11, atol=1e-13)
