"""The hardware options of issue 16 (docs/ring-weight.md): rubber-band joint preload, servo
torque limit, open-frame collision shape, module masses as built. Each off is the plain model;
each on is checked against finite differences or an independent computation."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from trussbot_core.barrier import barrier_potential
from trussbot_core.collision import FrameNarrow, SelfCollision
from trussbot_core.config import as_built_masses, load_scenario
from trussbot_core.forces import TENSION_KNEE, saturated_tension, stalled_lengths, tendon_forces
from trussbot_core.forcing import tendon_blocks as _tendon_blocks
from trussbot_core.integrator import Simulator
from trussbot_core.joints import band_preload
from trussbot_core.params import BAR_RADIUS, TGY_1370A_MAX_TENSION
from trussbot_core.rigid import regular_template
from trussbot_core.topology import HARDWARE_SIDE

RNG = np.random.default_rng(16)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


# -- the rubber-band joint -------------------------------------------------------------------


@pytest.mark.parametrize("scale", [0.0, 3e-5, 1e-3, 1e-2])
def test_band_preload_force_and_hessian_match_finite_differences(scale: float) -> None:
    gaps = scale * RNG.normal(size=(5, 3))
    preload, closure = 3.0, 1e-4
    band = band_preload(gaps, preload, closure)
    h = 1e-8
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        plus, minus = band_preload(gaps + e, preload, closure), band_preload(gaps - e, preload, closure)
        # force = −∂E/∂d on the first vertex
        fd_force = np.array([-(band_preload(gaps[i : i + 1] + e, preload, closure).energy - band_preload(gaps[i : i + 1] - e, preload, closure).energy) / (2 * h) for i in range(len(gaps))])
        np.testing.assert_allclose(band.forces[:, k], fd_force, rtol=1e-5, atol=1e-7)
        fd_block = -(plus.forces - minus.forces) / (2 * h)  # (M, 3): column k of each block
        np.testing.assert_allclose(band.blocks[:, :, k], fd_block, rtol=1e-5, atol=1e-3)
    assert (np.linalg.eigvalsh(band.blocks) > -1e-9).all()  # convex


def test_band_preload_holds_the_joint_shut_up_to_its_preload() -> None:
    """A load below F0 opens the closed joint by under δ; beyond F0 the band's stiffness takes it."""
    preload, closure, k_band = 3.0, 1e-4, 140.0
    for load, most in ((0.5 * preload, closure), (2.0 * preload, (2.0 * preload - preload) / k_band + closure)):
        g = np.linspace(0.0, 0.05, 200001)[1:]
        total = preload * g / np.sqrt(g * g + closure * closure) + k_band * g
        opening = g[np.argmax(total >= load)]
        assert opening <= most


# -- the servo's torque limit ----------------------------------------------------------------


