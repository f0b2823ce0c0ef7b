"""Rigid geometry of the standard truss: the helix chain and its measurements.

The distinct joint points of a standard chain form one sequence ``a[k]``, ``k = -3 .. 2N-1``;
module ``i`` is ``(a[2i-3], a[2i-2], a[2i], a[2i+1])`` (docs/geometry.md). Every later
point is the intersection of three spheres of radius ``s`` around earlier points:

- even ``n``: around ``a[n-1], a[n-2], a[n-3]`` (``a[n]`` closes module ``n/2``'s v2 and module
  ``n/2 + 1``'s v1),
- odd ``n``: around ``a[n-1], a[n-3], a[n-4]`` (``a[n]`` completes module ``(n-1)/2``),

taking the root of the same orientation each time. The seed is module 0 plus the point
``a[-1]``, which lies on the circle at distance ``s`` from ``a[0]`` and ``a[-2]``; its angle on
that circle is the one free parameter: the four-bar mode. ``psi_odd`` (the angle between joints
``a[0]`` and ``a[4]`` seen from the sphere centre ``a[2]`` of window 0) names a member.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.optimize import brentq

from .collision import SelfCollision
from .params import N_PER_MM, ModelParams
from .springs import relax
from .topology import MODULE_EDGES, Truss, ring

#: Offset of ``a[0]`` in the stored point array (``a[-3]`` is row 0).
_OFFSET = 3


_Z = np.array([0.0, 0.0, 1.0])


def _cross3(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """u × v for two (3,) vectors: np.cross's arithmetic (and ``kernels.cross``'s, the batched
    form), without their per-call axis handling and stacking, ~5× slower on single vectors,
    which the chain builder crosses thousands of times."""
    return np.array([u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]])


def sphere_intersections(p1: np.ndarray, p2: np.ndarray, p3: np.ndarray, radius: float) -> np.ndarray:
    """Both points at distance ``radius`` from the three centres ``p1, p2, p3`` (each (3,)).

    Returns (2, 3): circumcentre ∓ height·unit normal. Raises ValueError if the spheres miss.
    """
    u, v = p2 - p1, p3 - p1
    normal = _cross3(u, v)
    nn = float(normal @ normal)
    if nn < 1e-300:
        raise ValueError("sphere centres are collinear")
    centre = p1 + (_cross3(normal, u) * (v @ v) + _cross3(v, normal) * (u @ u)) / (2.0 * nn)
    h2 = radius**2 - float((centre - p1) @ (centre - p1))
    if h2 < -1e-12 * radius**2:
        raise ValueError("spheres do not intersect: the chain cannot be built at this angle")
    h = np.sqrt(max(h2, 0.0)) / np.sqrt(nn)
    return np.stack([centre - h * normal, centre + h * normal])


def _orientation(p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, p3: np.ndarray) -> float:
    """Six times the signed volume of the tetrahedron p0 p1 p2 p3 (the triple product)."""
    return float((p1 - p0) @ _cross3(p2 - p0, p3 - p0))


def _seed(side: float, theta: float) -> np.ndarray:
    """a[-3..1] (5, 3): module 0 regular and a[-1] at angle ``theta`` on its circle."""
    s = side
    a_m3 = np.array([0.0, 0.0, 0.0])
    a_m2 = np.array([s, 0.0, 0.0])
    a_0 = np.array([s / 2, s * np.sqrt(3) / 2, 0.0])
    a_1 = np.array([s / 2, s * np.sqrt(3) / 6, s * np.sqrt(6) / 3])
    # a[-1]: circle of points at distance s from a[0] and a[-2], centred at their midpoint.
    mid = (a_0 + a_m2) / 2
    axis = (a_0 - a_m2) / np.linalg.norm(a_0 - a_m2)
    ref = _cross3(axis, _Z)
    ref /= np.linalg.norm(ref)
    other = _cross3(axis, ref)
    r = np.sqrt(s**2 - float((a_0 - mid) @ (a_0 - mid)))
    a_m1 = mid + r * (np.cos(theta) * ref + np.sin(theta) * other)
    return np.stack([a_m3, a_m2, a_m1, a_0, a_1])


def chain_points(n_modules: int, side: float, theta: float) -> np.ndarray:
    """Joint points a[-3..2N-1], shape (2N+3, 3), of the chain seeded at angle ``theta`` (rad)."""
    pts = np.empty((2 * n_modules + _OFFSET, 3))
    pts[:5] = _seed(side, theta)

    def a(k: int) -> np.ndarray:
        return np.asarray(pts[k + _OFFSET])

    sign_even = np.sign(_orientation(a(-3), a(-2), a(-1), a(0)))
    sign_odd = np.sign(_orientation(a(-3), a(-2), a(0), a(1)))
    for n in range(2, 2 * n_modules):
        if n % 2 == 0:
            centres = (a(n - 1), a(n - 2), a(n - 3))
            basis, sign = (a(n - 3), a(n - 2), a(n - 1)), sign_even
        else:
            centres = (a(n - 1), a(n - 3), a(n - 4))
            basis, sign = (a(n - 4), a(n - 3), a(n - 1)), sign_odd
        roots = sphere_intersections(*centres, side)
        signs = [np.sign(_orientation(*basis, r)) for r in roots]
        pts[n + _OFFSET] = roots[0] if signs[0] == sign else roots[1]
    return pts


def module_point_indices(n_modules: int) -> np.ndarray:
    """(N, 4) rows of ``chain_points`` holding module i's corners v0..v3."""
    i = np.arange(n_modules)[:, None]
    return np.asarray(2 * i + np.array([-3, -2, 0, 1])[None, :] + _OFFSET)


