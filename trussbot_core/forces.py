"""External and actuation forces (paper eq. 7, 12–15), each a small function on (V, 3) arrays.

All positions in metres, forces in newtons. Self-collision (eq. 8–11) lives in ``collision``;
the ground uses the same barrier β (eq. 13, ``barrier``), in its clamped formulation (fewer
numpy calls at every vertex of every iterate).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .barrier import clamped_barrier_with_derivative
from .kernels import norms


class TendonForces(NamedTuple):
    """Result of :func:`tendon_forces`: ``forces`` (V, 3) N, ``tensions`` (T,) N,
    ``lengths`` (T,) m (vertex-to-vertex), ``directions`` (T, 3) unit vectors a → b."""

    forces: np.ndarray
    tensions: np.ndarray
    lengths: np.ndarray
    directions: np.ndarray


#: A torque-limited tendon is linear up to this fraction of its limit, then saturates.
TENSION_KNEE = 0.9


def saturated_tension(stretch: np.ndarray, gamma_t: float, max_tension: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tension (T,) N, its slope dT/de (T,) N/m and energy (T,) J of tendons stretched by
    ``stretch`` e = max(L − l_k, 0) (T,) m under a servo that holds at most ``max_tension``
    T_max (N; 0 = unlimited: γ_t·e).

    Linear, γ_t·e, up to the knee T₁ = 0.9·T_max (e₁ = T₁/γ_t), then a smooth saturation
    T = T_max − c·exp(−γ_t(e − e₁)/c), c = T_max − T₁: C¹, increasing, never above T_max, and
    the gradient of its energy, so the Newton step's Hessian (the slope) stays consistent."""
    if max_tension <= 0.0:
        return gamma_t * stretch, np.full(len(stretch), gamma_t), 0.5 * gamma_t * stretch * stretch
    knee = TENSION_KNEE * max_tension
    c = max_tension - knee
    e1 = knee / gamma_t
    if not (stretch > e1).any():  # all below the knee (the usual case): the linear branch, same values
        return gamma_t * stretch, np.full(len(stretch), gamma_t), 0.5 * gamma_t * stretch * stretch
    over = np.maximum(stretch - e1, 0.0)
    decay = np.exp(-gamma_t * over / c)
    beyond = stretch > e1
    tension = np.where(beyond, max_tension - c * decay, gamma_t * stretch)
    slope = np.where(beyond, gamma_t * decay, gamma_t)
    low = np.minimum(stretch, e1)
    energy = 0.5 * gamma_t * low * low + np.where(beyond, max_tension * over - (c * c / gamma_t) * (1.0 - decay), 0.0)
    return tension, slope, energy


def stalled_lengths(lengths: np.ndarray, max_lengths: np.ndarray, gamma_t: float, max_tension: float) -> np.ndarray:
    """(T,) the servo's wound lengths l_k after a step ending at tendon ``lengths`` L (T,) m:
    a spool whose tendon pulls at the knee of its limit (``saturated_tension``) stalls, so it
    has wound in no farther than L − e₁ (back-driven if the load pulled it out beyond). With no
    limit (``max_tension`` 0) ``max_lengths`` unchanged."""
    if max_tension <= 0.0:
        return max_lengths
    return np.asarray(np.maximum(max_lengths, lengths - TENSION_KNEE * max_tension / gamma_t))


