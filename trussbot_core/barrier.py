"""The repulsive barrier β(d) that keeps solids apart: pairs of modules (eq. 8–11) and the
ground (eq. 13) use the same one, its derivative (for the step's stiffness) and its potential
Φ (for the line search). Distances in metres; β is dimensionless (force = γ·β).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

DEFAULT_BETA_MAX = 1.0e4
"""Cap of the dimensionless barrier, reached at d − d_min = (d_max − d_min)/101."""

__all__ = [
    "DEFAULT_BETA_MAX",
    "barrier",
    "barrier_derivative",
    "barrier_open",
    "barrier_potential",
    "barrier_with_derivative",
    "check_range",
    "clamped_barrier_with_derivative",
]


def check_range(d_min: float, d_max: float) -> None:
    """ValueError unless d_max > d_min."""
    if not d_max > d_min:
        raise ValueError(f"need d_max > d_min, got d_min={d_min}, d_max={d_max}")


def barrier(
    d: ArrayLike, d_min: float, d_max: float, beta_max: float = DEFAULT_BETA_MAX
) -> np.ndarray:
    """Dimensionless repulsive barrier β(d), elementwise; force magnitude = γ·β(d) N.

    β(d) = ((d_max − d)/(d − d_min))² for d_min < d < d_max, 0 for d ≥ d_max, capped at
    ``beta_max`` (and equal to it for d ≤ d_min). Distances in metres (any array shape).

    Why this one: it keeps the paper's squared-ratio form, is zero *with zero slope* at d_max (C¹:
    no force jump when a pair enters the range), equals 1 at mid-range, increases monotonically as
    d decreases and diverges like (d − d_min)⁻², so any bounded load (50 N tendons against
    γ_β = 1 N) is balanced at a finite gap. An IPC-style log barrier diverges only
    logarithmically: balancing 50 N with γ = 1 N needs (d − d_min)/(d_max − d_min) ≈ e⁻⁵⁰, i.e.
    interpenetration in practice. The same β serves the ground contact (eq. 13) with γ_n.
    """
    check_range(d_min, d_max)
    x = np.asarray(d, dtype=float)
    gap = x - d_min
    out = np.zeros_like(x)
    inside = (gap > 0.0) & (x < d_max)
    ratio = (d_max - x[inside]) / gap[inside]
    out[inside] = np.minimum(ratio * ratio, beta_max)
    out[~(gap > 0.0) & ~np.isnan(x)] = beta_max
    return out


def barrier_derivative(
    d: ArrayLike, d_min: float, d_max: float, beta_max: float = DEFAULT_BETA_MAX
) -> np.ndarray:
    """dβ/dd (1/m), elementwise, of :func:`barrier` (≤ 0; finite everywhere).

    −2 (d_max − d)(d_max − d_min)/(d − d_min)³ in the uncapped range, 0 at and beyond d_max, and 0
    where β is capped (d − d_min ≤ (d_max − d_min)/(1 + √β_max), including penetration).
    """
    check_range(d_min, d_max)
    x = np.asarray(d, dtype=float)
    gap = x - d_min
    out = np.zeros_like(x)
    inside = (gap > 0.0) & (x < d_max)
    g = gap[inside]
    ratio = (d_max - x[inside]) / g
    val = -2.0 * ratio * (d_max - d_min) / (g * g)
    out[inside] = np.where(ratio * ratio < beta_max, val, 0.0)
    return out


def barrier_with_derivative(
    d: np.ndarray, d_min: float, d_max: float, beta_max: float = DEFAULT_BETA_MAX
) -> tuple[np.ndarray, np.ndarray]:
    """(:func:`barrier`, :func:`barrier_derivative`) of ``d`` in one pass (same values, same
    bits), for float arrays ``d`` (m) evaluated at every step (the ground at every vertex)."""
    check_range(d_min, d_max)
    gap = d - d_min
    beta = np.zeros_like(d)
    slope = np.zeros_like(d)
    touching = gap > 0.0
    inside = np.flatnonzero(touching & (d < d_max))
    if len(inside):
        beta[inside], slope[inside] = barrier_open(d[inside], d_min, d_max, beta_max)
    beta[~touching & ~np.isnan(d)] = beta_max
    return beta, slope


def clamped_barrier_with_derivative(
    d: np.ndarray, d_min: float, d_max: float, beta_max: float = DEFAULT_BETA_MAX
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`barrier_with_derivative` (β, dβ/dd in 1/m) of float distances ``d`` (any shape), m,
    the same values bit for bit (up to the sign of zero slopes), in about half the numpy calls
    (it runs at every vertex of every Newton iterate).

    Every entry goes through the formula (:func:`barrier_open`) at a clamped distance instead
    of selecting the ones in range: distances ≥ d_max (and NaN) are clamped to d_max, where
    β = 0 with zero slope; distances below d_min + g_cap/4, g_cap = (d_max − d_min)/(1 + √β_max)
    the gap where the cap starts, to that distance, deep inside the capped range, where
    β = β_max with zero slope as at and below d_min. Distances in between are their own.
    """
    check_range(d_min, d_max)
    lowest = d_min + 0.25 * (d_max - d_min) / (1.0 + math.sqrt(beta_max))
    return barrier_open(np.maximum(np.fmin(d, d_max), lowest), d_min, d_max, beta_max)


def barrier_open(
    d: np.ndarray, d_min: float, d_max: float, beta_max: float
) -> tuple[np.ndarray, np.ndarray]:
    """β and dβ/dd (1/m) of distances ``d`` (any shape), m, all in (d_min, d_max]: the rational
    barrier's formula, the one place every other barrier evaluation takes its bits from."""
    gap = d - d_min
    ratio = (d_max - d) / gap
    square = ratio * ratio
    # −2·ratio·(d_max − d_min)/gap², as ratio·(−2·(d_max − d_min))/gap²: the same rounding (−2· is exact)
    slope = np.where(square < beta_max, ratio * (-2.0 * (d_max - d_min)) / (gap * gap), 0.0)
    return np.minimum(square, beta_max), slope


def barrier_potential(d: np.ndarray, d_min: float, d_max: float, beta_max: float = DEFAULT_BETA_MAX) -> np.ndarray:
    """Φ(d) = ∫_d^{d_max} β(s) ds (m), elementwise, of :func:`barrier`: the energy whose negative
    derivative is the barrier (−dΦ/dd = β). With g = d − d_min and D = d_max − d_min,
    Φ = D²/g − 2D·ln(D/g) − g on the uncapped range, 0 at and beyond d_max, continued linearly
    (slope −β_max) below the gap g_cap = D/(1 + √β_max) where β is capped. The ground's energy
    in the step's line search (γ·Φ); the step computes it in ``compiled.ground_barrier``'s loop,
    which is tested against this form."""
    check_range(d_min, d_max)
    span = d_max - d_min
    g_cap = span / (1.0 + math.sqrt(beta_max))
    gap = np.minimum(np.asarray(d, dtype=float) - d_min, span)
    g = np.maximum(gap, g_cap)
    phi = span * span / g - 2.0 * span * np.log(span / g) - g
    return np.asarray(phi + beta_max * np.maximum(g_cap - gap, 0.0))