def vertices_from_points(points: np.ndarray, n_modules: int) -> np.ndarray:
    """(4N, 3) vertex array from the joint points (coincident copies at each joint)."""
    return np.asarray(points[module_point_indices(n_modules)].reshape(-1, 3))


def _psi_odd(points: np.ndarray) -> float:
    centre = points[2 + _OFFSET]
    u = points[0 + _OFFSET] - centre
    v = points[4 + _OFFSET] - centre
    return float(np.arccos(np.clip(u @ v / np.sqrt((u @ u) * (v @ v)), -1.0, 1.0)))


def four_bar_angles(points: np.ndarray) -> np.ndarray:
    """ψ_w of every complete window {w..w+3}, w = 0..N−4: angle a[2w]–a[2w+2]–a[2w+4], rad, (N−3,).

    ``points`` is a ``chain_points`` array (2N+3 rows). (a[2N−2] is the free corner v2 of the last
    module, not a joint of a window, so the angle centred at a[2N−4] is not included.)
    """
    n_windows = (len(points) - _OFFSET) // 2 - 3
    k = _OFFSET + 2 * np.arange(max(n_windows, 0))
    centre = points[k + 2]
    u = points[k] - centre
    v = points[k + 4] - centre
    cos = np.einsum("ij,ij->i", u, v) / np.sqrt(np.einsum("ij,ij->i", u, u) * np.einsum("ij,ij->i", v, v))
    return np.asarray(np.arccos(np.clip(cos, -1.0, 1.0)))


@lru_cache(maxsize=1)
def _psi_grid() -> tuple[np.ndarray, np.ndarray]:
    """ψ_odd on a grid of seed angles θ (scale-free), NaN where the chain cannot be built."""
    grid = np.linspace(-np.pi, np.pi, 721)
    values = np.full(len(grid), np.nan)
    for k, t in enumerate(grid):
        with contextlib.suppress(ValueError):
            values[k] = _psi_odd(chain_points(3, 1.0, float(t)))
    return grid, values


@lru_cache(maxsize=256)
def _theta_for_psi(psi_odd: float) -> float:
    """Seed angle θ that gives window 0 the four-bar angle ``psi_odd`` (scale-free)."""
    grid, psi = _psi_grid()
    vals = psi - psi_odd
    for k in range(len(grid) - 1):
        # the branch on which θ and ψ increase together; the other is its mirror image
        if np.isfinite(vals[k]) and np.isfinite(vals[k + 1]) and vals[k] < 0 < vals[k + 1]:
            return float(brentq(lambda t: _psi_odd(chain_points(3, 1.0, t)) - psi_odd, grid[k], grid[k + 1], xtol=1e-15))
    raise ValueError(f"no rigid chain has psi_odd = {np.degrees(psi_odd):.3f} deg")


