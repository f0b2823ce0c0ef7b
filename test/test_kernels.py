"""The row-wise kernels give the bits of the numpy forms they replace."""

from __future__ import annotations

import numpy as np
import pytest

from trussbot_core.kernels import cross, norms


@pytest.mark.parametrize("shape", [(0, 3), (1, 3), (5, 3), (124, 3), (7, 2), (16, 4, 4, 3), (300, 6, 3)])
def test_norms_are_np_linalg_norm_bit_for_bit(shape: tuple[int, ...]) -> None:
    rng = np.random.default_rng(len(shape) + shape[0])
    a = rng.normal(size=shape) * rng.uniform(1e-9, 1e3, size=(*shape[:-1], 1))
    np.testing.assert_array_equal(norms(a), np.linalg.norm(a, axis=-1))


@pytest.mark.parametrize(("shape_a", "shape_b"), [((0, 3), (0, 3)), ((5, 3), (5, 3)), ((124, 3), (124, 3)), ((35, 6, 1, 3), (35, 1, 6, 3)), ((3,), (9, 3))])
def test_cross_is_np_cross_bit_for_bit(shape_a: tuple[int, ...], shape_b: tuple[int, ...]) -> None:
    rng = np.random.default_rng(shape_b[0])
    a, b = rng.normal(size=shape_a), rng.normal(size=shape_b) * 1e-3
    np.testing.assert_array_equal(cross(a, b), np.cross(a, b))

