"""The step's inner loops compiled to machine code (numba): the forces, moves and matrix
assembly that every Newton iterate evaluates.

On the small arrays of one step (a few hundred vertices) numpy spends its time dispatching
calls, not computing. Each kernel here is one loop over the vertices, tendons, pairs or
modules that computes what its numpy form computes (named in its docstring; test/test_compiled.py
compares the two, bench/bench_compiled.py times them): the same formulas, so forces agree to the
bit where no sum is reordered and to round-off where one is (energies, matrix products). Units
and shapes as in the numpy forms: m, N, N/m, J; vertices (V, 3).

Compiled on first use and cached on disk next to this file (numba's ``cache=True``; a
read-only install caches in the user's cache directory instead); scripts/setup.sh fills the
cache, so that processes load the kernels instead of compiling them (docs/performance.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar, cast

import llvmlite.ir
import numba
import numba.extending
import numpy as np

from . import lapack
from .forces import TENSION_KNEE

__all__ = [
    "add_planar_blocks",
    "add_rank_one",
    "add_split_rank_one",
    "all_finite",
    "anchored_friction",
    "assemble_band",
    "band_cholesky",
    "band_preload",
    "banded_cholesky",
    "banded_forward",
    "banded_solve",
    "barrier_pushes",
    "centroid_axis_gaps",
    "close_pairs",
    "collision_step_fraction",
    "constant_loads",
    "geometric_stiffness",
    "ground_barrier",
    "ground_barrier_into",
    "joint_springs",
    "largest_row_norm",
    "open_barrier_contacts",
    "pair_direction_rows",
    "polar_extrapolation",
    "polar_move",
    "quadratic_extrapolation",
    "rigid_frame",
    "scatter_reduced_blocks",
    "sliding_back",
    "smallest",
    "split_far_pairs",
    "state_extent",
    "stretched_slack",
    "summed_constant_loads",
    "taut_tendon_blocks",
    "tendon_pull",
    "vertex_direction_rows",
    "viscous_drag",
]

_F = TypeVar("_F", bound=Callable[..., Any])


def _compiled(function: _F) -> _F:
    """``function`` compiled in nopython mode, cached on disk, IEEE arithmetic (no fastmath:
    the order of every operation is the source's)."""
    return cast(_F, numba.njit(cache=True, nogil=True)(function))


def _inlined(function: _F) -> _F:
    """:func:`_compiled`, and inlined into its compiled callers (numba's ``inline="always"``):
    a few multiply-adds the assembly's innermost loops call."""
    return cast(_F, numba.njit(cache=True, nogil=True, inline="always")(function))


@_compiled
def _open_barrier(d: float, d_min: float, d_max: float, beta_max: float) -> tuple[float, float]:
    """β and dβ/dd (1/m) of one distance ``d`` in (d_min, d_max], m: ``barrier.barrier_open``'s
    formula and rounding, capped at ``beta_max`` (slope 0 there)."""
    gap = d - d_min
    ratio = (d_max - d) / gap
    square = ratio * ratio
    slope = ratio * (-2.0 * (d_max - d_min)) / (gap * gap) if square < beta_max else 0.0
    return min(square, beta_max), slope


@_compiled
def ground_barrier(q: np.ndarray, height: float, gamma_n: float, d_min: float, d_max: float, beta_max: float) -> tuple[np.ndarray, np.ndarray, float]:
    """The ground's barrier at every vertex of ``q`` (V, 3) m: normal force N = γ_n·β(z −
    height) (V,) N, its stiffness −dN/dz (V,) N/m and the energy γ_n·ΣΦ (J):
    ``forces.ground_contact`` (its clamped β) and ``barrier.barrier_potential``."""
    n = q.shape[0]
    normal = np.empty(n)
    stiffness = np.empty(n)
    span = d_max - d_min
    g_cap = span / (1.0 + math.sqrt(beta_max))
    lowest = d_min + 0.25 * span / (1.0 + math.sqrt(beta_max))
    energy = 0.0
    for v in range(n):
        d = q[v, 2] - height
        c = d if d < d_max else d_max  # np.fmin(d, d_max): NaN goes to d_max
        c = max(c, lowest)
        beta, slope = _open_barrier(c, d_min, d_max, beta_max)
        normal[v] = gamma_n * beta
        stiffness[v] = -gamma_n * slope
        open_gap = min(d - d_min, span)
        g = max(open_gap, g_cap)
        phi = span * span / g - 2.0 * span * math.log(span / g) - g
        energy += phi + beta_max * max(g_cap - open_gap, 0.0)
    return normal, stiffness, gamma_n * energy


@_compiled
def ground_barrier_into(q: np.ndarray, height: float, gamma_n: float, d_min: float, d_max: float, beta_max: float, total: np.ndarray) -> tuple[np.ndarray, float]:
    """:func:`ground_barrier` with its normal forces added into ``total`` (V, 3) N along z
    (``total[:, 2] += normal``, vertex by vertex); returns the stiffness (V,) N/m and energy J."""
    normal, stiffness, energy = ground_barrier(q, height, gamma_n, d_min, d_max, beta_max)
    for v in range(q.shape[0]):
        total[v, 2] += normal[v]
    return stiffness, energy


@_compiled
def _saturation(stretch: float, gamma_t: float, max_tension: float) -> tuple[float, float, float]:
    """Tension T (N), its slope dT/de (N/m) and energy (J) of one tendon stretched by
    ``stretch`` e ≥ 0 (m): γ_t·e, or with a torque limit ``max_tension`` > 0 its smooth
    saturation above the knee (``forces.saturated_tension``'s formulas, one tendon)."""
    if max_tension > 0.0:
        knee = TENSION_KNEE * max_tension
        c = max_tension - knee
        e1 = knee / gamma_t
        if stretch > e1:
            over = stretch - e1
            decay = math.exp(-gamma_t * over / c)
            energy = 0.5 * gamma_t * e1 * e1 + (max_tension * over - (c * c / gamma_t) * (1.0 - decay))
            return max_tension - c * decay, gamma_t * decay, energy
    return gamma_t * stretch, gamma_t, 0.5 * gamma_t * stretch * stretch


@_compiled
def tendon_pull(
    q: np.ndarray, pairs: np.ndarray, max_lengths: np.ndarray, gamma_t: float, max_tension: float, total: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """One-sided tendons (eq. 7) between vertex ``pairs`` (T, 2), torque-limited above
    ``max_tension`` N (0: linear): forces (V, 3) N (also added into ``total``), tensions (T,) N,
    lengths L (T,) m, unit directions a → b (T, 3) and the energy J: ``forces.tendon_forces``,
    its forces to the bit on the linear branch."""
    n_t = pairs.shape[0]
    forces = np.zeros(q.shape)
    tensions = np.empty(n_t)
    lengths = np.empty(n_t)
    directions = np.empty((n_t, 3))
    pulls = np.empty((n_t, 3))
    energy = 0.0
    for t in range(n_t):
        a, b = pairs[t, 0], pairs[t, 1]
        d0, d1, d2 = q[b, 0] - q[a, 0], q[b, 1] - q[a, 1], q[b, 2] - q[a, 2]
        length = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        scale = max(length, 1e-15)
        directions[t, 0], directions[t, 1], directions[t, 2] = d0 / scale, d1 / scale, d2 / scale
        tension, _, work = _saturation(max(length - max_lengths[t], 0.0), gamma_t, max_tension)
        tensions[t] = tension
        lengths[t] = length
        energy += work
        for c in range(3):
            pulls[t, c] = tension * directions[t, c]
    for t in range(n_t):  # np.add.at's order: the a ends, then the b ends
        for c in range(3):
            forces[pairs[t, 0], c] += pulls[t, c]
    for t in range(n_t):
        for c in range(3):
            forces[pairs[t, 1], c] += -pulls[t, c]
    for v in range(q.shape[0]):
        for c in range(3):
            total[v, c] += forces[v, c]
    return forces, tensions, lengths, directions, energy


@_compiled
def joint_springs(
    q: np.ndarray, edge_a: np.ndarray, edge_b: np.ndarray, side: float, k_edge: float, partner: np.ndarray, first: np.ndarray, k_joint: float, total: np.ndarray
) -> float:
    """The springs' energy (J) at ``q`` (V, 3): edges (``edge_a``, ``edge_b``) of rest length
    ``side``, joints between each vertex and its ``partner`` (V,) (itself if free; ``first``
    the first vertex of each joint); subtracts the joint springs' gradient k_joint·(p −
    p_partner) from ``total`` (the edges exert no net force on a rigid module):
    ``springs.SpringModel.energy_gradient(q, edge_forces=False)``, its gradient to the bit."""
    edges = 0.0
    for e in range(edge_a.shape[0]):
        a, b = edge_a[e], edge_b[e]
        d0, d1, d2 = q[a, 0] - q[b, 0], q[a, 1] - q[b, 1], q[a, 2] - q[b, 2]
        stretch = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) - side
        edges += stretch * stretch
    joints = 0.0
    for j in range(first.shape[0]):
        v = first[j]
        for c in range(3):
            gap = q[v, c] - q[partner[v], c]
            joints += gap * gap
    for v in range(q.shape[0]):
        for c in range(3):
            total[v, c] -= k_joint * (q[v, c] - q[partner[v], c])
    return 0.5 * k_edge * edges + 0.5 * k_joint * joints


@_compiled
def anchored_friction(
    q: np.ndarray, at: np.ndarray, anchors: np.ndarray, caps: np.ndarray, k_f: float, total: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """Coulomb friction as an elastic-plastic spring from the contact vertices ``at`` (C,) of
    ``q`` to their ``anchors`` (C, 2) m with limits ``caps`` (C,) N: forces (C, 2) N (also added
    into ``total``'s x, y), the potential's Hessian (C, 2, 2) N/m, its energy J and which slip
    (C,) bool: ``forces.anchored_friction``, its forces and Hessian to the bit."""
    n_c = at.shape[0]
    forces = np.empty((n_c, 2))
    hessian = np.zeros((n_c, 2, 2))
    slipping = np.empty(n_c, np.bool_)
    energy = 0.0
    for k in range(n_c):
        v = at[k]
        u0, u1 = q[v, 0] - anchors[k, 0], q[v, 1] - anchors[k, 1]
        size = math.sqrt(u0 * u0 + u1 * u1)
        reach = caps[k] / k_f
        slips = size > reach
        slipping[k] = slips
        secant = caps[k] / max(size, 1e-300) if slips else k_f
        energy += caps[k] * (size - 0.5 * reach) if slips else 0.5 * k_f * size * size
        forces[k, 0], forces[k, 1] = -secant * u0, -secant * u1
        hessian[k, 0, 0] = hessian[k, 1, 1] = secant
        if slips:
            scale = max(size, 1e-300)
            h0, h1 = u0 / scale, u1 / scale
            hessian[k, 0, 0] -= secant * (h0 * h0)
            hessian[k, 0, 1] = 0.0 - secant * (h0 * h1)
            hessian[k, 1, 0] = 0.0 - secant * (h1 * h0)
            hessian[k, 1, 1] -= secant * (h1 * h1)
        total[v, 0] += forces[k, 0]
        total[v, 1] += forces[k, 1]
    return forces, hessian, energy, slipping


@_compiled
def sliding_back(
    at: np.ndarray, slipping: np.ndarray, centre: np.ndarray, r: np.ndarray, anchors: np.ndarray, caps: np.ndarray, dq: np.ndarray, k_f: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The sliding contacts (those of ``at`` (C,) with ``slipping`` (C,) bool) that the move
    ``dq`` (V, 3) m would take back along their slip û to within the stick range caps / k_f of
    their ``anchors`` (C, 2) m, or through it, each at its point c + r of the rigid frame
    (``centre`` (N, 3), ``r`` (V, 3) m): their vertices (K,), û (K, 2) and the offsets s − u₀
    (K,) m (``forcing.GroundFriction.activations``; its numpy form, to the bit, in
    test/test_compiled.py)."""
    n_c = at.shape[0]
    vertices = np.empty(n_c, np.int64)
    hats = np.empty((n_c, 2))
    offsets = np.empty(n_c)
    n = 0
    for k in range(n_c):
        if not slipping[k]:
            continue
        v = at[k]
        m = v // 4
        s0 = (centre[m, 0] + r[v, 0]) - anchors[k, 0]
        s1 = (centre[m, 1] + r[v, 1]) - anchors[k, 1]
        size = math.sqrt(s0 * s0 + s1 * s1)
        h0, h1 = s0 / size, s1 / size
        reach = caps[k] / k_f
        if size + (h0 * dq[v, 0] + h1 * dq[v, 1]) < reach:
            vertices[n] = v
            hats[n, 0], hats[n, 1] = h0, h1
            offsets[n] = size - reach
            n += 1
    return vertices[:n], hats[:n], offsets[:n]


@_compiled
def _rotation_transposed(theta: np.ndarray, out: np.ndarray) -> None:
    """Rᵀ (3, 3) into ``out`` for the rotation by |θ| about θ/|θ| (``theta`` (3,) rad), by its
    quaternion as scipy's ``Rotation.from_rotvec`` forms it (its series for small angles)."""
    angle = math.sqrt(theta[0] * theta[0] + theta[1] * theta[1] + theta[2] * theta[2])
    if angle <= 1e-3:
        angle2 = angle * angle
        scale = 0.5 - angle2 / 48.0 + angle2 * angle2 / 3840.0
    else:
        scale = math.sin(angle / 2.0) / angle
    x, y, z, w = -scale * theta[0], -scale * theta[1], -scale * theta[2], math.cos(angle / 2.0)
    out[0, 0] = x * x - y * y - z * z + w * w
    out[1, 1] = -x * x + y * y - z * z + w * w
    out[2, 2] = -x * x - y * y + z * z + w * w
    out[0, 1] = 2.0 * (x * y - z * w)
    out[1, 0] = 2.0 * (x * y + z * w)
    out[0, 2] = 2.0 * (x * z + y * w)
    out[2, 0] = 2.0 * (x * z - y * w)
    out[1, 2] = 2.0 * (y * z - x * w)
    out[2, 1] = 2.0 * (y * z + x * w)


@_compiled
def _place_polar(h: np.ndarray, templates: np.ndarray, i: int, origin: np.ndarray, tolerance: float, out: np.ndarray, hth: np.ndarray, polar: np.ndarray) -> bool:
    """Module ``i``'s template turned by the polar factor of ``h`` (3, 3) (one Newton–Schulz
    step h(3I − hᵀh)/2) and placed at ``origin`` (3,), written into rows 4i…4i+3 of ``out``;
    False (nothing written) where |hᵀh − I| > ``tolerance`` or det h ≤ 0 (the step would not
    give a rotation to machine precision). ``hth``, ``polar`` (3, 3): the caller's scratch, made
    once for all its modules (an allocation per module cost as much as the arithmetic)."""
    worst = 0.0
    for r in range(3):
        for c in range(3):
            hth[r, c] = h[0, r] * h[0, c] + h[1, r] * h[1, c] + h[2, r] * h[2, c]
            worst = max(worst, abs(hth[r, c] - (1.0 if r == c else 0.0)))
    det = h[0, 0] * (h[1, 1] * h[2, 2] - h[1, 2] * h[2, 1]) - h[0, 1] * (h[1, 0] * h[2, 2] - h[1, 2] * h[2, 0]) + h[0, 2] * (h[1, 0] * h[2, 1] - h[1, 1] * h[2, 0])
    if not (worst <= tolerance) or det <= 0.0:
        return False
    for r in range(3):
        for c in range(3):
            polar[r, c] = (
                h[r, 0] * ((1.5 if c == 0 else 0.0) - 0.5 * hth[0, c])
                + h[r, 1] * ((1.5 if c == 1 else 0.0) - 0.5 * hth[1, c])
                + h[r, 2] * ((1.5 if c == 2 else 0.0) - 0.5 * hth[2, c])
            )
    for k in range(4):
        for c in range(3):
            out[4 * i + k, c] = templates[i, k, 0] * polar[0, c] + templates[i, k, 1] * polar[1, c] + templates[i, k, 2] * polar[2, c] + origin[c]
    return True


@_compiled
def polar_move(
    centre: np.ndarray, arms: np.ndarray, xi: np.ndarray, templates: np.ndarray, scales: np.ndarray, tolerance: float
) -> tuple[np.ndarray, bool]:
    """The exact rigid move of every module by ``xi`` (6N,) projected onto its template
    (``rigid.move_and_project``'s Newton–Schulz path): ``centre`` (N, 3) and ``arms`` (4N, 3) m
    the frame's centroids and lever arms, ``templates`` (N, 4, 3), ``scales`` (N,) σ = |T|²/3.
    Returns ((4N, 3) vertices, True), or (unfinished, False) where a module's polar factor is
    not within ``tolerance`` of a rotation after one step (the caller takes the SVD then)."""
    n = centre.shape[0]
    out = np.empty((4 * n, 3))
    rot_t = np.empty((3, 3))
    row = np.empty(3)
    h = np.empty((3, 3))
    hth = np.empty((3, 3))  # _place_polar's scratch
    polar = np.empty((3, 3))
    origin = np.empty(3)
    for i in range(n):
        _rotation_transposed(xi[6 * i + 3 : 6 * i + 6], rot_t)
        for r in range(3):  # h = (Tᵀ·arms)·Rᵀ / σ
            row[0] = row[1] = row[2] = 0.0
            for k in range(4):
                t = templates[i, k, r]
                for c in range(3):
                    row[c] += t * arms[4 * i + k, c]
            for c in range(3):
                h[r, c] = (row[0] * rot_t[0, c] + row[1] * rot_t[1, c] + row[2] * rot_t[2, c]) / scales[i]
        for c in range(3):
            origin[c] = centre[i, c] + xi[6 * i + c]
        if not _place_polar(h, templates, i, origin, tolerance, out, hth, polar):
            return out, False
    return out, True


@_compiled
def _placement_rotation(m: np.ndarray, templates: np.ndarray, i: int, scale: float, centre: np.ndarray, rot: np.ndarray) -> None:
    """Module ``i``'s centroid (3,) of corners ``m`` (4N, 3) into ``centre`` and its placement
    rotation in row form, Tᵀ(m − c)/σ (arms = T·rot), into ``rot`` (3, 3)."""
    for c in range(3):
        centre[c] = 0.25 * m[4 * i, c] + 0.25 * m[4 * i + 1, c] + 0.25 * m[4 * i + 2, c] + 0.25 * m[4 * i + 3, c]
    for r in range(3):
        for c in range(3):
            acc = 0.0
            for k in range(4):
                acc += templates[i, k, r] * (m[4 * i + k, c] - centre[c])
            rot[r, c] = acc / scale


@_compiled
def _transposed_product(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """out = aᵀb for (3, 3) ``a``, ``b``."""
    for r in range(3):
        for c in range(3):
            out[r, c] = a[0, r] * b[0, c] + a[1, r] * b[1, c] + a[2, r] * b[2, c]


@_compiled
def _product(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """out = ab for (3, 3) ``a``, ``b``."""
    for r in range(3):
        for c in range(3):
            out[r, c] = a[r, 0] * b[0, c] + a[r, 1] * b[1, c] + a[r, 2] * b[2, c]


@_compiled
def quadratic_extrapolation(
    older: np.ndarray, before: np.ndarray, now: np.ndarray, templates: np.ndarray, scales: np.ndarray, tolerance: float
) -> tuple[np.ndarray, bool]:
    """Every module of ``now`` (4N, 3) moved on by its last two steps' motions extrapolated to
    second order (``rigid.extrapolate_motion`` with ``older``), projected onto its template:
    centroid 3c₂ − 3c₁ + c₀ from the placements ``older``, ``before``, ``now`` (each (4N, 3));
    rotation (row form) R₂·S₂·(S₁ᵀS₂), the last step's rotation S₂ = R₁ᵀR₂ turned on by its
    change from the step before, S₁ = R₀ᵀR₁ (about a fixed axis: the angle 3θ₂ − 3θ₁ + θ₀),
    polar factor by one Newton–Schulz step. ``templates`` (N, 4, 3), ``scales`` (N,) σ.
    Returns ((4N, 3) vertices, True), or (unfinished, False) as :func:`polar_move`."""
    n = templates.shape[0]
    out = np.empty((4 * n, 3))
    c0 = np.empty(3)
    c1 = np.empty(3)
    c2 = np.empty(3)
    rot0 = np.empty((3, 3))
    rot1 = np.empty((3, 3))
    rot2 = np.empty((3, 3))
    step1 = np.empty((3, 3))
    step2 = np.empty((3, 3))
    change = np.empty((3, 3))
    step3 = np.empty((3, 3))
    h = np.empty((3, 3))
    hth = np.empty((3, 3))  # _place_polar's scratch
    polar = np.empty((3, 3))
    origin = np.empty(3)
    for i in range(n):
        _placement_rotation(older, templates, i, scales[i], c0, rot0)
        _placement_rotation(before, templates, i, scales[i], c1, rot1)
        _placement_rotation(now, templates, i, scales[i], c2, rot2)
        _transposed_product(rot0, rot1, step1)
        _transposed_product(rot1, rot2, step2)
        _transposed_product(step1, step2, change)
        _product(step2, change, step3)
        _product(rot2, step3, h)
        for c in range(3):
            origin[c] = 3.0 * c2[c] - 3.0 * c1[c] + c0[c]
        if not _place_polar(h, templates, i, origin, tolerance, out, hth, polar):
            return out, False
    return out, True


@_compiled
def polar_extrapolation(before: np.ndarray, now: np.ndarray, templates: np.ndarray, scales: np.ndarray, tolerance: float) -> tuple[np.ndarray, bool]:
    """Every module of ``now`` (4N, 3) moved on once more by the rigid motion that took it from
    ``before`` (4N, 3), projected onto its template (``rigid.extrapolate_motion``'s Newton–Schulz
    path): centroid 2c₁ − c₀, rotation (row form) R₁R₀ᵀR₁, the polar factor of R₁·(R₀ᵀR₁) by
    one Newton–Schulz step. ``templates`` (N, 4, 3), ``scales`` (N,) σ. Returns ((4N, 3)
    vertices, True), or (unfinished, False) as :func:`polar_move` (the caller takes the SVD)."""
    n = templates.shape[0]
    out = np.empty((4 * n, 3))
    c0 = np.empty(3)
    c1 = np.empty(3)
    rot0 = np.empty((3, 3))
    rot1 = np.empty((3, 3))
    step = np.empty((3, 3))
    h = np.empty((3, 3))
    hth = np.empty((3, 3))  # _place_polar's scratch
    polar = np.empty((3, 3))
    origin = np.empty(3)
    for i in range(n):
        _placement_rotation(before, templates, i, scales[i], c0, rot0)
        _placement_rotation(now, templates, i, scales[i], c1, rot1)
        _transposed_product(rot0, rot1, step)  # the last step's rotation, row form
        _product(rot1, step, h)  # h = Tᵀ((m₁ − c₁)·step)/σ
        for c in range(3):
            origin[c] = 2.0 * c1[c] - c0[c]
        if not _place_polar(h, templates, i, origin, tolerance, out, hth, polar):
            return out, False
    return out, True


@_compiled
def rigid_frame(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each module's centroid c (N, 3), its corners' lever arms r = p − c (4N, 3), m, and their
    Jacobians J_v = [I, −[r_v]×] (4N, 3, 6): ``reduced.RigidFrame``'s arrays."""
    n = q.shape[0] // 4
    centre = np.empty((n, 3))
    arms = np.empty((4 * n, 3))
    jac = np.zeros((4 * n, 3, 6))
    for i in range(n):
        for c in range(3):
            centre[i, c] = 0.25 * q[4 * i, c] + 0.25 * q[4 * i + 1, c] + 0.25 * q[4 * i + 2, c] + 0.25 * q[4 * i + 3, c]
        for k in range(4):
            v = 4 * i + k
            r0, r1, r2 = q[v, 0] - centre[i, 0], q[v, 1] - centre[i, 1], q[v, 2] - centre[i, 2]
            arms[v, 0], arms[v, 1], arms[v, 2] = r0, r1, r2
            jac[v, 0, 0] = jac[v, 1, 1] = jac[v, 2, 2] = 1.0
            jac[v, 0, 4], jac[v, 0, 5] = r2, -r1  # −[r]×
            jac[v, 1, 3], jac[v, 1, 5] = -r2, r0
            jac[v, 2, 3], jac[v, 2, 4] = r1, -r0
    return centre, arms, jac


@_compiled
def geometric_stiffness(force: np.ndarray, arms: np.ndarray) -> np.ndarray:
    """(N, 6, 6) each module's rotational geometric stiffness under vertex forces ``force``
    (V, 3) N with lever arms ``arms`` (V, 3) m, in the rotation block: G = Σ_v (f·r)I −
    ½(f rᵀ + r fᵀ) (``rigid.geometric_stiffness`` without the PSD projection)."""
    n = force.shape[0] // 4
    blocks = np.zeros((n, 6, 6))
    outer = np.empty((3, 3))
    for i in range(n):
        dot = 0.0
        for r in range(3):
            for c in range(3):
                outer[r, c] = 0.0
        for k in range(4):
            v = 4 * i + k
            for r in range(3):
                dot += force[v, r] * arms[v, r]
                for c in range(3):
                    outer[r, c] += force[v, r] * arms[v, c]
        for r in range(3):
            for c in range(3):
                blocks[i, 3 + r, 3 + c] = (dot if r == c else 0.0) - 0.5 * (outer[r, c] + outer[c, r])
    return blocks


@_inlined
def _right_arm(x: np.ndarray, jac: np.ndarray, b: int, xs: np.ndarray) -> None:
    """``xs`` (3, 3) = X S_b for X = ``x`` (3, 3) and vertex b's S = −[r]× (``jac``'s columns 3–5)."""
    for r in range(3):
        for c in range(3):
            xs[r, c] = x[r, 0] * jac[b, 0, 3 + c] + x[r, 1] * jac[b, 1, 3 + c] + x[r, 2] * jac[b, 2, 3 + c]


@_inlined
def _left_arm(jac: np.ndarray, a: int, m: np.ndarray, r: int, c: int) -> float:
    """(S_aᵀ M)[r, c] for vertex a's S = −[r]× (``jac``'s columns 3–5) and M = ``m`` (3, 3)."""
    value: float = jac[a, 0, 3 + r] * m[0, c] + jac[a, 1, 3 + r] * m[1, c] + jac[a, 2, 3 + r] * m[2, c]
    return value


@_compiled
def _add_coupling(jac: np.ndarray, a: int, x: np.ndarray, which: int, b: int, scale: float, block: np.ndarray, row: int, col: int, xs: np.ndarray) -> None:
    """block[row : row + 6, col : col + 6] += scale·J_aᵀ X J_b for vertex Jacobians J = [I, S]
    (S = −[r]×, ``jac``'s columns 3–5) and X = ``x[which]`` (3, 3): [[X, X S_b], [S_aᵀX,
    S_aᵀX S_b]]; ``xs`` (3, 3) scratch."""
    xw = x[which]
    _right_arm(xw, jac, b, xs)
    for r in range(3):
        for c in range(3):
            block[row + r, col + c] += scale * xw[r, c]
            block[row + r, col + 3 + c] += scale * xs[r, c]
            block[row + 3 + r, col + c] += scale * _left_arm(jac, a, xw, r, c)
            block[row + 3 + r, col + 3 + c] += scale * _left_arm(jac, a, xs, r, c)


@_compiled
def _scatter_coupling(
    out: np.ndarray, slots: np.ndarray, unused_slot: int, jac: np.ndarray, a: int, x: np.ndarray, xs: np.ndarray, scale: float, row: int, col: int
) -> None:
    """out[slots[k]] += entry k of the (row, col) 6 × 6 block scale·J_aᵀ X J_b of a pair's
    (12, 12) block (k = 12·i + j), for X = ``x`` (3, 3) and ``xs`` = X S_b (3, 3) given: the
    entries :func:`_add_coupling` makes, written straight to their slots; entries bound for
    ``unused_slot`` skipped."""
    for r in range(3):
        top = (row + r) * 12 + col
        bottom = (row + 3 + r) * 12 + col
        for c in range(3):
            slot = slots[top + c]
            if slot != unused_slot:
                out[slot] += scale * x[r, c]
            slot = slots[top + 3 + c]
            if slot != unused_slot:
                out[slot] += scale * xs[r, c]
            slot = slots[bottom + c]
            if slot != unused_slot:
                out[slot] += scale * _left_arm(jac, a, x, r, c)
            slot = slots[bottom + 3 + c]
            if slot != unused_slot:
                out[slot] += scale * _left_arm(jac, a, xs, r, c)


@_compiled
def scatter_reduced_blocks(
    out: np.ndarray,
    jac: np.ndarray,
    vertex_blocks: np.ndarray,
    joint_diag: np.ndarray,
    module_blocks: np.ndarray,
    joint_ends: np.ndarray,
    k_joint: float,
    joint_blocks: np.ndarray,
    joint_transposed: np.ndarray,
    gap_blocks: np.ndarray,
    both_triangles: bool,
    pair_ends: np.ndarray,
    pair_blocks: np.ndarray,
    fixed_slots: np.ndarray,
    pair_slots: np.ndarray,
    unused_slot: int,
) -> None:
    """Add the reduced matrix JᵀHJ's blocks into ``out`` (a dense matrix, band or sparse data,
    flat) at their slots, in ``reduced.ReducedAssembler``'s order: each module's diagonal block
    Σ_v J_vᵀ(D_v + k_v I)J_v + ``module_blocks`` (N, 6, 6) (``vertex_blocks`` D (V, 3, 3) N/m,
    ``joint_diag`` k (V,) N/m, ``jac`` (V, 3, 6)); each joint's block −k_joint J_aᵀJ_b plus its
    ``joint_blocks`` (M, 6, 6) (transposed where ``joint_transposed``) for ``joint_ends`` (2, M),
    then, with ``both_triangles``, each of those transposed; ``gap_blocks`` (M, 3, 3) N/m, if
    given (else (0, 3, 3)), a symmetric stiffness G on each joint's gap p_a − p_b: G joins
    both ends' D and the joint's block becomes −J_aᵀ(k_joint·I + G)J_b; then each vertex pair's
    (12, 12) block gᵀBg, g = [J_a, −J_b], for ``pair_ends`` (K, 2) and ``pair_blocks`` B
    (K, 3, 3). ``fixed_slots`` are the slots of the module and joint blocks, ``pair_slots``
    (K, 144) those of the pairs (a slot repeated sums, as ``np.bincount`` would). A pair's
    entries bound for ``unused_slot`` (the band's spare slot that collects the upper triangle;
    −1: none) are neither computed nor written."""
    n_modules = jac.shape[0] // 4
    block = np.empty((6, 6))
    stiffness = np.empty((1, 3, 3))
    xs = np.empty((3, 3))
    at = 0
    n_joints = joint_ends.shape[1]
    with_gaps = gap_blocks.shape[0] > 0
    gap_sums = np.zeros((jac.shape[0] if with_gaps else 0, 3, 3))  # Σ G over each vertex's joints
    if with_gaps:
        for m in range(n_joints):
            for end in range(2):
                v = joint_ends[end, m]
                for r in range(3):
                    for c in range(3):
                        gap_sums[v, r, c] += gap_blocks[m, r, c]
    for i in range(n_modules):
        for a in range(6):
            for b in range(6):
                block[a, b] = module_blocks[i, a, b]
        for k in range(4):
            v = 4 * i + k
            for r in range(3):
                for c in range(3):
                    stiffness[0, r, c] = vertex_blocks[v, r, c] + (joint_diag[v] if r == c else 0.0)
                    if with_gaps:
                        stiffness[0, r, c] += gap_sums[v, r, c]
            _add_coupling(jac, v, stiffness, 0, v, 1.0, block, 0, 0, xs)
        for a in range(6):
            for b in range(6):
                out[fixed_slots[at]] += block[a, b]
                at += 1
    offs = np.empty((n_joints, 6, 6))
    identity = np.eye(3).reshape(1, 3, 3)
    for m in range(n_joints):
        for a in range(6):
            for b in range(6):
                block[a, b] = joint_blocks[m, b, a] if joint_transposed[m] else joint_blocks[m, a, b]
        if with_gaps:  # G symmetric: the same block whichever end is first
            for r in range(3):
                for c in range(3):
                    stiffness[0, r, c] = (k_joint if r == c else 0.0) + gap_blocks[m, r, c]
            _add_coupling(jac, joint_ends[0, m], stiffness, 0, joint_ends[1, m], -1.0, block, 0, 0, xs)
        else:
            _add_coupling(jac, joint_ends[0, m], identity, 0, joint_ends[1, m], -k_joint, block, 0, 0, xs)
        for a in range(6):
            for b in range(6):
                offs[m, a, b] = block[a, b]
                out[fixed_slots[at]] += block[a, b]
                at += 1
    if both_triangles:
        for m in range(n_joints):
            for a in range(6):
                for b in range(6):
                    out[fixed_slots[at]] += offs[m, b, a]
                    at += 1
    for p in range(pair_ends.shape[0]):
        for side_b in range(2):  # [[J_aᵀBJ_a, −J_aᵀBJ_b], [−J_bᵀBJ_a, J_bᵀBJ_b]], a column of blocks at a time
            _right_arm(pair_blocks[p], jac, pair_ends[p, side_b], xs)  # B S_b, shared by the column's two blocks
            for side_a in range(2):
                _scatter_coupling(out, pair_slots[p], unused_slot, jac, pair_ends[p, side_a], pair_blocks[p], xs, 1.0 if side_a == side_b else -1.0, 6 * side_a, 6 * side_b)


@_compiled
def stretched_slack(
    tensions: np.ndarray, lengths: np.ndarray, directions: np.ndarray, max_lengths: np.ndarray, pairs: np.ndarray, dq: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The slack tendons (tension ≤ 0) that the move ``dq`` (V, 3) m would stretch: their
    linearised length change û·(δp_b − δp_a) exceeds their slack l_k − L. Returns their indices
    (K,) and stretches L − l_k (K,) m (≤ 0) at the iterate (``forcing.Tendons.activations``)."""
    taken = np.empty(len(tensions), np.int64)
    stretch = np.empty(len(tensions))
    count = 0
    for k in range(len(tensions)):
        if tensions[k] > 0.0:
            continue
        a, b = pairs[k, 0], pairs[k, 1]
        e = lengths[k] - max_lengths[k]
        rate = directions[k, 0] * (dq[b, 0] - dq[a, 0]) + directions[k, 1] * (dq[b, 1] - dq[a, 1]) + directions[k, 2] * (dq[b, 2] - dq[a, 2])
        if e + rate > 0.0:
            taken[count] = k
            stretch[count] = e
            count += 1
    return taken[:count].copy(), stretch[:count].copy()


@_compiled
def taut_tendon_blocks(
    tensions: np.ndarray, lengths: np.ndarray, directions: np.ndarray, max_lengths: np.ndarray, gamma_t: float, max_tension: float
) -> tuple[np.ndarray, np.ndarray]:
    """The taut tendons (tension > 0) and their Hessian blocks (K, 3, 3) N/m from
    :func:`tendon_pull`'s tensions, lengths L and directions û: γ_t ûûᵀ + γ_t max(1 − l_k/L, 0)
    (I − ûûᵀ), or torque-limited (``max_tension`` > 0) dT/dL ûûᵀ + (T/L)(I − ûûᵀ):
    ``forcing.tendon_blocks``."""
    count = 0
    for t in range(tensions.shape[0]):
        if tensions[t] > 0.0:
            count += 1
    taut = np.empty(count, np.int64)
    blocks = np.empty((count, 3, 3))
    k = 0
    for t in range(tensions.shape[0]):
        if not tensions[t] > 0.0:
            continue
        taut[k] = t
        if max_tension > 0.0:
            slope = _saturation(max(lengths[t] - max_lengths[t], 0.0), gamma_t, max_tension)[1]
            geometric = tensions[t] / max(lengths[t], 1e-15)
        else:
            slope = gamma_t
            geometric = gamma_t * max(1.0 - max_lengths[t] / max(lengths[t], 1e-15), 0.0)
        for r in range(3):
            for c in range(3):
                outer = directions[t, r] * directions[t, c]
                blocks[k, r, c] = slope * outer + geometric * ((1.0 if r == c else 0.0) - outer)
        k += 1
    return taut, blocks


@_compiled
def band_preload(q: np.ndarray, pairs: np.ndarray, preload: float, closure: float, total: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """The rubber bands' preload at joints ``pairs`` (M, 2) of ``q`` (V, 3): energy
    F0Σ(s − δ) J (s = √(g² + δ²), g the gap), forces −(F0/s)d on each first vertex (M, 3) N
    (added into ``total``, the opposite on the second) and the gap Hessian blocks
    (F0/s)(I − ddᵀ/s²) (M, 3, 3) N/m: ``joints.band_preload``."""
    n = pairs.shape[0]
    forces = np.empty((n, 3))
    blocks = np.empty((n, 3, 3))
    energy = 0.0
    for m in range(n):
        a, b = pairs[m, 0], pairs[m, 1]
        d0, d1, d2 = q[a, 0] - q[b, 0], q[a, 1] - q[b, 1], q[a, 2] - q[b, 2]
        s = math.sqrt((d0 * d0 + d1 * d1 + d2 * d2) + closure * closure)
        energy += s - closure
        pull = preload / s
        gap = (d0, d1, d2)
        for r in range(3):
            forces[m, r] = -pull * gap[r]
            for c in range(3):
                blocks[m, r, c] = pull * ((1.0 if r == c else 0.0) - (gap[r] / s) * (gap[c] / s))
    for m in range(n):
        for r in range(3):
            total[pairs[m, 0], r] += forces[m, r]
    for m in range(n):
        for r in range(3):
            total[pairs[m, 1], r] += -forces[m, r]
    return preload * energy, forces, blocks


@_compiled
def largest_row_norm(v: np.ndarray) -> float:
    """Largest Euclidean row norm of ``v`` (K, 3) (0 for K = 0; NaN if ``v`` holds one):
    ``newton.largest_norm``."""
    largest = 0.0
    for k in range(v.shape[0]):
        square = v[k, 0] * v[k, 0] + v[k, 1] * v[k, 1] + v[k, 2] * v[k, 2]
        if square != square:
            return math.nan
        largest = max(largest, square)
    return math.sqrt(largest)


@_compiled
def smallest(values: np.ndarray) -> float:
    """The smallest of ``values`` (K,) (inf for K = 0; NaN if it holds one): ``values.min()``,
    without numpy's reduction machinery (a collision result's ``min_distance``, every evaluation)."""
    least = math.inf
    for k in range(values.shape[0]):
        value = values[k]
        if value != value:
            return math.nan
        least = min(least, value)
    return least


@_inlined
def _jacobian_dot(jac: np.ndarray, v: int, j: int, d0: float, d1: float, d2: float) -> float:
    """(J_vᵀd)_j for vertex v's Jacobian ``jac[v]`` (3, 6) and d = (d0, d1, d2), summed over the
    three coordinates in order."""
    value: float = jac[v, 0, j] * d0 + jac[v, 1, j] * d1 + jac[v, 2, j] * d2
    return value


@_compiled
def pair_direction_rows(jac: np.ndarray, pairs: np.ndarray, taken: np.ndarray, directions: np.ndarray, n_modules: int) -> np.ndarray:
    """(6N, K): column k is J_bᵀd − J_aᵀd for the pair (a, b) = ``pairs[taken[k]]`` and its unit
    ``directions[taken[k]]``, with the vertex Jacobians ``jac`` (V, 3, 6): what
    ``RigidFrame.direction_rows(b, d) − RigidFrame.direction_rows(a, d)`` computes (each
    J_vᵀd summed over the three coordinates in order, as its einsum; b's entries minus a's,
    zero minus a's where only a's module has them)."""
    out = np.zeros((6 * n_modules, taken.shape[0]))
    for k in range(taken.shape[0]):
        t = taken[k]
        a, b = pairs[t, 0], pairs[t, 1]
        d0, d1, d2 = directions[t, 0], directions[t, 1], directions[t, 2]
        base = 6 * (b // 4)
        for j in range(6):
            out[base + j, k] = _jacobian_dot(jac, b, j, d0, d1, d2)
        base = 6 * (a // 4)
        for j in range(6):
            out[base + j, k] = out[base + j, k] - _jacobian_dot(jac, a, j, d0, d1, d2)
    return out


@_compiled
def vertex_direction_rows(jac: np.ndarray, vertices: np.ndarray, directions: np.ndarray, n_modules: int) -> np.ndarray:
    """(6N, K): column k is J_vᵀd for the vertex v = ``vertices[k]`` and its unit
    ``directions[k]`` (K, 3), with the vertex Jacobians ``jac`` (V, 3, 6):
    ``RigidFrame.direction_rows`` (J_vᵀd summed over the three coordinates in order, as its
    einsum)."""
    out = np.zeros((6 * n_modules, vertices.shape[0]))
    for k in range(vertices.shape[0]):
        v = vertices[k]
        d0, d1, d2 = directions[k, 0], directions[k, 1], directions[k, 2]
        base = 6 * (v // 4)
        for j in range(6):
            out[base + j, k] = _jacobian_dot(jac, v, j, d0, d1, d2)
    return out


@_compiled
def all_finite(v: np.ndarray) -> bool:
    """Whether every value of ``v`` (K, 3) is finite: ``np.isfinite(v).all()``."""
    for k in range(v.shape[0]):
        for c in range(v.shape[1]):
            if not math.isfinite(v[k, c]):
                return False
    return True


@_compiled
def state_extent(q: np.ndarray, centre: np.ndarray, first: np.ndarray, second: np.ndarray) -> tuple[float, float]:
    """The largest |q − ``centre``| over the coordinates of ``q`` (V, 3) m (NaN if one is:
    ``np.abs(q − centre).max()``), and the largest row norm of q[``first``] − q[``second``]
    (K,) (:func:`largest_row_norm` of the differences; 0 for K = 0): the state check's drift
    and widest joint gap (``integrator.Simulator._check``)."""
    drift = 0.0
    for v in range(q.shape[0]):
        for c in range(3):
            x = abs(q[v, c] - centre[c])
            if x != x:
                return math.nan, math.nan
            drift = max(drift, x)
    largest = 0.0
    for k in range(first.shape[0]):
        a, b = first[k], second[k]
        x, y, z = q[a, 0] - q[b, 0], q[a, 1] - q[b, 1], q[a, 2] - q[b, 2]
        square = x * x + y * y + z * z
        if square != square:
            return drift, math.nan
        largest = max(largest, square)
    return drift, math.sqrt(largest)


@_compiled
def collision_step_fraction(dq: np.ndarray, pairs: np.ndarray, distances: np.ndarray, exact: np.ndarray, d_min: float) -> tuple[float, bool]:
    """The largest fraction (≤ 1) of the move ``dq`` (V, 3) m that closes no candidate pair's gap
    by more than half, for ``pairs`` (K, 2) at ``distances`` (K,) m, and whether a pair whose
    distance is only a bound (not ``exact`` (K,)) would limit it (then the caller resolves it
    and takes the numpy form): ``integrator.Simulator._collision_step_limit``'s numpy form,
    operation for operation (a module's travel the square root of its corners' largest
    (x² + y²) + z², a pair's closing the sum of its two, allowed ½·max(d − d_min, 0)).
    A NaN travel limits nothing, as there."""
    n = dq.shape[0] // 4
    motion = np.empty(n)
    for i in range(n):
        largest = 0.0
        for v in range(4 * i, 4 * i + 4):
            square = dq[v, 0] * dq[v, 0] + dq[v, 1] * dq[v, 1] + dq[v, 2] * dq[v, 2]
            if square != square or square > largest:  # np.max: NaN propagates
                largest = square
            if largest != largest:
                break
        motion[i] = math.sqrt(largest)
    fraction = math.nan
    found = False
    bounded = False
    for k in range(pairs.shape[0]):
        closing = motion[pairs[k, 0]] + motion[pairs[k, 1]]
        gap = distances[k] - d_min
        allowed = 0.5 * (gap if (gap >= 0.0 or gap != gap) else 0.0)  # np.maximum(gap, 0.0)
        if closing > allowed:
            bounded = bounded or not exact[k]
            ratio = allowed / closing
            if not found:
                fraction = ratio
                found = True
            elif fraction == fraction and (ratio < fraction or ratio != ratio):  # the ratios' min: NaN propagates
                fraction = ratio
    if not found:
        return 1.0, bounded
    return (fraction if fraction < 1.0 else 1.0), bounded  # Python's min(1.0, ·): 1.0 for NaN


@_compiled
def close_pairs(centres: np.ndarray, first: np.ndarray, second: np.ndarray, cutoff: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Of the module pairs (``first``, ``second``) (K,), the positions of those whose centroids
    ``centres`` (N, 3) are at most ``cutoff`` apart, m, with their offsets c_i − c_j (P, 3) and
    squared lengths (P,): ``collision.broad.BroadPhase.candidates``' brute-force path."""
    limit = cutoff * cutoff
    keep = np.empty(first.shape[0], np.int64)
    offsets = np.empty((first.shape[0], 3))
    lengths2 = np.empty(first.shape[0])
    count = 0
    for k in range(first.shape[0]):
        i, j = first[k], second[k]
        d0, d1, d2 = centres[i, 0] - centres[j, 0], centres[i, 1] - centres[j, 1], centres[i, 2] - centres[j, 2]
        square = d0 * d0 + d1 * d1 + d2 * d2
        if square <= limit:
            keep[count] = k
            offsets[count, 0], offsets[count, 1], offsets[count, 2] = d0, d1, d2
            lengths2[count] = square
            count += 1
    return keep[:count], offsets[:count], lengths2[:count]


@_compiled
def centroid_axis_gaps(modules: np.ndarray, pairs: np.ndarray, offsets: np.ndarray, lengths2: np.ndarray) -> np.ndarray:
    """(K,) lower bounds of the distance of module ``pairs`` (K, 2) of ``modules`` (N, 4, 3):
    the gap between their corners' projections on the centroid axis u = (c_i − c_j)/‖·‖ from
    the ``offsets`` (K, 3) and ``lengths2`` (K,): ``collision.narrow.axis_gaps``."""
    gaps = np.empty(pairs.shape[0])
    for k in range(pairs.shape[0]):
        scale = max(math.sqrt(lengths2[k]), 1e-300)
        u0, u1, u2 = offsets[k, 0] / scale, offsets[k, 1] / scale, offsets[k, 2] / scale
        low = math.inf
        high = -math.inf
        i, j = pairs[k, 0], pairs[k, 1]
        for v in range(4):
            low = min(low, modules[i, v, 0] * u0 + modules[i, v, 1] * u1 + modules[i, v, 2] * u2)
            high = max(high, modules[j, v, 0] * u0 + modules[j, v, 1] * u1 + modules[j, v, 2] * u2)
        gaps[k] = low - high
    return gaps


@_compiled
def constant_loads(loads: np.ndarray, q: np.ndarray, total: np.ndarray) -> float:
    """Adds constant vertex ``loads`` (V, 3) N into ``total``; returns their energy −F·q (J) at
    ``q`` (V, 3) m."""
    energy = 0.0
    for v in range(q.shape[0]):
        for c in range(3):
            total[v, c] += loads[v, c]
            energy -= loads[v, c] * q[v, c]
    return energy


@_compiled
def summed_constant_loads(gravity: np.ndarray, external: np.ndarray, q: np.ndarray, total: np.ndarray) -> float:
    """:func:`constant_loads` of the loads ``gravity`` + ``external`` (V, 3) N, each summed in
    the loop (what ``constant_loads(gravity + external, q, total)`` computes, without the sum's
    array)."""
    energy = 0.0
    for v in range(q.shape[0]):
        for c in range(3):
            load = gravity[v, c] + external[v, c]
            total[v, c] += load
            energy -= load * q[v, c]
    return energy


@_compiled
def viscous_drag(q: np.ndarray, q0: np.ndarray, damping: float, total: np.ndarray) -> float:
    """Adds the drag −(b/dt)(q − q₀) (N) of ``damping`` b/dt (N/m) into ``total``; returns its
    energy ½(b/dt)|q − q₀|² (J)."""
    squares = 0.0
    for v in range(q.shape[0]):
        for c in range(3):
            moved = q[v, c] - q0[v, c]
            total[v, c] -= damping * moved
            squares += moved * moved
    return 0.5 * damping * squares


@_compiled
def add_rank_one(mat: np.ndarray, dofs: np.ndarray, g: np.ndarray, k: np.ndarray) -> None:
    """Add k_p g_p g_pᵀ (g (K, 12), k (K,)) into ``mat`` (n, n) on the unknowns ``dofs`` (K, 12)
    of each pair p in turn: ``np.add.at`` of ``k[:, None, None] * g[:, :, None] * g[:, None, :]``
    at those positions, the same products summed in the same order (the same bits)."""
    for p in range(dofs.shape[0]):
        for a in range(12):
            scaled = k[p] * g[p, a]
            for b in range(12):
                mat[dofs[p, a], dofs[p, b]] += scaled * g[p, b]


@_compiled
def add_planar_blocks(blocks: np.ndarray, at: np.ndarray, stiffness: np.ndarray) -> None:
    """``blocks[at, :2, :2] += stiffness``: the (C, 2, 2) tangential stiffness of the ground
    contacts at the distinct vertices ``at`` (C,) added into their (V, 3, 3) vertex blocks, one
    sum per entry as numpy's (the same bits)."""
    for c in range(at.shape[0]):
        v = at[c]
        for r in range(2):
            for s in range(2):
                blocks[v, r, s] += stiffness[c, r, s]


@_compiled
def add_split_rank_one(blocks: np.ndarray, pairs: np.ndarray, g: np.ndarray, k: np.ndarray) -> None:
    """Add 2k_p g_s g_sᵀ into ``blocks`` (N, 6, 6) at module ``pairs[p, s]`` for both halves g_s
    = g[p, 6s : 6s + 6] of each rank-one coupling p (``pairs`` (K, 2), g (K, 12), k (K,)): the
    band's share of a coupling split for ``reduced.BandedCholesky``. ``np.add.at`` of
    ``2.0 * k[:, None, None] * part[:, :, None] * part[:, None, :]`` for the first halves, then
    the second: the same products summed in the same order (the same bits)."""
    for side in range(2):
        for p in range(pairs.shape[0]):
            m = pairs[p, side]
            twice = 2.0 * k[p]
            for a in range(6):
                scaled = twice * g[p, 6 * side + a]
                for b in range(6):
                    blocks[m, a, b] += scaled * g[p, 6 * side + b]


@_compiled
def split_far_pairs(
    vertex_blocks: np.ndarray, ends: np.ndarray, blocks: np.ndarray, jac: np.ndarray, positions: np.ndarray, ut: np.ndarray, c: np.ndarray
) -> None:
    """The far vertex-pair couplings k·g gᵀ (g = [J_a, −J_b]) split for ``reduced.BandedCholesky``:
    2B added to both ends' ``vertex_blocks`` (V, 3, 3) (in place), and −h B hᵀ (h = [J_a, J_b])
    written as low-rank rows: ``ut`` rows 3f…3f + 2 (n columns, the permuted unknowns
    ``positions`` (F, 12) of the pair's two modules) and ``c``'s diagonal block −B, for each
    pair f of ``ends`` (F, 2) with ``blocks`` B (F, 3, 3) N/m."""
    for f in range(ends.shape[0]):
        a, b = ends[f, 0], ends[f, 1]
        for r in range(3):
            for s in range(3):
                vertex_blocks[a, r, s] += 2.0 * blocks[f, r, s]
        for r in range(3):
            for s in range(3):
                vertex_blocks[b, r, s] += 2.0 * blocks[f, r, s]
        for r in range(3):
            for col in range(6):
                ut[3 * f + r, positions[f, col]] = jac[a, r, col]
                ut[3 * f + r, positions[f, 6 + col]] = jac[b, r, col]
            for s in range(3):
                c[3 * f + r, 3 * f + s] = -blocks[f, r, s]


@_compiled
def assemble_band(
    jac: np.ndarray,
    axes: np.ndarray,
    vertex_blocks: np.ndarray,
    joint_diag: np.ndarray,
    module_blocks: np.ndarray,
    joint_ends: np.ndarray,
    k_joint: float,
    joint_blocks: np.ndarray,
    joint_transposed: np.ndarray,
    gap_blocks: np.ndarray,
    block_pairs: np.ndarray,
    far: np.ndarray,
    which: np.ndarray,
    pair_blocks: np.ndarray,
    pair_positions: np.ndarray,
    rank_pairs: np.ndarray,
    rank_grads: np.ndarray,
    rank_k: np.ndarray,
    dof_position: np.ndarray,
    fixed_slots: np.ndarray,
    pair_slots: np.ndarray,
    spare_slot: int,
    max_low: int,
) -> tuple[bool, np.ndarray, np.ndarray, np.ndarray]:
    """``reduced.ReducedAssembler``'s banded matrix in one compiled call: the band (its layout,
    ``spare_slot`` + 1 values), Uᵀ (r, n) and C (r, r) of A = B + U C Uᵀ, r = 3·(far pairs) +
    (rank-one terms); (False, …) without assembling where r > ``max_low``. The far ones of the
    vertex pairs ``which`` (``far`` (T,) of every non-joint pair ``block_pairs``; blocks
    ``pair_blocks`` (K, 3, 3)) are split into the vertex blocks (:func:`split_far_pairs`), the
    rank-one terms (``rank_pairs`` (R, 2), ``rank_grads`` (R, 12), ``rank_k`` (R,)) into the
    module blocks (:func:`add_split_rank_one`) and the near pairs scattered with everything else
    (:func:`scatter_reduced_blocks`, the band's lower triangle): the vertex stiffness is
    ``axes`` (V, 3) on the diagonals, or ``vertex_blocks`` (V, 3, 3) where that is not empty.
    The numpy path it replaces made the same sums in the same order (the same bits)."""
    n_far = 0
    for p in range(which.shape[0]):
        if far[which[p]]:
            n_far += 1
    n_rank = rank_k.shape[0]
    n_low = 3 * n_far + n_rank
    n = dof_position.shape[0]
    band = np.zeros(spare_slot + 1)
    ut = np.zeros((n_low, n))
    c = np.zeros((n_low, n_low))
    if n_low > max_low:
        return False, band, ut, c
    if vertex_blocks.shape[0]:
        vertex = vertex_blocks.copy()
    else:
        vertex = np.zeros((axes.shape[0], 3, 3))
        for v in range(axes.shape[0]):
            for r in range(3):
                vertex[v, r, r] = axes[v, r]
    near = np.empty(which.shape[0] - n_far, np.int64)
    near_at = np.empty(which.shape[0] - n_far, np.int64)
    far_ends = np.empty((n_far, 2), np.int64)
    far_blocks = np.empty((n_far, 3, 3))
    far_positions = np.empty((n_far, 12), np.int64)
    f = 0
    m = 0
    for p in range(which.shape[0]):
        t = which[p]
        if far[t]:
            far_ends[f] = block_pairs[t]
            far_blocks[f] = pair_blocks[p]
            far_positions[f] = pair_positions[t]
            f += 1
        else:
            near[m] = t
            near_at[m] = p
            m += 1
    split_far_pairs(vertex, far_ends, far_blocks, jac, far_positions, ut, c)
    modules = module_blocks
    if n_rank:
        modules = module_blocks.copy()
        add_split_rank_one(modules, rank_pairs, rank_grads, rank_k)
    near_ends = np.empty((near.shape[0], 2), np.int64)
    near_blocks = np.empty((near.shape[0], 3, 3))
    near_slots = np.empty((near.shape[0], pair_slots.shape[1]), np.int64)
    for m in range(near.shape[0]):
        near_ends[m] = block_pairs[near[m]]
        near_blocks[m] = pair_blocks[near_at[m]]
        near_slots[m] = pair_slots[near[m]]
    scatter_reduced_blocks(
        band, jac, vertex, joint_diag, modules, joint_ends, k_joint, joint_blocks, joint_transposed, gap_blocks, False,
        near_ends, near_blocks, fixed_slots, near_slots, spare_slot,
    )  # fmt: skip
    for q in range(n_rank):
        row = 3 * n_far + q
        for s in range(2):
            for a in range(6):
                value = rank_grads[q, 6 * s + a]
                ut[row, dof_position[6 * rank_pairs[q, s] + a]] = value if s == 0 else -value
        c[row, row] = -rank_k[q]
    return True, band, ut, c


@_compiled
def barrier_pushes(
    offsets: np.ndarray,
    points: np.ndarray,
    distances: np.ndarray,
    beta: np.ndarray,
    masks: np.ndarray,
    sides: np.ndarray,
    gamma_beta: float,
    witness_above: float,
    n_modules: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The barrier forces of A module pairs within range: per pair the direction û (A, 3) —
    the closest points' p_i − p_j where the pair is separated by more than ``witness_above``
    (m; inf: never) and they are > 1e-12 apart, else the centroid offsets (any fixed axis for
    coincident centroids) — the force γ_β·β·û on module i, −γ_β·β·û on j, spread over each
    side's corners by its ``masks`` (2A, 4) (rows: the i sides, then the j sides, modules
    ``sides`` (2A,)) normalised to shares (2A, 4); returns (forces (4N, 3) N, û, shares):
    ``collision.contact.SelfCollision._forces``."""
    a = offsets.shape[0]
    u = np.empty((a, 3))
    for k in range(a):
        x0, x1, x2 = offsets[k, 0], offsets[k, 1], offsets[k, 2]
        size = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        if size < 1e-15:  # coincident centroids (deep overlap): any fixed axis
            x0, x1, x2, size = 1.0, 0.0, 0.0, 1.0
        u[k, 0], u[k, 1], u[k, 2] = x0 / size, x1 / size, x2 / size
        if distances[k] > witness_above:
            w0, w1, w2 = points[k, 0] - points[a + k, 0], points[k, 1] - points[a + k, 1], points[k, 2] - points[a + k, 2]
            w = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
            if w > 1e-12:
                u[k, 0], u[k, 1], u[k, 2] = w0 / w, w1 / w, w2 / w
    shares = np.empty((2 * a, 4))
    forces = np.zeros((4 * n_modules, 3))
    for row in range(2 * a):
        k = row if row < a else row - a
        sign = 1.0 if row < a else -1.0
        total = masks[row, 0] + masks[row, 1] + masks[row, 2] + masks[row, 3]
        for corner in range(4):
            shares[row, corner] = masks[row, corner] / total
            v = 4 * sides[row] + corner
            for c in range(3):
                forces[v, c] += shares[row, corner] * (sign * ((gamma_beta * beta[k]) * u[k, c]))
    return forces, u, shares


@_compiled
def open_barrier_contacts(
    rel: np.ndarray,
    cent: np.ndarray,
    sides: np.ndarray,
    points: np.ndarray,
    distances: np.ndarray,
    offsets: np.ndarray,
    d_min: float,
    d_max: float,
    beta_max: float,
    side: float,
    gamma_beta: float,
    n_modules: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The A pairs within range of regular modules, none of them penetrating (every distance in
    (d_min, d_max)), pushed along the contact normal at their closest points: what
    ``SelfCollision``'s contacts, forces and ``gap_gradients`` compute in numpy, in one loop.
    ``rel`` (N, 4, 3) corners relative to the centroids ``cent`` (N, 3), m; ``sides`` (2A,)
    modules i then j; ``points`` (2A, 3) closest points, m; ``distances`` (A,) m; ``offsets``
    (A, 3) c_i − c_j, m; ``side`` the modules' edge, m. Returns β and dβ/dd (A,) (the rational
    barrier, ``barrier.barrier_open``), the masks (2A, 4) (the closest points' clipped
    barycentric weights, normalised), and :func:`barrier_pushes`' forces (4N, 3) N, û (A, 3)
    and shares (2A, 4), and the gaps' gradients (A, 12) in module coordinates (û, Σ w r × û of
    module i, then −û, −Σ w r × û of module j)."""
    a = distances.shape[0]
    beta = np.empty(a)
    slope = np.empty(a)
    for k in range(a):
        beta[k], slope[k] = _open_barrier(distances[k], d_min, d_max, beta_max)
    masks = np.empty((2 * a, 4))
    scale = 2.0 / (side * side)
    for row in range(2 * a):
        m = sides[row]
        o0, o1, o2 = points[row, 0] - cent[m, 0], points[row, 1] - cent[m, 1], points[row, 2] - cent[m, 2]
        total = 0.0
        for b in range(4):
            w = 0.25 + scale * (rel[m, b, 0] * o0 + rel[m, b, 1] * o1 + rel[m, b, 2] * o2)
            masks[row, b] = max(w, 0.0)
            total += masks[row, b]
        for b in range(4):
            masks[row, b] = masks[row, b] / total
    forces, u, shares = barrier_pushes(offsets, points, distances, beta, masks, sides, gamma_beta, max(d_min, 0.0), n_modules)
    grads = np.empty((a, 12))
    for row in range(2 * a):
        k = row if row < a else row - a
        m = sides[row]
        sign = 1.0 if row < a else -1.0
        r0 = r1 = r2 = 0.0
        for b in range(4):
            r0 += shares[row, b] * rel[m, b, 0]
            r1 += shares[row, b] * rel[m, b, 1]
            r2 += shares[row, b] * rel[m, b, 2]
        u0, u1, u2 = u[k, 0], u[k, 1], u[k, 2]
        col = 0 if row < a else 6
        grads[k, col], grads[k, col + 1], grads[k, col + 2] = sign * u0, sign * u1, sign * u2
        grads[k, col + 3] = sign * (r1 * u2 - r2 * u1)
        grads[k, col + 4] = sign * (r2 * u0 - r0 * u2)
        grads[k, col + 5] = sign * (r0 * u1 - r1 * u0)
    return beta, slope, masks, forces, u, shares, grads


#: Array indices as unsigned integers: numba then leaves out the wrap-around of negative
#: indices, which otherwise keeps LLVM from vectorizing a loop; the arithmetic, and so every
#: bit, is the same (docs/performance.md, "A ninth day").
_INDEX = np.uint64


@_compiled
def banded_forward(factor: np.ndarray, ut: np.ndarray) -> None:
    """Each row of ``ut`` (r, n) ← L⁻¹ that row, in place, L the banded Cholesky factor
    ``factor`` (kd + 1, n) (LAPACK pbtrf's lower band layout): ``reduced.BandedCholesky``'s
    Vᵀ = (L⁻¹U)ᵀ (dtbtrs "N" on U's columns), and one forward solve of :func:`banded_solve`.
    Column by column, a zero entry skipped (dtbsv's order); every row takes column j of L in
    turn, so the column is read once for all rows."""
    kd, n = factor.shape[0] - 1, factor.shape[1]
    for column in range(n):
        j = _INDEX(column)
        pivot = factor[_INDEX(0), j]
        stop = _INDEX(min(kd, n - 1 - column) + 1)
        for each in range(ut.shape[0]):
            row = _INDEX(each)
            value = ut[row, j] / pivot
            ut[row, j] = value
            if value != 0.0:
                for d in range(_INDEX(1), stop):
                    ut[row, j + d] -= factor[d, j] * value


@_compiled
def banded_solve(factor: np.ndarray, dofs: np.ndarray, vt: np.ndarray, k: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """A⁻¹``rhs`` (n, m) in the natural order for A = L(I + V C Vᵀ)Lᵀ: ``factor`` (kd + 1, n)
    L in LAPACK's lower band layout, ``dofs`` (n,) the natural index of each permuted unknown,
    ``vt`` (r, n) = (L⁻¹U)ᵀ and ``k`` (r, r) = (I + C VᵀV)⁻¹C (r = 0: the band alone). Per
    column x = L⁻ᵀ(y − V K Vᵀy), y = L⁻¹b (``reduced.BandedCholesky.solve``: its two dtbtrs,
    the Woodbury term and both permutations in one pass)."""
    kd, n = factor.shape[0] - 1, factor.shape[1]
    r = vt.shape[0]
    y = np.empty(n)
    t = np.empty(r)
    out = np.empty(rhs.shape)
    for col in range(rhs.shape[1]):
        for p in range(n):
            y[p] = rhs[dofs[p], col]
        banded_forward(factor, y.reshape(1, n))
        if r:
            for a in range(r):
                acc = 0.0
                for p in range(_INDEX(n)):
                    acc += vt[_INDEX(a), p] * y[p]
                t[a] = acc
            for a in range(r):
                acc = 0.0
                for b in range(r):
                    acc += k[a, b] * t[b]
                for p in range(_INDEX(n)):
                    y[p] -= vt[_INDEX(a), p] * acc
        for column in range(n - 1, -1, -1):  # Lᵀx = y (dtbtrs "T": a dot product per row)
            j = _INDEX(column)
            acc = y[j]
            for d in range(_INDEX(1), _INDEX(min(kd, n - 1 - column) + 1)):
                acc -= factor[d, j] * y[j + d]
            y[j] = acc / factor[_INDEX(0), j]
        for p in range(n):
            out[dofs[p], col] = y[p]
    return out


def _fused_multiply_add_typed(typingctx: Any, a: Any, b: Any, c: Any) -> Any:
    """The typing and code of :data:`_fused_multiply_add` (a numba intrinsic)."""
    double = numba.core.types.float64

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        ir_double = llvmlite.ir.DoubleType()
        name = "llvm.fma.f64"
        function = builder.module.globals.get(name) or llvmlite.ir.Function(builder.module, llvmlite.ir.FunctionType(ir_double, [ir_double] * 3), name)
        return builder.call(function, args)

    return double(double, double, double), codegen


#: a·b + c rounded once, in compiled code (LLVM's ``llvm.fma.f64``: the processor's FMA
#: instruction where it has one, an exact library routine where not)
_fused_multiply_add = cast(Callable[[float, float, float], float], numba.extending.intrinsic(_fused_multiply_add_typed))


#: The axpy length unit that OpenBLAS's Haswell ``daxpy`` kernel fuses (its vector loop takes
#: each multiple of 16 entries with FMA instructions, the rest with a multiply and an add).
_FUSED_BLOCK = 16


@_compiled
def band_cholesky(factor: np.ndarray) -> int:
    """In place, the lower Cholesky factor L of the symmetric banded matrix held in ``factor``
    (kd + 1, n), LAPACK's lower band layout (entry (j + d, j) at [d, j]); returns 0, or the
    order of the first leading minor that is not positive definite (LAPACK's ``info``).

    LAPACK's unblocked ``dpbtf2`` (which ``dpbtrf`` runs for kd ≤ 64), column by column: the
    pivot √a_jj, the column below it scaled by 1/√a_jj, and the triangle below and right of it
    updated by that column's outer product, one axpy per column (BLAS ``dsyr``; a zero entry
    skipped). Called through scipy, LAPACK spends this in one short BLAS call per column
    updated, which on a narrow band costs more than the arithmetic. Each axpy fuses the
    multiply and add on its first multiple of ``_FUSED_BLOCK`` entries and rounds them apart on
    the rest, as OpenBLAS's Haswell ``daxpy`` does: where scipy's OpenBLAS runs that kernel
    (Haswell and Zen processors), L is ``scipy.linalg.lapack.dpbtrf``'s to the bit; elsewhere
    it agrees to round-off. Indices are unsigned (``_INDEX``) so the update loops vectorize."""
    kd, n = factor.shape[0] - 1, factor.shape[1]
    column_below = np.empty(max(kd, 1))
    zero, one = _INDEX(0), _INDEX(1)
    for at in range(n):
        j = _INDEX(at)
        pivot = factor[zero, j]
        if pivot <= 0.0:  # LAPACK's test: a NaN passes (and makes a NaN solution)
            return at + 1
        pivot = math.sqrt(pivot)
        factor[zero, j] = pivot
        below = _INDEX(min(kd, n - 1 - at))
        scale = 1.0 / pivot
        for d in range(zero, below):
            value = factor[d + one, j] * scale
            factor[d + one, j] = value
            column_below[d] = value
        for i in range(zero, below):  # column j + 1 + i, rows from its diagonal down
            if column_below[i] != 0.0:
                alpha = -1.0 * column_below[i]
                length = below - i
                target = j + one + i
                fused = length - length % _INDEX(_FUSED_BLOCK)
                for d in range(zero, fused):
                    factor[d, target] = _fused_multiply_add(alpha, column_below[i + d], factor[d, target])
                for d in range(fused, length):
                    factor[d, target] += alpha * column_below[i + d]
    return 0


#: ``banded_cholesky``'s outcomes besides 0 (factorized)
BAND_NOT_DEFINITE, LOW_RANK_NOT_DEFINITE, CAPACITANCE_SINGULAR, GRAM_SINGULAR = 1, 2, 3, 4


@_compiled
def _fortran_copy(matrix: np.ndarray) -> np.ndarray:
    """A Fortran-ordered copy of ``matrix`` (r, m) (what scipy's LAPACK wrappers hand LAPACK)."""
    out = np.empty((matrix.shape[1], matrix.shape[0])).T
    out[:, :] = matrix
    return out


@_compiled
def banded_cholesky(
    band: np.ndarray, kd: int, ut: np.ndarray, c: np.ndarray, shift: float, diagonals: np.ndarray, gram: np.ndarray
) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """``reduced.BandedCholesky``'s factorization of A = B + U C Uᵀ in one compiled call: B the
    band ``band`` ((kd + 1)·n + 1 values, its layout) plus σ = ``shift`` times each module's
    ``gram`` (N, 6, 6) Σ J_vᵀJ_v on its diagonal block (slots ``diagonals`` (36 N,); not read at
    σ = 0), U = ``ut``ᵀ (``ut`` (r, n)), ``c`` (r, r). Returns the outcome (0, or why A is not
    factorized: ``BAND_NOT_DEFINITE``, ``LOW_RANK_NOT_DEFINITE``, ``CAPACITANCE_SINGULAR``, or
    ``GRAM_SINGULAR``: VᵀV is singular and the definiteness of the low-rank part needs the
    eigenvalues, which the caller takes), L (kd + 1, n) Fortran order, Vᵀ = (L⁻¹U)ᵀ (r, n) and
    K = (I + C VᵀV)⁻¹C (r, r), on the values scipy's wrappers would get from
    ``ReducedAssembler._shifted``: L by :func:`band_cholesky` (LAPACK's own algorithm, scipy's
    bits where its OpenBLAS runs the Haswell kernels), the small dense ones by scipy's own LAPACK
    routines (``lapack``), so their factors to the bit."""
    n = ut.shape[1]
    r = ut.shape[0]
    values = band.copy()  # factorized in place (the band stays for the next shift); the spare slot takes the shift's upper entries
    if shift != 0.0:
        flat = gram.ravel()
        for i in range(diagonals.shape[0]):
            values[diagonals[i]] += shift * flat[i]
    factor = values[: (kd + 1) * n].reshape(n, kd + 1).T  # (kd + 1, n), Fortran order: the band's own layout
    vt = np.empty((r, n))
    k = np.empty((r, r))
    if band_cholesky(factor) != 0:
        return BAND_NOT_DEFINITE, factor, vt, k
    if r == 0:
        return 0, factor, vt, k
    vt[:, :] = ut
    banded_forward(factor, vt)
    vv = lapack.syrk_gram(vt)
    capacitance = np.eye(r) + c @ vv
    # definite iff I + R C Rᵀ is, R the upper Cholesky factor of VᵀV (``reduced._capacitance_definite``)
    upper = _fortran_copy(vv)
    if lapack.potrf(upper, True) != 0:
        return GRAM_SINGULAR, factor, vt, k
    for j in range(r):
        for i in range(j + 1, r):
            upper[i, j] = 0.0
    symmetric = _fortran_copy(np.eye(r) + (upper @ c) @ upper.T)
    if lapack.potrf(symmetric, False) != 0:
        return LOW_RANK_NOT_DEFINITE, factor, vt, k
    solution = _fortran_copy(c)
    if lapack.gesv(_fortran_copy(capacitance), solution) != 0:
        return CAPACITANCE_SINGULAR, factor, vt, k
    k[:, :] = solution
    return 0, factor, vt, k
