"""Rigid helix chain and prestressed ring (paper Sec. II; docs/geometry.md)."""

from __future__ import annotations

import numpy as np
import pytest

from trussbot_core import analysis, config, geometry, springs, topology
from trussbot_core.collision import SelfCollision
from trussbot_core.params import ModelParams
from trussbot_core.topology import HARDWARE_SIDE

S = HARDWARE_SIDE


@pytest.fixture(scope="module")
def ring31() -> tuple[topology.Truss, np.ndarray]:
    """The 31-module prestressed ring (relaxed once per process, ~5 s)."""
    return topology.ring(31, S), geometry.ring_vertices(31, S)


def _angle(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    cos = np.einsum("...i,...i", u, v) / (np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1))
    return np.asarray(np.arccos(np.clip(cos, -1.0, 1.0)))


def window_angles(q: np.ndarray) -> np.ndarray:
    """ψ_w of windows w = 0..N−4 from a vertex array: the angle at joint (w+1, v2) = (w+2, v1)
    between joints (w, v2) = (w+1, v1) and (w+2, v2) = (w+3, v1) (independent of chain_points)."""
    n = len(q) // 4
    w = np.arange(n - 3)
    centre = q[4 * (w + 1) + 2]
    return _angle(q[4 * w + 2] - centre, q[4 * (w + 2) + 2] - centre)


# ---------------------------------------------------------------------------------------------
# sphere construction


def test_sphere_intersections() -> None:
    rng = np.random.default_rng(1)
    p = rng.standard_normal((3, 3)) * 0.3
    roots = geometry.sphere_intersections(p[0], p[1], p[2], 1.0)
    assert roots.shape == (2, 3)
    for r in roots:
        assert np.allclose(np.linalg.norm(p - r, axis=1), 1.0, atol=1e-12)
    with pytest.raises(ValueError):
        geometry.sphere_intersections(p[0], p[1], p[2], 1e-3)
    with pytest.raises(ValueError, match="collinear"):
        geometry.sphere_intersections(np.zeros(3), np.ones(3), 2 * np.ones(3), 5.0)


# ---------------------------------------------------------------------------------------------
# the helix


@pytest.mark.parametrize("n", [4, 14, 40, 300])
def test_helix_modules_regular_and_joints_closed(n: int) -> None:
    q = geometry.helix_chain_vertices(n, S)
    truss = topology.chain(n, S)
    assert q.shape == (4 * n, 3)
    assert geometry.module_regularity_error(q, S) < 1e-9 * S
    assert geometry.connection_gaps(truss, q).max() < 1e-9 * S


def test_helix_one_turn_per_14_modules() -> None:
    q = geometry.helix_chain_vertices(30, S)
    for module in (0, 1, 7, 15):
        screw = geometry.screw_of(q, module)
        assert screw.modules_per_turn == pytest.approx(14.0, abs=1e-9)
    # independently of screw_of: module 14 is module 0 translated, not rotated
    rot, shift = geometry.rigid_transform(q[0:4], q[56:60])
    assert np.linalg.norm(rot - np.eye(3)) < 1e-9
    screw = geometry.screw_of(q, 0)
    assert np.linalg.norm(shift - 14 * screw.rise_per_module * screw.axis) < 1e-9 * S
    # and no earlier module is a pure translate of module 0
    for m in range(1, 14):
        rot_m, _ = geometry.rigid_transform(q[0:4], q[4 * m : 4 * m + 4])
        assert np.linalg.norm(rot_m - np.eye(3)) > 0.1