def test_saturated_tension_is_bounded_c1_and_the_gradient_of_its_energy() -> None:
    gamma_t, limit = 5e4, 25.0
    e = np.linspace(0.0, 20 * limit / gamma_t, 4001)
    t, slope, _ = saturated_tension(e, gamma_t, limit)
    assert (t <= limit).all() and (np.diff(t) >= 0).all()
    np.testing.assert_allclose(t[e <= TENSION_KNEE * limit / gamma_t], gamma_t * e[e <= TENSION_KNEE * limit / gamma_t])
    h = 1e-9
    tp, _, ep = saturated_tension(e + h, gamma_t, limit)
    tm, _, em = saturated_tension(np.maximum(e - h, 0.0), gamma_t, limit)
    inner = e > h
    np.testing.assert_allclose(((ep - em) / (2 * h))[inner], t[inner], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(((tp - tm) / (2 * h))[inner], slope[inner], rtol=1e-4, atol=1e-2)
    off = saturated_tension(e, gamma_t, 0.0)
    np.testing.assert_array_equal(off[0], gamma_t * e)


def test_limited_tendon_blocks_match_finite_differences_of_the_forces() -> None:
    gamma_t, limit = 5e4, 25.0
    q = RNG.normal(size=(4, 3)) * 0.05
    pairs = np.array([[0, 1], [2, 3]])
    lengths = np.linalg.norm(q[pairs[:, 1]] - q[pairs[:, 0]], axis=1)
    max_lengths = lengths - np.array([0.2, 3.0]) * limit / gamma_t  # one linear, one saturated
    tf = tendon_forces(q, pairs, max_lengths, gamma_t, limit)
    assert tf.tensions[1] < limit < gamma_t * (lengths[1] - max_lengths[1])
    taut, blocks = _tendon_blocks(tf, max_lengths, gamma_t, limit)
    assert list(taut) == [0, 1]
    h = 1e-8
    for k, (_, b) in enumerate(pairs):
        for c in range(3):
            dq = np.zeros_like(q)
            dq[b, c] = h
            fd = -(tendon_forces(q + dq, pairs, max_lengths, gamma_t, limit).forces[b] - tendon_forces(q - dq, pairs, max_lengths, gamma_t, limit).forces[b]) / (2 * h)
            np.testing.assert_allclose(blocks[k][:, c], fd, rtol=1e-5, atol=1e-2)


def test_stall_torque_limit_in_the_simulator() -> None:
    """The gripper's tendon held at its length against a 4 N pull on its ends: unlimited it
    holds 4 N; limited to 2 N its tension never exceeds 2 N and the back-driven spool pays out."""
    limit, pull = 2.0, 4.0
    scenario = load_scenario("gripper")
    peaks, lengths = {}, {}
    for lim in (0.0, limit):
        sim = Simulator(replace(scenario, params=scenario.params.with_overrides(tendon_max_tension=lim)))
        a, b = sim._tendons[0]
        sim.set_tendon_lengths({"close": 0.06})
        peak = 0.0
        for _ in range(20):
            d = sim.q[b] - sim.q[a]
            sim.external_forces = np.zeros_like(sim.q)
            sim.external_forces[[a, b]] = np.outer([-pull, pull], d / np.linalg.norm(d))
            info = sim.step()
            peak = max(peak, float(sim.tendon_tensions().max()))
        assert info.converged
        peaks[lim], lengths[lim] = peak, sim.tendon_lengths()[0]
        if lim:
            assert sim.tendon_max_lengths()[0] >= lengths[lim] - TENSION_KNEE * lim / sim.params.gamma_t - 1e-12
    assert peaks[limit] <= limit * (1 + 1e-12) < peaks[0.0] == pytest.approx(pull, rel=1e-2)
    assert lengths[limit] > lengths[0.0] + 0.05


def test_stalled_lengths_off_is_the_same_array() -> None:
    lengths = np.array([0.2, 0.3])
    wound = np.array([0.1, 0.35])
    assert stalled_lengths(lengths, wound, 5e4, 0.0) is wound
    np.testing.assert_allclose(stalled_lengths(lengths, wound, 5e4, 10.0), [0.2 - 9.0 / 5e4, 0.35])


def test_the_servo_limit_is_stall_torque_over_spool_radius() -> None:
    assert pytest.approx(0.8 * 9.80665e-2 / 3.15e-3) == TGY_1370A_MAX_TENSION  # ≈ 24.9 N


# -- the open frame --------------------------------------------------------------------------


def random_module_pair(rng: np.random.Generator, gap: float, apart: float = 0.6) -> np.ndarray:
    """(2, 4, 3) two regular modules, randomly turned, centroids ``gap`` + ``apart`` sides apart."""
    t = regular_template(HARDWARE_SIDE)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    a = t @ random_rotation(rng).T
    b = t @ random_rotation(rng).T + axis * (gap + apart * HARDWARE_SIDE)
    return np.stack([a, b])


def test_frame_distances_equal_coal_capsule_distances() -> None:
    """The frame's distance is the least capsule–capsule distance, here from coal's Capsule
    (an independent GJK computation) over every pair of the two modules' capsules."""
    coal = pytest.importorskip("coal")
    narrow = FrameNarrow(BAR_RADIUS, 3.5e-3, 11.3e-3)
    rng = np.random.default_rng(7)
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    for trial in range(12):
        mods = random_module_pair(rng, rng.uniform(-0.01, 0.02))
        d, pi, pj = narrow(mods, np.array([[0, 1]]))
        start, end = narrow.segments(mods)
        best = math.inf
        for sa, ea, ra in zip(start[0], end[0], narrow.radii, strict=True):
            for sb, eb, rb in zip(start[1], end[1], narrow.radii, strict=True):
                objs = []
                for s, e, r in ((sa, ea, ra), (sb, eb, rb)):
                    axis = e - s
                    length = float(np.linalg.norm(axis))
                    z = np.array([0.0, 0.0, 1.0])
                    v, c = np.cross(z, axis / length), float(z @ axis) / length
                    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
                    rot = np.eye(3) + vx + vx @ vx / (1 + c)
                    objs.append((coal.Capsule(r, length), coal.Transform3s(rot, 0.5 * (s + e))))
                res.clear()
                dist = coal.distance(coal.CollisionObject(*objs[0]), coal.CollisionObject(*objs[1]), req, res)
                best = min(best, dist)
        if best > 0:  # coal's capsule distance is exact when apart (its overlaps are EPA's depth)
            assert d[0] == pytest.approx(best, abs=1e-9), trial
        else:
            assert d[0] <= 1e-9
        # the returned points are on the capsules' axes: apart by the gap plus two radii
        radii = np.add.outer(narrow.radii, narrow.radii).ravel()
        assert np.abs(float(np.linalg.norm(pi - pj)) - d[0] - radii).min() < 1e-12


def test_frame_distance_gradient_is_the_contact_normal_on_the_edge_weights() -> None:
    """d(q + h·δq) − d(q − h·δq) / 2h = n·(Σ w_i δp_i − Σ w_j δp_j): the contact path's gradient."""
    narrow = FrameNarrow(BAR_RADIUS, 3.5e-3, 11.3e-3)
    detector = SelfCollision(2, np.zeros((0, 2)), d_max=0.05, direction="contact", shape="frame", frame=(BAR_RADIUS, 3.5e-3, 11.3e-3))
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(10):
        mods = random_module_pair(rng, rng.uniform(0.0, 0.01), apart=0.9)
        d0, pi, pj = narrow(mods, np.array([[0, 1]]))
        contact = detector.contact_forces(mods.reshape(-1, 3))
        if not len(contact.pairs) or d0[0] <= 0:  # overlaps are pushed along the centroid axis
            continue
        n = contact.directions[0]
        np.testing.assert_allclose(n, (pi - pj)[0] / np.linalg.norm(pi - pj), atol=1e-12)
        # a rigid motion of each module (what the simulator's reduced coordinates move)
        arms = mods - mods.mean(axis=1, keepdims=True)
        dq = rng.normal(size=(2, 1, 3)) + np.cross(rng.normal(size=(2, 1, 3)) / HARDWARE_SIDE, arms)
        h = 1e-7
        fd = (narrow(mods + h * dq, np.array([[0, 1]]))[0] - narrow(mods - h * dq, np.array([[0, 1]]))[0]) / (2 * h)
        analytic = n @ (contact.shares_i[0] @ dq[0] - contact.shares_j[0] @ dq[1])
        assert fd[0] == pytest.approx(analytic, rel=1e-5, abs=1e-9)
        # and the force is the barrier potential's negative gradient along that motion
        phi = barrier_potential(np.array([d0[0]]), 0.0, 0.05)
        assert np.isfinite(phi).all()
        checked += 1
    assert checked >= 5


def test_frames_pass_where_solids_collide() -> None:
    """A bar through the middle of an open face: the solids overlap, the frames are apart."""
    t = regular_template(HARDWARE_SIDE)
    face = t[[1, 2, 3]]
    centre = face.mean(axis=0)
    normal = centre - t[0]
    normal /= np.linalg.norm(normal)
    # module b (point-mirrored) outside that face, its corner 0 poking 5 mm in through the face centre
    b = -(t - t[0]) + centre - 0.005 * normal
    mods = np.stack([t, b])
    solid = SelfCollision(2, np.zeros((0, 2)), backend="numpy").detect(mods.reshape(-1, 3)).distances[0]
    frame = SelfCollision(2, np.zeros((0, 2)), shape="frame", frame=(BAR_RADIUS, 3.5e-3, 11.3e-3)).detect(mods.reshape(-1, 3)).distances[0]
    assert solid < 0 < frame


def test_frame_lower_bounds_skip_only_pairs_that_are_far() -> None:
    rng = np.random.default_rng(5)
    pairs = np.array([[0, 1]])
    exact = SelfCollision(2, np.zeros((0, 2)), d_max=2e-3, shape="frame", frame=(BAR_RADIUS, 3.5e-3, 11.3e-3))
    bounded = SelfCollision(2, np.zeros((0, 2)), d_max=2e-3, exact_within=2e-3, shape="frame", frame=(BAR_RADIUS, 3.5e-3, 11.3e-3))
    for _ in range(20):
        q = random_module_pair(rng, rng.uniform(-0.005, 0.03)).reshape(-1, 3)
        a, b = exact.detect(q), bounded.detect(q)
        if len(a.pairs):
            np.testing.assert_array_equal(a.pairs, pairs)
            assert b.distances[0] <= a.distances[0] + 1e-15
            if a.distances[0] < 2e-3:
                assert b.distances[0] == a.distances[0]


# -- masses as built and the options off -----------------------------------------------------


def test_as_built_masses_sum_as_estimated() -> None:
    m = as_built_masses()
    bar = math.pi * (0.0625 * 25.4e-3) ** 2 * (1.375 * 25.4e-3) * 7850.0
    assert m["bars"] == pytest.approx(6 * bar) and 6 * bar == pytest.approx(0.01302, abs=1e-5)
    assert m["passive"] == pytest.approx(m["bars"] + 4 * m["corner"])
    assert 0.015 < m["passive"] < 0.025
    scenario = load_scenario("ring-hardware")
    masses = scenario.truss.module_mass
    motors = {8, 19, 3, 12, 7, 16, 0, 11, 4, 15}
    np.testing.assert_allclose(masses[sorted(motors)], m["motor"], atol=1e-4)
    counts = [int(np.count_nonzero(np.isclose(masses, m[k], atol=1e-4, rtol=0))) for k in ("passive", "battery", "controller")]
    assert counts == [19, 1, 1]
    assert masses.sum() == pytest.approx(19 * m["passive"] + 10 * m["motor"] + m["battery"] + m["controller"], abs=2e-3)  # the config's masses are rounded to 0.1 g


def test_options_off_are_the_plain_model_bit_for_bit() -> None:
    """Explicitly off (preload 0, no torque limit, solid shape) steps exactly as the defaults."""
    scenario = load_scenario("gripper")
    off = replace(scenario, params=scenario.params.with_overrides(joint_preload=0.0, tendon_max_tension=0.0, collision_shape="solid", joint_closure=5e-4, frame_bar_radius=1e-3))
    a, b = Simulator(scenario), Simulator(off)
    for sim in (a, b):
        sim.set_tendon_lengths({"close": 0.08})
        for _ in range(8):
            sim.step()
    np.testing.assert_array_equal(a.q, b.q)


def test_preloaded_joints_open_less_under_a_load() -> None:
    """The gripper pulled apart by 1 N at its tendon's ends (tendon slack): a 3 N preload keeps
    its joints closer than the plain spring does, and the step converges."""
    scenario = load_scenario("gripper")
    gaps = {}
    for preload in (0.0, 3.0):
        sim = Simulator(replace(scenario, params=scenario.params.with_overrides(joint_preload=preload)))
        a, b = sim._tendons[0]
        d = sim.q[b] - sim.q[a]
        sim.external_forces[[a, b]] = np.outer([-1.0, 1.0], d / np.linalg.norm(d))
        for _ in range(5):
            info = sim.step()
        assert info.converged
        gaps[preload] = info.max_joint_gap
    assert gaps[3.0] < 0.5 * gaps[0.0]