def tendon_forces(q: np.ndarray, pairs: np.ndarray, max_lengths: np.ndarray, gamma_t: float, max_tension: float = 0.0) -> TendonForces:
    """Eq. 7 as a one-sided spring: tension γ_t·(L − l_k) while L > l_k, else 0; with
    ``max_tension`` > 0 (N) the servo's torque limit saturates it (:func:`saturated_tension`).

    ``pairs`` (T, 2) vertex indices, ``max_lengths`` (T,) m, ``gamma_t`` N/m. The printed eq. 7
    applies a constant γ_t along the tendon; with γ_t = 50 N/mm (kg-N-mm reading) a constant
    force would be 50 N, so γ_t is read as the stiffness (length-control gain) of the tendon.
    A slack tendon (L ≤ l_k) exerts nothing. Each end is pulled towards the other.
    """
    if len(pairs) == 0:
        empty = np.zeros(0)
        return TendonForces(np.zeros_like(q), empty, empty, np.zeros((0, 3)))
    ends = pairs.T.ravel()  # (2T,) the a ends, then the b ends
    at_ends = q.take(ends, axis=0)
    d = at_ends[len(pairs):] - at_ends[: len(pairs)]
    lengths = norms(d)
    directions = d / np.maximum(lengths, 1e-15)[:, None]
    if max_tension > 0.0:
        tensions = saturated_tension(np.maximum(lengths - max_lengths, 0.0), gamma_t, max_tension)[0]
    else:
        tensions = gamma_t * np.maximum(lengths - max_lengths, 0.0)
    f = tensions[:, None] * directions  # zero for slack tendons: adding it changes no sum
    forces = np.zeros(q.shape)
    np.add.at(forces, ends, np.concatenate([f, -f]))
    return TendonForces(forces, tensions, lengths, directions)


def gravity_forces(module_mass: np.ndarray, g: float) -> np.ndarray:
    """Eq. 12: each module's weight m·g split equally over its 4 corners, (4N, 3) N (−z)."""
    forces = np.zeros((4 * len(module_mass), 3))
    forces[:, 2] = -np.repeat(np.asarray(module_mass, dtype=float) / 4.0, 4) * g
    return forces


@dataclass(frozen=True)
class GroundContact:
    """Ground barrier at every vertex: ``normal`` (V,) N along +z, ``stiffness`` (V,) N/m
    (−dN/dz ≥ 0, for the implicit step), ``in_contact`` (V,) bool (N > 0), ``heights`` (V,) m."""

    normal: np.ndarray
    stiffness: np.ndarray
    in_contact: np.ndarray
    heights: np.ndarray

    def forces(self) -> np.ndarray:
        out = np.zeros((len(self.normal), 3))
        out[:, 2] = self.normal
        return out


def ground_contact(q: np.ndarray, gamma_n: float, d_min: float, d_max: float, height: float = 0.0) -> GroundContact:
    """Eq. 13–14 with the repulsive barrier β of ``collision``: N = γ_n·β(d)·ẑ, d = z − height.

    The printed β is ≤ 0 (attractive) and vanishes for d_min = 0; the corrected β grows without
    bound (capped) as d → d_min and is zero with zero slope at d_max.
    """
    d = q[:, 2] - height
    beta, slope = clamped_barrier_with_derivative(d, d_min, d_max)
    normal = gamma_n * beta
    stiffness = -gamma_n * slope
    return GroundContact(normal=normal, stiffness=stiffness, in_contact=normal > 0.0, heights=d)


def tangential(v: np.ndarray) -> np.ndarray:
    """The part of (V, 3) vectors perpendicular to the ground normal ẑ."""
    out = v.copy()
    out[:, 2] = 0.0
    return out


