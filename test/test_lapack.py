"""trussbot_core.lapack: LAPACK and BLAS from compiled code are scipy's own routines, so they give
what scipy's wrappers (and numpy's product with a transpose) give, to the bit."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import lapack as scipy_lapack

from trussbot_core import lapack


def _spd(rng: np.random.Generator, n: int) -> np.ndarray:
    m = rng.normal(size=(n, n))
    return m @ m.T + n * np.eye(n)


@pytest.mark.parametrize("upper", [True, False])
def test_potrf_is_scipys(upper: bool) -> None:
    rng = np.random.default_rng(2)
    a = _spd(rng, 7)
    expected, info = scipy_lapack.dpotrf(a, lower=0 if upper else 1, clean=0)
    ours = np.asfortranarray(a).copy(order="F")
    assert info == 0 and lapack.potrf(ours, upper) == 0
    assert np.array_equal(ours, expected)
    assert lapack.potrf(np.asfortranarray(-a).copy(order="F"), upper) == 1


def test_gesv_is_scipys() -> None:
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(6, 6)), rng.normal(size=(6, 4))
    _, _, expected, info = scipy_lapack.dgesv(a, b)
    matrix, rhs = np.asfortranarray(a).copy(order="F"), np.asfortranarray(b).copy(order="F")
    assert info == 0 and lapack.gesv(matrix, rhs) == 0
    assert np.array_equal(rhs, expected)
    assert lapack.gesv(np.zeros((3, 3), order="F"), np.ones((3, 1), order="F")) > 0  # singular


@pytest.mark.parametrize("shape", [(6, 186), (1, 30), (9, 7), (0, 5)])
def test_syrk_gram_is_numpys_product_with_its_transpose(shape: tuple[int, int]) -> None:
    rng = np.random.default_rng(4)
    for _ in range(20):
        rows = rng.normal(size=shape) * rng.uniform(1e-3, 1e3)
        assert np.array_equal(lapack.syrk_gram(rows), rows @ rows.T)