def rigid_transform(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rotation R (3, 3) and translation t (3,) with dst ≈ src @ R.T + t (Kabsch)."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    h = (src - cs).T @ (dst - cd)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rot, cd - rot @ cs


@dataclass(frozen=True)
class Screw:
    """The rigid motion module i → module i+2 of a helix: angle (rad), axis, rise along it (m)."""

    angle: float
    axis: np.ndarray
    point: np.ndarray
    rise: float

    @property
    def twist_per_module(self) -> float:
        return self.angle / 2

    @property
    def rise_per_module(self) -> float:
        return self.rise / 2

    @property
    def modules_per_turn(self) -> float:
        return 2 * np.pi / self.twist_per_module


def screw_of(q: np.ndarray, module: int = 0) -> Screw:
    """Screw parameters of the rigid motion taking ``module`` to ``module + 2`` in ``q`` (4N, 3)."""
    src = q[4 * module : 4 * module + 4]
    dst = q[4 * module + 8 : 4 * module + 12]
    rot, t = rigid_transform(src, dst)
    angle = float(np.arccos(np.clip((np.trace(rot) - 1) / 2, -1.0, 1.0)))
    axis = np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]])
    axis /= np.linalg.norm(axis)
    rise = float(axis @ t)
    # a point on the axis: solve (I - R) p = t - rise*axis in the least-squares sense
    point = np.linalg.lstsq(np.eye(3) - rot, t - rise * axis, rcond=None)[0]
    if rise < 0:
        axis, rise = -axis, -rise
    return Screw(angle=angle, axis=axis, point=point, rise=rise)


def psi_odd_for_modules_per_turn(modules_per_turn: float) -> float:
    """The four-bar angle ψ_odd (rad) of the helix with the given modules per full turn."""

    def turns(psi: float) -> float:
        q = helix_chain_vertices(6, 1.0, psi_odd=psi)
        return screw_of(q, 0).modules_per_turn - modules_per_turn

    # modules per turn is symmetric under ψ_odd ↔ ψ_even and largest at the equal four-bar:
    # search the lower branch ψ_odd <= ψ_even.
    lo, hi = np.radians(20.0), equal_four_bar_psi()
    if not turns(lo) < 0 < turns(hi) + 1e-12:
        raise ValueError(f"no rigid helix has {modules_per_turn} modules per turn")
    return float(brentq(turns, lo, hi, xtol=1e-14))


@lru_cache(maxsize=1)
def equal_four_bar_psi() -> float:
    """ψ (rad) at which odd and even windows are equal (ψ_odd = ψ_even)."""

    def diff(psi: float) -> float:
        angles = four_bar_angles(chain_points(5, 1.0, _theta_for_psi(psi)))
        return float(angles[0] - angles[1])

    return float(brentq(diff, np.radians(30.0), np.radians(75.0), xtol=1e-15))


def align_to_axis(q: np.ndarray, screw: Screw) -> np.ndarray:
    """Rotate/translate ``q`` (V, 3) so the screw axis is the world x axis, centroid at origin."""
    x = screw.axis
    helper = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    y = np.cross(helper, x)
    y /= np.linalg.norm(y)
    z = np.cross(x, y)
    frame = np.stack([x, y, z])
    out = (q - screw.point) @ frame.T
    out -= out.mean(axis=0)
    return np.asarray(out)


def helix_chain_vertices(
    n_modules: int,
    side: float,
    psi_odd: float | None = None,
    modules_per_turn: float = 14.0,
    align: bool = False,
) -> np.ndarray:
    """(4N, 3) vertices (m) of the rigid helix chain.

    Give the four-bar angle ``psi_odd`` (rad) or, by default, ``modules_per_turn`` (14: the
    paper's helix). With ``align`` the helix axis becomes the x axis and the centroid the origin.
    """
    if psi_odd is None:
        psi_odd = _psi_for_turns_cached(round(float(modules_per_turn), 12))
    theta = _theta_for_psi(round(float(psi_odd), 15))
    q = vertices_from_points(chain_points(max(n_modules, 3), side, theta), max(n_modules, 3))[: 4 * n_modules]
    if align:
        q = align_to_axis(q, screw_of(helix_chain_vertices(6, side, psi_odd=psi_odd)))
    return q