def test_helix_parameters_match_notes() -> None:
    """ψ_odd ≈ 31.42°, ψ_even ≈ 74.25°, twist 25.71° per module, rise ≈ 0.2175 s per module."""
    q = geometry.helix_chain_vertices(20, S)
    psi = np.degrees(window_angles(q))
    assert np.allclose(psi[0::2], psi[0], atol=1e-9)
    assert np.allclose(psi[1::2], psi[1], atol=1e-9)
    assert psi[0] == pytest.approx(31.42, abs=0.005)
    assert psi[1] == pytest.approx(74.25, abs=0.005)
    screw = geometry.screw_of(q, 0)
    assert np.degrees(screw.twist_per_module) == pytest.approx(360.0 / 14, abs=1e-9)
    assert np.degrees(screw.twist_per_module) == pytest.approx(25.71, abs=0.005)
    assert screw.rise_per_module / S == pytest.approx(0.2175, abs=5e-5)
    # chain_points' four_bar_angles agree with the vertex-array angles, one per complete window
    pts = geometry.chain_points(20, S, geometry._theta_for_psi(geometry._psi_for_turns_cached(14.0)))
    assert np.allclose(geometry.four_bar_angles(pts), window_angles(q), atol=1e-12)


@pytest.mark.parametrize("turns", [12.0, 17.5, 22.0])
def test_helix_family_modules_per_turn(turns: float) -> None:
    psi = geometry.psi_odd_for_modules_per_turn(turns)
    q = geometry.helix_chain_vertices(10, S, psi_odd=psi)
    assert geometry.screw_of(q, 0).modules_per_turn == pytest.approx(turns, abs=1e-8)
    assert window_angles(q)[0] == pytest.approx(psi, abs=1e-10)
    assert geometry.module_regularity_error(q, S) < 1e-9 * S


def test_equal_four_bar() -> None:
    psi = geometry.equal_four_bar_psi()
    q = geometry.helix_chain_vertices(10, S, psi_odd=psi)
    angles = window_angles(q)
    assert np.allclose(angles, psi, atol=1e-10)


def test_helix_align_puts_axis_on_x() -> None:
    q = geometry.helix_chain_vertices(28, S, align=True)
    assert np.allclose(q.mean(axis=0), 0.0, atol=1e-12)
    screw = geometry.screw_of(q, 0)
    assert abs(abs(screw.axis[0]) - 1.0) < 1e-9
    # one turn later the modules sit 14 rises further along x
    assert np.allclose(q[56:60] - q[0:4], [14 * screw.rise_per_module * np.sign(screw.axis[0]), 0, 0], atol=1e-9 * S)


def test_four_bar_mode_odd_even_windows() -> None:
    """In the four-bar mode odd windows move identically, even ones identically, oppositely,
    dψ_even/dψ_odd ≈ −0.625 at 14 per turn: from K's internal zero modes and from the helix family."""
    n = 12
    truss = topology.chain(n, S)
    q = geometry.helix_chain_vertices(n, S)
    p = ModelParams()
    modes = analysis.stiffness_modes(truss, q, p.k_edge, p.k_joint)
    assert modes.n_internal == 3
    h = 1e-7
    rates = []
    for u in modes.internal_modes.T:
        du = u.reshape(-1, 3) * S
        rates.append((window_angles(q + h * du) - window_angles(q - h * du)) / (2 * h))
    g = np.array(rates).T  # (windows, internal modes)
    sv = np.linalg.svd(g, compute_uv=False)
    assert sv[1] < 1e-6 * sv[0], "the end hinges leave every window angle unchanged: one four-bar mode"
    pattern = np.linalg.svd(g)[0][:, 0]
    pattern = pattern / pattern[0]
    assert np.allclose(pattern[0::2], 1.0, atol=1e-6)
    assert np.allclose(pattern[1::2], pattern[1], atol=1e-6)
    assert pattern[1] < 0
    assert pattern[1] == pytest.approx(-0.625, abs=1e-3)
    # the rigid helix family, differentiated along ψ_odd, is the same motion
    psi = geometry._psi_for_turns_cached(14.0)
    dpsi = 1e-6
    family = (window_angles(geometry.helix_chain_vertices(n, S, psi_odd=psi + dpsi)) - window_angles(geometry.helix_chain_vertices(n, S, psi_odd=psi - dpsi))) / (2 * dpsi)
    assert np.allclose(family[0::2], 1.0, atol=1e-6)
    assert family[1] == pytest.approx(pattern[1], abs=1e-5)


