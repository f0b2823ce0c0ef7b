"""Rigid-module kinematics: each module is a regular tetrahedron moved rigidly.

The step's unknowns are a translation and a rotation per module (``integrator``); this module
turns them into vertices and back: templates of the regular tetrahedron, the closest rigid
placement of corners (batched Kabsch), the exponential map, the exact rigid move projected onto
the templates without an SVD, the extrapolation of the last step's motion, and the rotational
geometric stiffness that the rotations add to the step's Hessian. Arrays: vertices (4N, 3) m,
module motions ξ (6N,) = (δt m, δθ rad) per module.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from . import compiled
from .reduced import RigidFrame

__all__ = [
    "POLAR_TOLERANCE",
    "extrapolate_motion",
    "extrapolate_motion_quadratic",
    "geometric_stiffness",
    "kabsch_extrapolation",
    "kabsch_quadratic_extrapolation",
    "module_orientations",
    "move_and_project",
    "move_modules",
    "project_modules",
    "regular_template",
    "rodrigues",
    "template_scales",
]


def regular_template(side: float) -> np.ndarray:
    """(4, 3) regular tetrahedron of side ``side`` centred at the origin, positive orientation."""
    t = np.array([[1.0, 1.0, 1.0], [1.0, -1.0, -1.0], [-1.0, 1.0, -1.0], [-1.0, -1.0, 1.0]])
    t *= side / (2.0 * np.sqrt(2.0))
    if np.linalg.det(t[1:] - t[0]) < 0:
        t = t[[1, 0, 2, 3]]
    return t


def module_orientations(q: np.ndarray) -> np.ndarray:
    """(N,) ±1: sign of det(v1−v0, v2−v0, v3−v0) of every module of ``q`` (4N, 3)."""
    m = q.reshape(-1, 4, 3)
    return np.asarray(np.sign(np.linalg.det(m[:, 1:] - m[:, :1])))


def project_modules(q: np.ndarray, templates: np.ndarray) -> np.ndarray:
    """Closest rigid placement of each module's template, batched Kabsch.

    ``q`` (4N, 3) m; ``templates`` (N, 4, 3) centred regular tetrahedra (with each module's
    orientation). Returns (4N, 3): every edge exactly the template's.
    """
    m = q.reshape(-1, 4, 3)
    centre = m.mean(axis=1, keepdims=True)
    h = np.einsum("nki,nkj->nij", templates, m - centre)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.einsum("nij,njk->nik", u, vt)))
    u[:, :, 2] *= d[:, None]
    rot = np.einsum("nij,njk->nik", u, vt)  # maps template rows: x_template @ rot
    return np.asarray((np.einsum("nki,nij->nkj", templates, rot) + centre).reshape(-1, 3))


#: Largest |XᵀX − I| (X = Tᵀ(m − c)/σ, see ``move_and_project``) for which one Newton–Schulz
#: iteration gives the polar factor to machine precision (its error is ~¾·err²).
POLAR_TOLERANCE = 1e-8


def rodrigues(theta: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices by the angle |θ| about θ/|θ| for rotation vectors ``theta`` (N, 3)
    (the exponential map, by scipy's ``Rotation.from_rotvec``: one compiled call). Its formulas
    are odd in θ's quaternion vector part, so ``rodrigues(-θ)`` is ``rodrigues(θ)`` transposed
    bit for bit (``move_and_project`` takes Rᵀ that way, contiguous)."""
    return np.asarray(Rotation.from_rotvec(theta).as_matrix()).reshape(-1, 3, 3)