@lru_cache(maxsize=64)
def _psi_for_turns_cached(modules_per_turn: float) -> float:
    return psi_odd_for_modules_per_turn(modules_per_turn)


# ---------------------------------------------------------------------------------------------
# measurements


def edge_lengths(q: np.ndarray) -> np.ndarray:
    """(N, 6) edge lengths (m) of every module in ``q`` (4N, 3)."""
    m = q.reshape(-1, 4, 3)
    d = m[:, MODULE_EDGES[:, 0]] - m[:, MODULE_EDGES[:, 1]]
    return np.asarray(np.linalg.norm(d, axis=2))


def module_regularity_error(q: np.ndarray, side: float) -> float:
    """Largest |edge length − side| over all modules, m."""
    return float(np.max(np.abs(edge_lengths(q) - side)))


def connection_gaps(truss: Truss, q: np.ndarray) -> np.ndarray:
    """(M,) distances (m) between the two corners of every connection."""
    p = truss.connection_pairs()
    return np.asarray(np.linalg.norm(q[p[:, 0]] - q[p[:, 1]], axis=1))


def module_centroids(q: np.ndarray) -> np.ndarray:
    """(N, 3) centroids of the modules, m."""
    return np.asarray(q.reshape(-1, 4, 3).mean(axis=1))


# ---------------------------------------------------------------------------------------------
# ring assembly


