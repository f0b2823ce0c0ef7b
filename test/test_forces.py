"""Force functions (paper eq. 7, 12–15) against hand computations."""

from __future__ import annotations

import numpy as np
import pytest

from trussbot_core.barrier import barrier_with_derivative, clamped_barrier_with_derivative
from trussbot_core.forces import coulomb_friction, gravity_forces, ground_contact, tendon_forces


def test_slack_tendon_exerts_nothing() -> None:
    q = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]])
    res = tendon_forces(q, np.array([[0, 1]]), np.array([0.1 + 1e-9]), gamma_t=5e4)
    assert np.all(res.forces == 0.0)
    assert res.tensions[0] == 0.0
    assert res.lengths[0] == pytest.approx(0.1)


def test_taut_tendon_pulls_ends_together_with_its_stiffness() -> None:
    rng = np.random.default_rng(3)
    q = rng.normal(size=(5, 3))
    pairs = np.array([[0, 3], [1, 4]])
    lengths = np.linalg.norm(q[pairs[:, 1]] - q[pairs[:, 0]], axis=1)
    max_lengths = lengths - np.array([0.01, 0.02])
    res = tendon_forces(q, pairs, max_lengths, gamma_t=5e4)
    np.testing.assert_allclose(res.tensions, 5e4 * np.array([0.01, 0.02]))
    u = (q[3] - q[0]) / lengths[0]
    np.testing.assert_allclose(res.forces[0], 5e4 * 0.01 * u)  # towards the other end
    np.testing.assert_allclose(res.forces.sum(axis=0), 0.0, atol=1e-9)  # internal force
    assert np.all(res.forces[2] == 0.0)


def test_gravity_splits_each_module_weight_over_its_corners() -> None:
    masses = np.array([0.025, 0.05])
    f = gravity_forces(masses, 9.81)
    assert f.shape == (8, 3)
    np.testing.assert_allclose(f[:4, 2].sum(), -0.025 * 9.81)
    np.testing.assert_allclose(f[4:, 2], -0.05 * 9.81 / 4)
    assert np.all(f[:, :2] == 0.0)


def test_ground_barrier_is_repulsive_and_grows_towards_the_plane() -> None:
    z = np.array([5e-3, 2e-3, 1.5e-3, 1e-3, 0.5e-3, 0.1e-3])
    q = np.column_stack([np.zeros_like(z), np.zeros_like(z), z])
    g = ground_contact(q, gamma_n=0.7, d_min=0.0, d_max=2e-3)
    assert g.normal[0] == 0.0 and g.normal[1] == 0.0  # beyond / at d_max
    assert np.all(np.diff(g.normal[1:]) > 0)  # increases as the vertex sinks
    assert g.normal[3] == pytest.approx(0.7 * ((2e-3 - 1e-3) / 1e-3) ** 2)
    assert np.all(g.stiffness >= 0.0)
    assert list(g.in_contact) == [False, False, True, True, True, True]


def test_friction_sticks_below_mu_n_and_opposes_sliding_above() -> None:
    normal = np.array([1.0, 1.0, 0.0])
    holding = np.array([[0.1, 0.0, 0.0], [0.0, -0.5, 0.3], [1.0, 0.0, 0.0]])
    friction, stick = coulomb_friction(holding, normal, mu=0.15)
    assert list(stick) == [True, False, False]
    np.testing.assert_allclose(friction[0], [0.1, 0.0, 0.0])  # static: exactly what holds it
    np.testing.assert_allclose(friction[1], [0.0, -0.15, 0.0])  # kinetic: μ|N| along the hold
    assert np.all(friction[2] == 0.0)  # no normal force, no friction