def move_modules(q: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """Apply per-module rigid motions ``xi`` (6N,) = (δt, δθ) exactly: rotate each module about
    its centroid by |δθ| (Rodrigues) and translate it by δt. Returns (4N, 3)."""
    m = q.reshape(-1, 4, 3)
    centre = m.sum(axis=1, keepdims=True) * 0.25
    x = xi.reshape(-1, 6)
    moved = (m - centre) @ np.swapaxes(rodrigues(x[:, 3:]), 1, 2) + (centre + x[:, None, :3])
    return np.asarray(moved.reshape(-1, 3))


def template_scales(templates: np.ndarray) -> np.ndarray:
    """(N, 1, 1) σ = |T|²/3 of centred regular tetrahedra ``templates`` (N, 4, 3): TᵀT = σI."""
    return np.asarray((np.einsum("nkj,nkj->n", templates, templates) / 3.0)[:, None, None])


def move_and_project(
    frame: RigidFrame,
    xi: np.ndarray,
    templates: np.ndarray,
    scales: np.ndarray | None = None,
) -> np.ndarray:
    """``project_modules(move_modules(q, xi), templates)`` up to round-off for the configuration
    q of ``frame``, without an SVD when its modules are rigid placements of their ``templates``
    (N, 4, 3) up to round-off (every state the step produces). Returns (4N, 3).

    For a regular tetrahedron T (rows centred) TᵀT = σI, σ = |T|²/3, so for a placement
    m = TR₀ + c moved by the rotation R, Tᵀ(m − c)Rᵀ = σR₀Rᵀ, and Kabsch's rotation is the polar
    factor of X = Tᵀ(m − c)Rᵀ/σ: one Newton–Schulz step X(3I − XᵀX)/2 when |XᵀX − I| ≤
    ``POLAR_TOLERANCE`` and det X > 0; the centroid moves to c + δt. Any other input (a module
    deformed by more than that, or mirrored) takes the SVD of ``project_modules``. The
    Newton–Schulz path is one compiled loop over the modules (``compiled.polar_move``).
    ``scales`` (N, 1, 1) m²: the templates' :func:`template_scales`, if precomputed (the
    simulator builds them once).
    """
    scales = template_scales(templates) if scales is None else scales
    placed, polar = compiled.polar_move(frame.centre, frame.r, np.ascontiguousarray(xi, dtype=float), templates, scales.reshape(-1), POLAR_TOLERANCE)
    if polar:
        return placed
    x = xi.reshape(-1, 6)
    rot_t = rodrigues(-x[:, 3:])  # (N, 3, 3) Rᵀ
    moved = frame.r.reshape(-1, 4, 3) @ rot_t + (frame.centre[:, None, :] + x[:, None, :3])
    return project_modules(moved.reshape(-1, 3), templates)


def extrapolate_motion(
    before: np.ndarray,
    now: np.ndarray,
    templates: np.ndarray,
    scales: np.ndarray | None = None,
    transposed: np.ndarray | None = None,
) -> np.ndarray:
    """(4N, 3): the modules of ``now`` (4N, 3) moved on once more by the rigid motion that took
    them from ``before``: centroid c + (c − c_before), rotation R·R_beforeᵀ applied again about
    c (each module's placement rotation recovered from its ``templates`` (N, 4, 3), TᵀT = σI),
    then projected onto the templates (rigid to round-off). Rigid inputs take one compiled loop
    (``compiled.polar_extrapolation``: the projection is one Newton–Schulz step, as in
    :func:`move_and_project`); others the SVD. ``scales`` (N, 1, 1) m² and ``transposed``
    (N, 3, 4) m: the templates' :func:`template_scales` and C-contiguous transposes Tᵀ, if
    precomputed."""
    scales = template_scales(templates) if scales is None else scales
    placed, polar = compiled.polar_extrapolation(
        np.ascontiguousarray(before, dtype=float), np.ascontiguousarray(now, dtype=float), templates, scales.reshape(-1), POLAR_TOLERANCE
    )
    return placed if polar else kabsch_extrapolation(before, now, templates, scales, transposed)


def kabsch_extrapolation(
    before: np.ndarray, now: np.ndarray, templates: np.ndarray, scales: np.ndarray, transposed: np.ndarray | None = None
) -> np.ndarray:
    """:func:`extrapolate_motion` for any input, in numpy: the moved corners projected by the
    batched Kabsch SVD (``project_modules``); the reference its compiled path is tested against."""
    m0, m1 = before.reshape(-1, 4, 3), now.reshape(-1, 4, 3)
    c0, c1 = m0.mean(axis=1, keepdims=True), m1.mean(axis=1, keepdims=True)
    t_t = np.swapaxes(templates, 1, 2) if transposed is None else transposed
    rot0, rot1 = (t_t @ (m0 - c0)) / scales, (t_t @ (m1 - c1)) / scales  # row form: arms = T @ rot
    step = np.swapaxes(rot0, 1, 2) @ rot1
    return project_modules(((m1 - c1) @ step + (2.0 * c1 - c0)).reshape(-1, 3), templates)


def extrapolate_motion_quadratic(
    older: np.ndarray,
    before: np.ndarray,
    now: np.ndarray,
    templates: np.ndarray,
    scales: np.ndarray | None = None,
    transposed: np.ndarray | None = None,
) -> np.ndarray:
    """(4N, 3): the modules of ``now`` (4N, 3) moved on by their last two steps' rigid motions
    (from ``older`` to ``before`` to ``now``) extrapolated to second order, as a smooth path
    continues: centroid 3c₂ − 3c₁ + c₀, and the last step's rotation S₂ turned on by its change
    from the step before (S₂·S₁ᵀS₂ in row form; about a fixed axis the angle 3θ₂ − 3θ₁ + θ₀),
    then projected onto the templates. Rigid inputs take one compiled loop
    (``compiled.quadratic_extrapolation``), others :func:`kabsch_quadratic_extrapolation`;
    ``scales``, ``transposed`` as in :func:`extrapolate_motion`."""
    scales = template_scales(templates) if scales is None else scales
    placed, polar = compiled.quadratic_extrapolation(
        np.ascontiguousarray(older, dtype=float),
        np.ascontiguousarray(before, dtype=float),
        np.ascontiguousarray(now, dtype=float),
        templates,
        scales.reshape(-1),
        POLAR_TOLERANCE,
    )
    return placed if polar else kabsch_quadratic_extrapolation(older, before, now, templates, scales, transposed)


def kabsch_quadratic_extrapolation(
    older: np.ndarray, before: np.ndarray, now: np.ndarray, templates: np.ndarray, scales: np.ndarray, transposed: np.ndarray | None = None
) -> np.ndarray:
    """:func:`extrapolate_motion_quadratic` for any input, in numpy (batched rotations, the
    Kabsch SVD of ``project_modules``); the reference its compiled path is tested against."""
    t_t = np.swapaxes(templates, 1, 2) if transposed is None else transposed
    placements = [m.reshape(-1, 4, 3) for m in (older, before, now)]
    centres = [m.mean(axis=1, keepdims=True) for m in placements]
    rot0, rot1, rot2 = ((t_t @ (m - c)) / scales for m, c in zip(placements, centres, strict=True))  # row form
    step1, step2 = np.swapaxes(rot0, 1, 2) @ rot1, np.swapaxes(rot1, 1, 2) @ rot2
    step3 = step2 @ (np.swapaxes(step1, 1, 2) @ step2)
    c0, c1, c2 = centres
    return project_modules(((placements[2] - c2) @ step3 + (3.0 * c2 - 3.0 * c1 + c0)).reshape(-1, 3), templates)


def geometric_stiffness(frame: RigidFrame, force: np.ndarray, project: bool) -> np.ndarray:
    """(N, 6, 6) rotational geometric stiffness of every module under vertex forces ``force``
    (V, 3) N, in the rotation block: G_i = Σ_v (f_v·r_v) I − ½(f_v r_vᵀ + r_v f_vᵀ), N·m (r_v
    the arm from the centroid). It is the energy's curvature from the rotations themselves
    (p_v = c + exp(θ) r_v: −f·∂²p/∂θ²), which a Hessian of the vertex-space terms alone misses;
    without it Newton's method cycles on a prestressed truss. ``project``: its PSD part
    (negative eigenvalues set to 0)."""
    blocks = compiled.geometric_stiffness(force, frame.r)
    if project:
        w, v = np.linalg.eigh(blocks[:, 3:, 3:])
        blocks[:, 3:, 3:] = (v * np.maximum(w, 0.0)[:, None, :]) @ np.swapaxes(v, 1, 2)
    return blocks