def coulomb_friction(holding_force: np.ndarray, normal: np.ndarray, mu: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 15 with friction opposing sliding (as printed it adds along the displacement).

    ``holding_force`` (V, 3): for each vertex with a normal force (``normal`` (V,) N), the
    tangential force that keeps it at its contact anchor, obtained from the expected
    displacement of a step in which the vertex sticks. Coulomb's law: if its magnitude is
    ≤ μ|N| the vertex sticks and friction is that force; otherwise it slips and friction is
    μ|N| along it, i.e. against the sliding. Returns (friction (V, 3) N, sticking (V,) bool).
    The z component of ``holding_force`` is ignored; its x, y must be finite everywhere (zero
    where there is no contact will do): off the ground, friction is 0 times the holding force.
    """
    x, y = holding_force[:, 0], holding_force[:, 1]
    limit = mu * np.abs(normal)
    magnitude = np.sqrt(x * x + y * y)  # np.linalg.norm(tangential(holding_force), axis=1): same bits
    touching = normal > 0.0
    stick = touching & (magnitude <= limit)
    # friction = scale·f_t: 1 sticking, μ|N|/|f_t| slipping, 0 off the ground (one (V,) factor
    # instead of (V, 3) selections: f_t·1 and the capped f_t·(μ|N|/|f_t|) are the same bits)
    scale = np.where(stick, 1.0, np.where(touching, limit / np.maximum(magnitude, 1e-300), 0.0))
    friction = holding_force * scale[:, None]
    friction[:, 2] = 0.0
    return friction, stick


class AnchoredFriction(NamedTuple):
    """Result of :func:`anchored_friction` at C contact vertices: ``forces`` (C, 2) N (x, y),
    ``stiffness`` (C, 2, 2) N/m (the Hessian of the friction potential: k_f·I sticking,
    (μ|N|/|u|)(I − ûûᵀ) sliding), ``energy`` J, ``slipping`` (C,) bool (|u| beyond the stick
    range μ|N|/k_f)."""

    forces: np.ndarray
    stiffness: np.ndarray
    energy: float
    slipping: np.ndarray


def anchored_friction(planar: np.ndarray, anchors: np.ndarray, caps: np.ndarray, k_f: float) -> AnchoredFriction:
    """Coulomb friction as an elastic-plastic spring between each contact vertex and its anchor.

    ``planar`` (C, 2) m the vertices' ground-plane positions, ``anchors`` (C, 2) m where each
    sticks, ``caps`` (C,) N the Coulomb limits μ|N| (the normal force lagged from the step's
    start, as in Incremental Potential Contact), ``k_f`` N/m the stick stiffness. With slip
    u = x − a: f = −min(k_f, μ|N|/|u|)·u, i.e. a spring k_f while |f| < μ|N| and a force μ|N|
    against the slip beyond. This is the gradient of the convex, C¹ potential
    D(u) = ½k_f|u|² (|u| ≤ u₀ = μ|N|/k_f), μ|N|(|u| − u₀/2) beyond, whose Hessian (positive
    semi-definite) the Newton loop uses: with the secant min(k_f, μ|N|/|u|)·I instead it
    converges only linearly while a contact slides. The caller
    moves a slipping vertex's anchor to within u₀ of it after the step (the plastic slide), so
    a vertex held below the limit does not creep however many steps it is held. The step runs
    the same formulas as ``compiled.anchored_friction``, which is tested against this form.
    """
    u = planar - anchors
    size = np.sqrt(np.einsum("ck,ck->c", u, u))
    reach = caps / k_f  # u₀: the stick range
    slipping = size > reach
    secant = np.where(slipping, caps / np.maximum(size, 1e-300), k_f)
    energy = np.where(slipping, caps * (size - 0.5 * reach), 0.5 * k_f * size * size)
    # D's Hessian: k_f·I sticking; (μ|N|/|u|)(I − ûûᵀ) sliding (no stiffness along the slip)
    hat = u / np.maximum(size, 1e-300)[:, None]
    hessian = secant[:, None, None] * np.eye(2)
    hessian -= np.where(slipping, secant, 0.0)[:, None, None] * (hat[:, :, None] * hat[:, None, :])
    return AnchoredFriction(-secant[:, None] * u, hessian, float(energy.sum()), slipping)


def slid_anchors(planar: np.ndarray, anchors: np.ndarray, caps: np.ndarray, k_f: float) -> np.ndarray:
    """(C, 2) anchors after a step: a vertex farther than u₀ = μ|N|/k_f from its anchor drags it
    along to distance u₀ (it slid); the others keep theirs (they stuck)."""
    u = planar - anchors
    size = np.sqrt(np.einsum("ck,ck->c", u, u))
    reach = caps / k_f
    pull = np.where(size > reach, 1.0 - reach / np.maximum(size, 1e-300), 0.0)
    return np.asarray(anchors + pull[:, None] * u)
