"""The barrier β shared by module pairs and the ground: its shape, cap, derivative and potential."""

from __future__ import annotations

import numpy as np
import pytest

from trussbot_core.barrier import DEFAULT_BETA_MAX, barrier, barrier_derivative

D_MIN, D_MAX = 0.0, 2.0e-3


@pytest.mark.parametrize(("d_min", "d_max"), [(0.0, 2e-3), (5e-4, 3e-3)])
def test_barrier_shape(d_min: float, d_max: float) -> None:
    d = np.linspace(d_min, d_max, 2001)[1:-1]
    b = barrier(d, d_min, d_max)
    assert np.all(b > 0)
    assert np.all(np.diff(b) <= 0)  # increases as d decreases
    assert np.all(np.diff(b[b < DEFAULT_BETA_MAX]) < 0)  # strictly, below the cap
    assert barrier(0.5 * (d_min + d_max), d_min, d_max) == pytest.approx(1.0)
    far = np.array([d_max, d_max + 1e-9, 1.0, np.inf])
    np.testing.assert_array_equal(barrier(far, d_min, d_max), 0.0)
    np.testing.assert_array_equal(barrier_derivative(far, d_min, d_max), 0.0)
    # grows without bound until the cap, as d -> d_min
    near = d_min + (d_max - d_min) * np.array([1e-1, 1e-2, 1e-3])
    assert list(barrier(near, d_min, d_max)) == sorted(barrier(near, d_min, d_max))
    assert barrier(near[-1], d_min, d_max) == DEFAULT_BETA_MAX


def test_barrier_penetration_is_capped_and_finite() -> None:
    d = np.array([D_MIN, D_MIN - 1e-3, -1.0, -np.inf])
    np.testing.assert_array_equal(barrier(d, D_MIN, D_MAX), DEFAULT_BETA_MAX)
    np.testing.assert_array_equal(barrier(d, D_MIN, D_MAX, beta_max=50.0), 50.0)
    assert np.all(np.isfinite(barrier_derivative(d, D_MIN, D_MAX)))


def test_barrier_derivative_matches_finite_differences_and_is_c1_at_dmax() -> None:
    d = np.linspace(1e-4, D_MAX - 1e-6, 500)
    h = 1e-9
    fd = (barrier(d + h, D_MIN, D_MAX) - barrier(d - h, D_MIN, D_MAX)) / (2 * h)
    an = barrier_derivative(d, D_MIN, D_MAX)
    assert np.all(an <= 0) and np.all(np.isfinite(an))
    np.testing.assert_allclose(an, fd, rtol=1e-5, atol=1e-3)
    # zero slope at d_max: the derivative tends to 0 from below
    assert abs(barrier_derivative(D_MAX - 1e-9, D_MIN, D_MAX)) < 1e-2


def test_barrier_scalar_and_shape() -> None:
    assert float(barrier(1e-3, D_MIN, D_MAX)) == pytest.approx(1.0)
    assert barrier(np.zeros((3, 2)) + 1e-3, D_MIN, D_MAX).shape == (3, 2)
    with pytest.raises(ValueError):
        barrier(1.0, 2e-3, 1e-3)