# ---------------------------------------------------------------------------------------------
# the per-step fast formulations against the straightforward ones


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal bit for bit up to the sign of zero (NaN equal to NaN)."""
    return a.shape == b.shape and bool(np.all((a == b) | (np.isnan(a) & np.isnan(b))))


@pytest.mark.parametrize("seed", range(20))
def test_tendon_forces_equal_the_scatter_over_taut_tendons(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = rng.normal(scale=0.05, size=(12, 3))
    pairs = rng.integers(0, 12, size=(9, 2))  # ends shared by several tendons
    pairs[0, 1] = pairs[0, 0]  # a zero-length tendon: direction 0, never taut
    lengths = np.linalg.norm(q[pairs[:, 1]] - q[pairs[:, 0]], axis=1)
    max_lengths = lengths * rng.uniform(0.8, 1.2, size=len(pairs))
    res = tendon_forces(q, pairs, max_lengths, gamma_t=5e4)
    assert _same(res.lengths, lengths)
    directions = (q[pairs[:, 1]] - q[pairs[:, 0]]) / np.maximum(lengths, 1e-15)[:, None]
    assert _same(res.directions, directions)
    tensions = 5e4 * np.maximum(lengths - max_lengths, 0.0)
    assert _same(res.tensions, tensions)
    forces = np.zeros_like(q)
    taut = np.flatnonzero(tensions > 0.0)
    f = tensions[taut, None] * directions[taut]
    np.add.at(forces, pairs[taut].T.ravel(), np.concatenate([f, -f]))
    assert _same(res.forces, forces)


def test_no_tendons() -> None:
    res = tendon_forces(np.ones((4, 3)), np.zeros((0, 2), dtype=int), np.zeros(0), gamma_t=5e4)
    assert res.forces.shape == (4, 3) and np.all(res.forces == 0.0)
    assert res.tensions.shape == res.lengths.shape == (0,) and res.directions.shape == (0, 3)


@pytest.mark.parametrize(("d_min", "d_max", "beta_max"), [(0.0, 2e-3, 1e4), (-1e-3, 5e-3, 1e4), (1e-4, 3e-4, 25.0), (0.0, 1.0, 1e8)])
def test_clamped_barrier_equals_the_collision_barrier(d_min: float, d_max: float, beta_max: float) -> None:
    """Every height, in range, capped, beyond, at the bounds, infinite or NaN: the same bits."""
    rng = np.random.default_rng(5)
    span = d_max - d_min
    cap = span / (1.0 + np.sqrt(beta_max))  # the gap where β reaches β_max
    special = [d_min, d_max, d_min + cap, d_min + 0.25 * cap, d_min - 1.0, np.nextafter(d_min, np.inf),
               np.nextafter(d_max, -np.inf), np.inf, -np.inf, np.nan]
    d = np.concatenate([
        rng.uniform(d_min - 0.2 * span, d_max + 0.2 * span, 2000),
        d_min + cap * rng.uniform(0.0, 2.0, 2000),
        np.array(special),
    ])
    beta, slope = clamped_barrier_with_derivative(d, d_min, d_max, beta_max)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        ref_beta, ref_slope = barrier_with_derivative(d, d_min, d_max, beta_max)
    assert _same(beta, ref_beta) and _same(slope, ref_slope)


def test_clamped_barrier_rejects_an_empty_range() -> None:
    with pytest.raises(ValueError):
        clamped_barrier_with_derivative(np.zeros(3), 2e-3, 2e-3)


def test_ground_contact_is_the_clamped_barrier_at_the_heights() -> None:
    rng = np.random.default_rng(6)
    q = rng.uniform(-1e-3, 4e-3, (300, 3))
    g = ground_contact(q, 30.0, 0.0, 2e-3, height=5e-4)
    beta, slope = barrier_with_derivative(q[:, 2] - 5e-4, 0.0, 2e-3)
    assert _same(g.normal, 30.0 * beta) and _same(g.stiffness, -30.0 * slope)
    assert np.array_equal(g.in_contact, beta > 0.0) and np.array_equal(g.heights, q[:, 2] - 5e-4)


@pytest.mark.parametrize("seed", range(20))
def test_friction_equals_the_selection_formula(seed: int) -> None:
    """Sticking, slipping, off the ground, zero and exactly-at-the-limit holds: the same bits
    as selecting f_t, the capped f_t or 0 per vertex."""
    rng = np.random.default_rng(seed)
    n, mu = 200, 0.15
    normal = np.where(rng.random(n) < 0.6, rng.uniform(0.0, 2.0, n), rng.choice([0.0, -1.0], n))
    holding = rng.normal(scale=rng.choice([1e-3, 0.1, 1.0]), size=(n, 3))
    holding[rng.random(n) < 0.1, :2] = 0.0
    edge = rng.random(n) < 0.1  # |f_t| = μ|N| exactly, as far as the rounding goes
    holding[edge, :2] = [mu, 0.0]
    normal[edge] = 1.0
    friction, stick = coulomb_friction(holding, normal, mu)
    f_t = holding.copy()
    f_t[:, 2] = 0.0
    limit = mu * np.abs(normal)
    magnitude = np.linalg.norm(f_t, axis=1)
    ref_stick = (normal > 0.0) & (magnitude <= limit)
    slip = (normal > 0.0) & ~ref_stick
    capped = f_t * (limit / np.maximum(magnitude, 1e-300))[:, None]
    ref = np.where(ref_stick[:, None], f_t, np.where(slip[:, None], capped, 0.0))
    assert np.array_equal(stick, ref_stick)
    assert _same(friction, ref)