def _twist_corrected_helix(n_modules: int, side: float, psi_odd: float, twist_turns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The aligned helix (axis x) with its cross-section counter-rotated uniformly so that its
    twist over N modules becomes ``twist_turns`` full turns: arc position x (4N,) from 0, m,
    cross-section coordinates y, z (4N,), m, and the length of N modules' rise, m."""
    screw = screw_of(helix_chain_vertices(6, side, psi_odd=psi_odd))
    q = helix_chain_vertices(n_modules, side, psi_odd=psi_odd, align=True)
    length = n_modules * screw.rise_per_module
    x = q[:, 0] - q[:, 0].min()
    deficit = twist_turns * 2 * np.pi - n_modules * screw.twist_per_module
    a = deficit * x / length
    y = np.cos(a) * q[:, 1] - np.sin(a) * q[:, 2]
    z = np.sin(a) * q[:, 1] + np.cos(a) * q[:, 2]
    return x, y, z, length


def bent_helix(
    n_modules: int, side: float, psi_odd: float, twist_turns: int
) -> np.ndarray:
    """(4N, 3) closed start for a ring: the helix bent onto a circle in the xy plane.

    The aligned helix (axis x) is wrapped around a circle whose length equals N modules' rise;
    its cross-section is counter-rotated uniformly so the total twist over N modules becomes
    ``twist_turns`` full turns, letting the ends meet. Not an equilibrium: relax it.
    """
    x, y, z, length = _twist_corrected_helix(n_modules, side, psi_odd, twist_turns)
    radius = length / (2 * np.pi)
    phi = 2 * np.pi * x / length
    return np.stack([(radius + y) * np.cos(phi), (radius + y) * np.sin(phi), z], axis=1)


def _lobed_circle(length: float, lobes: int, tube_radius: float, samples: int) -> np.ndarray:
    """(samples, 3) closed curve of the given length: a circle in the xy plane whose points
    wind ``lobes`` times around it at ``tube_radius`` (a (1, lobes) torus curve), first point
    repeated last."""
    t = np.linspace(0.0, 2 * np.pi, samples)
    curve = np.stack(
        [np.cos(t) + tube_radius * np.cos(lobes * t) * np.cos(t), np.sin(t) + tube_radius * np.cos(lobes * t) * np.sin(t), tube_radius * np.sin(lobes * t)],
        axis=1,
    )
    scale = length / np.sum(np.linalg.norm(np.diff(curve, axis=0), axis=1))
    return np.asarray(curve * scale)


def _transported_frame(curve: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normals U and binormals V (each (S, 3)) of a parallel-transported (twist-free) frame
    along a closed polyline (S, 3)."""
    tangent = np.gradient(curve, axis=0)
    tangent[0] = tangent[-1] = curve[1] - curve[-2]
    tangent /= np.linalg.norm(tangent, axis=1)[:, None]
    normal = np.empty_like(tangent)
    helper = np.array([0.0, 0.0, 1.0]) if abs(tangent[0, 2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    normal[0] = np.cross(tangent[0], helper)
    normal[0] /= np.linalg.norm(normal[0])
    for k in range(1, len(curve)):  # sequential by nature: each frame transports the previous one
        u = normal[k - 1] - (normal[k - 1] @ tangent[k]) * tangent[k]
        normal[k] = u / np.linalg.norm(u)
    return normal, np.cross(tangent, normal)


def lobed_helix(n_modules: int, side: float, psi_odd: float, lobes: int, tube_radius: float, twist_turns: int, samples: int = 4001) -> np.ndarray:
    """(4N, 3) closed start for a ring: the helix's axis laid along a (1, ``lobes``) torus curve.

    The curve (:func:`_lobed_circle`, ``tube_radius`` in units of the mean radius) has the length
    of N modules' rise; the helix's cross-section is carried along it by parallel transport and
    counter-rotated uniformly so that its twist over N modules becomes ``twist_turns`` full turns.
    The ends then meet up to the transported frame's holonomy, which the relaxation closes.
    Not an equilibrium: relax it.
    """
    x, y, z, length = _twist_corrected_helix(n_modules, side, psi_odd, twist_turns)
    curve = _lobed_circle(length, lobes, tube_radius, samples)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(curve, axis=0), axis=1))])
    normal, binormal = _transported_frame(curve)
    at = np.clip(np.searchsorted(arc, x), 0, samples - 1)
    return np.asarray(curve[at] + y[:, None] * normal[at] + z[:, None] * binormal[at])


# ---------------------------------------------------------------------------------------------
# the prestressed ring: a closed helix, relaxed

DEFAULT_K_EDGE, DEFAULT_K_JOINT = ModelParams.k_edge, ModelParams.k_joint


@dataclass(frozen=True)
class RingStart:
    """A closed start for the ring: a helix (``modules_per_turn``; None = the equal four-bar,
    the most modules per turn a rigid helix has, 22.25) with its axis on a circle
    (``lobes`` = 0) or on a (1, ``lobes``) torus curve of relative ``tube_radius``, its twist
    corrected to ``turns`` full turns."""

    modules_per_turn: float | None
    turns: int
    lobes: int = 0
    tube_radius: float = 0.0

    def __str__(self) -> str:
        helix = "equal four-bar" if self.modules_per_turn is None else f"{self.modules_per_turn:g}/turn"
        axis = f"{self.lobes}-lobed torus curve r={self.tube_radius:g}" if self.lobes else "circle"
        return f"{helix} on a {axis}, {self.turns} turn(s)"


#: Closed starts for the ring, tried in order until one relaxes without overlapping modules.
#: The first is the ring of docs/geometry.md: the equal four-bar helix on a
#: 3-lobed torus curve, twist corrected to 2 turns. For N = 31 it relaxes to spring energy
#: 3.69e-4 (s = 1), mean centroid radius 1.96 s, largest joint gap 0.014 s, no overlap, and its
#: full spring Hessian has a 7th eigenvalue ≈ 0 (next 7.0e-5): an exact mechanism, the eversion
#: (docs/ring-gait.md). The others are the helix bent onto a plain circle (14…22.25 modules per
#: turn, 0…3 corrective turns); for N = 31, (18, 1) relaxes without overlap (energy 4.9e-4, a
#: soft mode but no mechanism). Other sizes take the first start that relaxes without overlap.
RING_STARTS: tuple[RingStart, ...] = (
    RingStart(None, 2, lobes=3, tube_radius=0.15),
    RingStart(18.0, 1),
    RingStart(18.0, 2),
    RingStart(14.0, 2),
    RingStart(18.0, 0),
    RingStart(14.0, 1),
    RingStart(18.0, 3),
    RingStart(None, 1),
    RingStart(None, 2),
)


#: Relaxation tolerance of the ring (largest vertex force / (k_edge·side), side-1 units).
RING_GTOL = 1e-11
#: Iterations of the ring's relaxation with the PSD model before the exact Hessian
#: (``springs.relax``): late enough that the 31-ring has converged before (its start state is
#: the PSD model's alone) and that other sizes are near equilibrium when it switches (the exact
#: Hessian from the start walks them to far states), early enough to spare them the PSD
#: model's linear convergence (docs/geometry.md has the iteration counts).
RING_EXACT_AFTER = 200


class RingAssemblyError(ValueError):
    """No closed start relaxed into a ring without overlapping modules."""


def _relax_ring(n_modules: int, start: RingStart, k_edge_mm: float, k_joint_mm: float) -> np.ndarray:
    """The ring from ``start`` at side 1, its springs (stiffness in N/mm) relaxed."""
    psi = equal_four_bar_psi() if start.modules_per_turn is None else psi_odd_for_modules_per_turn(start.modules_per_turn)
    if start.lobes:
        q0 = lobed_helix(n_modules, 1.0, psi, start.lobes, start.tube_radius, start.turns)
    else:
        q0 = bent_helix(n_modules, 1.0, psi, twist_turns=start.turns)
    # tight: largest vertex force 1e-9 (k_joint·gap ~ 2e-3) resolves the mechanism's
    # eigenvalue down to ~3e-11 (at 1.4e-7 it reads 2e-8)
    q, _, _ = relax(ring(n_modules, 1.0), q0, k_edge_mm, k_joint_mm, gtol=RING_GTOL, max_iter=20000, exact_after=RING_EXACT_AFTER)
    return q


def _overlap(n_modules: int, q: np.ndarray) -> float:
    """Deepest overlap (side units, ≥ 0) between modules that share no joint."""
    truss = ring(n_modules, 1.0)
    res = SelfCollision(n_modules, truss.connected_module_pairs(), d_min=0.0, d_max=0.05, backend="numpy").detect(q)
    return float(max(0.0, -res.min_distance)) if len(res.pairs) else 0.0


@lru_cache(maxsize=8)
def _relaxed_ring_unit(n_modules: int, allow_overlap: bool, k_edge_mm: float, k_joint_mm: float) -> np.ndarray:
    """Prestressed ring of side 1 (relaxed spring energy; only the stiffness ratio matters)."""
    tried = []
    for start in RING_STARTS:
        q = _relax_ring(n_modules, start, k_edge_mm, k_joint_mm)
        depth = _overlap(n_modules, q)
        if depth == 0.0 or allow_overlap:
            return q
        tried.append(f"{start}: overlap {depth:.3g} s")
    raise RingAssemblyError(f"no non-overlapping prestressed ring of {n_modules} modules from the starts tried ({'; '.join(tried)})")


def ring_vertices(
    n_modules: int, side: float, allow_overlap: bool = False, k_edge: float = DEFAULT_K_EDGE, k_joint: float = DEFAULT_K_JOINT
) -> np.ndarray:
    """(4N, 3) prestressed ring (m): a closed helix, its springs ``k_edge``, ``k_joint`` (N/m)
    relaxed (see RING_STARTS).

    Geometry is scale-free (all springs are quadratic), so it is relaxed at side 1 (stiffness in
    N/mm, the paper's numbers) and scaled. Raises RingAssemblyError if every start relaxes into
    overlapping modules, unless ``allow_overlap`` (then the first start's ring is returned: for
    K and R analysis only).
    """
    return _relaxed_ring_unit(n_modules, allow_overlap, k_edge / N_PER_MM, k_joint / N_PER_MM) * side


def place_on_ground(q: np.ndarray, height: float = 0.0, clearance: float = 1e-3) -> np.ndarray:
    """Rotate ``q`` so its flattest direction is vertical, centre it in x/y, lowest point at
    ``height + clearance`` (m)."""
    centred = q - q.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    frame = vt if np.linalg.det(vt) > 0 else vt * np.array([[1.0], [1.0], [-1.0]])
    out = centred @ frame.T
    out[:, 2] += height + clearance - out[:, 2].min()
    return np.asarray(out)
