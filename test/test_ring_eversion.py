"""The 31-module ring's eversion mechanism (docs/geometry.md, paper Sec. V-C).

The note establishes, for the ring assembled from the equal four-bar helix on a 3-lobed torus
curve: spring energy 3.69e-4 (side 1, edges 100, joints 0.14), mean radius 1.96 s, and a full
spring Hessian whose 7th eigenvalue is ≈ 0 (2.9e-11; the 8th 7.0e-5): an exact mechanism, the
eversion. These tests re-derive that for ``geometry.ring_vertices`` with an independent Hessian
(central differences of the analytic gradient, no clipping of compressed edges), then drive
the mechanism in the full simulator (gravity, ground, friction, self-collision on) with a
uniform couple about the mean circle and check that the ring turns inside out and comes back
to its own shape with the same labels after 360°.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from trussbot_core import config, geometry, scenarios, springs, topology
from trussbot_core.integrator import Simulator

N = 31
K_EDGE, K_JOINT = 100.0, 0.14  # the paper's values, side-1 units


@pytest.fixture(scope="module")
def unit_ring() -> tuple[topology.Truss, np.ndarray]:
    return topology.ring(N, 1.0), geometry.ring_vertices(N, 1.0)


def _finite_difference_hessian(truss: topology.Truss, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """(3V, 3V) Hessian of the spring energy by central differences of its gradient."""
    x = q.ravel()
    cols = []
    for i in range(x.size):
        d = np.zeros_like(x)
        d[i] = h
        g_plus = springs.spring_energy(truss, (x + d).reshape(-1, 3), K_EDGE, K_JOINT)[1].ravel()
        g_minus = springs.spring_energy(truss, (x - d).reshape(-1, 3), K_EDGE, K_JOINT)[1].ravel()
        cols.append((g_plus - g_minus) / (2 * h))
    hess = np.array(cols).T
    return np.asarray(0.5 * (hess + hess.T))


def test_ring_is_the_notes_ring(unit_ring: tuple[topology.Truss, np.ndarray]) -> None:
    truss, q = unit_ring
    energy, _ = springs.spring_energy(truss, q, K_EDGE, K_JOINT)
    assert energy == pytest.approx(3.69e-4, rel=5e-3)
    flat = geometry.place_on_ground(q)  # the ring's mean plane horizontal
    centroids = geometry.module_centroids(flat)
    radius = np.linalg.norm(centroids[:, :2] - centroids[:, :2].mean(axis=0), axis=1).mean()
    assert radius == pytest.approx(1.96, abs=0.01)
    # "its truss axis winds 3 times around the mean circle": the axis (midpoints of consecutive
    # module centroids) seen in the ring's cross-section turns through 3 full turns
    axis = 0.5 * (centroids + np.roll(centroids, -1, axis=0))
    rho = np.linalg.norm(axis[:, :2] - axis[:, :2].mean(axis=0), axis=1)
    angle = np.arctan2(axis[:, 2] - axis[:, 2].mean(), rho - rho.mean())
    winding = np.sum(np.diff(np.unwrap(np.append(angle, angle[0])))) / (2 * np.pi)
    assert abs(winding) == pytest.approx(3.0, abs=1e-9)


def test_ring_has_an_exact_mechanism(unit_ring: tuple[topology.Truss, np.ndarray]) -> None:
    truss, q = unit_ring
    eig = np.linalg.eigvalsh(_finite_difference_hessian(truss, q))
    assert np.all(np.abs(eig[:6]) < 1e-7), "six rigid-body modes"
    # the 7th: zero to the accuracy of the relaxation and the difference quotient (the rigid
    # modes read ~1e-11 here), six orders of magnitude below the 8th (docs/geometry.md: ~3e-11 against 7e-5)
    assert abs(eig[6]) < 1e-10
    assert eig[7] == pytest.approx(7.0e-5, rel=0.05)


def test_eversion_couple_is_a_pure_couple_about_the_mean_circle() -> None:
    q = geometry.place_on_ground(geometry.ring_vertices(N, 0.0575))
    forces = scenarios.eversion_couple(q, 0.03).reshape(N, 4, 3)
    m = q.reshape(N, 4, 3)
    centroid = m.mean(axis=1)
    np.testing.assert_allclose(forces.sum(axis=1), 0.0, atol=1e-15)  # no net force per module
    moment = np.cross(m - centroid[:, None, :], forces).sum(axis=1)
    radial = centroid[:, :2] - centroid[:, :2].mean(axis=0)
    tangent = np.stack([-radial[:, 1], radial[:, 0], np.zeros(N)], axis=1) / np.linalg.norm(radial, axis=1)[:, None]
    # τ along the tangent; off-axis parts only from the relaxed modules' edge strain (2e-5: the
    # vertex inertia is isotropic for an exactly regular tetrahedron)
    np.testing.assert_allclose(moment, 0.03 * tangent, rtol=0, atol=1e-4 * 0.03)


def test_uniform_couple_everts_the_ring_with_everything_on() -> None:
    """Gravity (9.81 mm/s², the paper's reading: docs/ring-weight.md), ground, friction and
    solid-tetrahedron self-collision on: a couple of 0.05 N·m per module about the mean circle,
    paced by a drag along its own pattern (``drive_with_couple``), turns every module inside out,
    and after one full turn the ring is back in its own shape, same labels (it is a mechanism,
    not a sequence of collapses). At real gravity the same couple turns it 151° in 300 steps (docs/ring-weight.md)."""
    base = config.load_scenario("ring-mm-gravity")
    params = base.params.with_overrides(self_collision=True, ground=True, friction=True)
    sim = Simulator(dataclasses.replace(base, truss=base.truss.with_tendons(()), gait=None, params=params))
    qs, infos = scenarios.drive_with_couple(sim, 0.05, 360)
    assert all(info.min_collision_distance >= 0.0 or info.collision_pairs == 0 for info in infos)
    turned = np.degrees(scenarios.all_edge_angle_series(qs))
    turned -= turned[0]
    mean = turned.mean(axis=1)
    assert abs(mean[-1]) > 420.0, "the ring turns more than once inside out"
    # compare two loaded states one full turn apart (the couple itself opens the joints by
    # ~15 mm, so the unloaded start is not the reference)
    a = int(np.argmin(np.abs(np.abs(mean) - 60.0)))
    b = int(np.argmin(np.abs(np.abs(mean) - 420.0)))
    assert np.ptp(turned[b] - turned[a]) < 30.0, "every module turns with the others (uniform eversion)"
    half = int(np.argmin(np.abs(np.abs(mean) - 240.0)))

    def shape_distance(i: int, j: int) -> float:
        rot, shift = geometry.rigid_transform(qs[i], qs[j])
        return float(np.sqrt(np.mean(np.sum((qs[i] @ rot.T + shift - qs[j]) ** 2, axis=1))))

    rms, rms_half = shape_distance(b, a), shape_distance(half, a)
    print(f"mean turn {mean[-1]:.1f} deg in {len(qs) - 1} steps; steps {a} -> {b} (one turn): spread {np.ptp(turned[b] - turned[a]):.1f} deg, shape rms {1e3 * rms:.2f} mm (half a turn: {1e3 * rms_half:.2f} mm)")
    assert rms < 0.25 * rms_half, "one turn later the ring is back in its own shape, same labels"