# ---------------------------------------------------------------------------------------------
# measurements


def test_measurements_on_a_perturbed_chain() -> None:
    truss = topology.chain(5, S)
    q = geometry.helix_chain_vertices(5, S)
    moved = q.copy()
    moved[4 * 2 + 1] += [1e-4, 0.0, 0.0]  # corner v1 of module 2: joined to (1, v2)
    assert geometry.connection_gaps(truss, moved).max() == pytest.approx(1e-4, rel=1e-9)
    assert 0 < geometry.module_regularity_error(moved, S) <= 1e-4 + 1e-15
    assert geometry.edge_lengths(q).shape == (5, 6)
    assert np.allclose(geometry.module_centroids(q), q.reshape(5, 4, 3).mean(axis=1))
    welded = analysis.welded(truss, moved)
    assert np.allclose(welded[4 * 2 + 1], welded[4 * 1 + 2])
    assert np.allclose(welded[4 * 2 + 1], q[4 * 2 + 1] + [5e-5, 0, 0])


# ---------------------------------------------------------------------------------------------
# the prestressed ring


def test_ring_joint_gaps_and_strain(ring31: tuple[topology.Truss, np.ndarray]) -> None:
    truss, q = ring31
    gaps = geometry.connection_gaps(truss, q)
    # docs/geometry.md: joint gaps under ~1 mm at s = 57.5 mm; the 3-lobed ring
    # (geometry.RING_STARTS[0]) measures 0.81 mm, rubber-band joints stretched by ~0.11 N
    assert gaps.max() < 1e-3, "joint gaps under a millimetre"
    assert gaps.min() > 0, "a closed ring is prestressed: no joint closes exactly"
    strain = np.abs(geometry.edge_lengths(q) - S) / S
    assert strain.max() < 1e-4


def test_ring_is_relaxed(ring31: tuple[topology.Truss, np.ndarray]) -> None:
    truss, q = ring31
    p = ModelParams()
    _, grad = springs.spring_energy(truss, q, p.k_edge, p.k_joint)
    # config relaxes to a largest vertex force of 1e-6 k_joint s (side-1 units), i.e. ~8e-6 N here
    assert np.abs(grad).max() < 1e-6 * p.k_joint * S * 1.01
    # the residual joint forces, k_joint·gap, dominate it by orders of magnitude
    assert p.k_joint * geometry.connection_gaps(truss, q).max() > 1e3 * np.abs(grad).max()


def test_ring_modules_do_not_interpenetrate(ring31: tuple[topology.Truss, np.ndarray]) -> None:
    truss, q = ring31
    detector = SelfCollision(truss.n_modules, truss.connected_module_pairs(), d_min=0.0, d_max=0.25 * S, backend="numpy")
    assert detector.detect(q).min_distance > -2e-4


def test_the_ring_is_relaxed_with_the_configurations_own_stiffness() -> None:
    """The prestress is held by the joints (their gaps barely change with the stiffness), the
    edges strain by force / k_edge, force ∝ k_joint·gap: the edge strain scales with the ratio."""
    truss = topology.ring(31, 1.0)
    soft = geometry.ring_vertices(31, 1.0)
    stiff = geometry.ring_vertices(31, 1.0, k_joint=10 * ModelParams().k_joint)
    ratio = geometry.module_regularity_error(stiff, 1.0) / geometry.module_regularity_error(soft, 1.0)
    assert ratio == pytest.approx(10.0, rel=0.05)
    assert geometry.connection_gaps(truss, stiff).max() == pytest.approx(geometry.connection_gaps(truss, soft).max(), rel=0.05)
    sc = config.scenario_from_dict({"truss": {"builder": "ring"}, "params": {"k_joint": 1400.0}, "placement": {"ground": False}})
    assert np.allclose(sc.q0, stiff * sc.truss.side)
