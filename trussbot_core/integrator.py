"""The simulator: each step solved to quasi-static equilibrium by a projected Newton loop.

One step of length dt (paper: 0.05 s) from vertices q₀ (V, 3) minimises the step's incremental
potential over rigid module motions (the paper's edges are ~700× stiffer than its joints, so
each module moves rigidly: a configuration change is ξ (6N,) = a translation and rotation per
module, δp = δt + δθ × (p − c) to first order, p = c + δt + exp(δθ)(p − c) when applied):

    E(q) = E_joint + ½γ_t Σ max(L − l, 0)² − (F_gravity + F_external)·q + γ_n Σ Φ(z)
           + ½(b/dt)|q − q₀|² + Σ_contacts D(u)      (+ the self-collision barrier)

0. A start at rest (its update under the last step's factorization below a tenth of
   ``newton_tol``: ``_update_at_rest``) ends the step at once. Otherwise the first iterate
   extrapolates the last step's rigid motion when that lowers E (``_predicted_start``), else
   it is q₀. With ``chord_moves`` > 0, up to that many moves from there are solved with the
   last step's factorization (one solve and one evaluation each, no assembly), each kept only
   if it meets Armijo's condition at its full capped length (``_chord_moves``).
1. At the iterate q: the total force F = −∇E (V, 3) and the residual r = JᵀF (6N,).
2. Hessian H = Jᵀ(K_joint + H_t + H_n + S_f + (b/dt)·I)J + H_c + G: joint springs (exact),
   taut tendons with their tension's geometric term (exact), the ground barrier, the friction
   potential's Hessian S_f, the collision barrier as rank-one terms, and each module's
   rotational geometric stiffness G_i = Σ_v (f_v·r_v)I − ½(f_v r_vᵀ + r_v f_vᵀ)
   (:func:`geometric_stiffness`); with ``k_torsion`` > 0 the joints' torsion springs
   (torsion.py: their torques as pure couples, their exact Hessian as module and joint blocks).
3. ξ = H⁻¹r; where H is not positive definite, a Levenberg–Marquardt shift, then G projected
   to its PSD part (``_definite_factorization``). Where the move would take a one-sided term
   across its kink to the stiff side (a slack tendon stretched, a sliding contact brought back
   to stick: ``Force.activations``), ξ is solved again with that side's spring in the model
   (semi-smooth Newton, by Woodbury on the same factors).
4. The move is capped at ``max_step`` per vertex (trust region) and shortened so that no pair of
   modules closes more than half its gap (``_collision_step_limit``), then accepted by an
   Armijo line search on E (``_line_search``; the collision forces enter as their work).
5. Stop when an update would move no vertex more than ``newton_tol`` at full length (the
   iterate is kept: it is within the tolerance of the next), or after
   ``newton_max_iter`` iterations (``StepInfo.iterations``, ``.residual``, ``.converged``).

The terms of E are forces of :mod:`trussbot_core.forcing`, one class each (``Simulator.forces``;
``Simulator.add_force`` adds one): the step loops over them for energy, forces and stiffness
and knows none of them by name. Each iterate is the exact rigid motion of every module
projected onto its regular tetrahedron (``rigid.move_and_project``): edge lengths hold to machine precision. Commanded tendon lengths move
towards their targets at ``tendon_speed`` (``_advance_tendons``). The reduced matrix is factorized
banded (``reduced.BandedCholesky``; far couplings as a low-rank term, split so that the band
stays definite), else dense or sparse. Divergence (non-finite state, a joint torn open by more
than a side, runaway motion, a Hessian indefinite under every shift) raises
``SimulationDiverged``. docs/simulator.md gives the equations.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import compiled
from .blas import limit_blas_threads
from .collision import CollisionResult, SelfCollision
from .config import Scenario
from .forces import gravity_forces, tendon_forces
from .forcing import (
    STICK_STIFFNESS,
    ContactState,
    Drag,
    Force,
    GroundFriction,
    JointSprings,
    Loads,
    ModeDrag,
    SelfContact,
    StepMatrix,
    Tendons,
    Term,
    tendon_blocks,
)
from .forcing import Ground as GroundBarrier
from .joints import JointPreload
from .newton import (
    LINE_SEARCH_HALVINGS,
    REST_FRACTION,
    SHIFTS,
    Direction,
    Iterate,
    energy_change,
    joined_activations,
    kinked_forces,
    largest_norm,
    line_search,
    switched_move,
)
from .reduced import BandedCholesky, DenseCholesky, Factorization, ReducedAssembler, RigidFrame, woodbury
from .rigid import (
    extrapolate_motion,
    extrapolate_motion_quadratic,
    geometric_stiffness,
    module_orientations,
    move_and_project,
    project_modules,
    regular_template,
    template_scales,
)
from .springs import SpringModel
from .topology import MODULE_EDGES
from .torsion import JointTorsion

__all__ = ["STICK_STIFFNESS", "Force", "SimulationDiverged", "Simulator", "StepInfo", "Term", "tendon_blocks"]

#: The stiffness of no global low-rank terms (read-only, shared: ``Direction.stiffness``).
_NO_STIFFNESS = np.zeros(0)
_NO_STIFFNESS.flags.writeable = False


class SimulationDiverged(RuntimeError):
    """The state became non-finite or physically meaningless; the message says when and why."""


def _stiffness_order(forces: list[Force]) -> list[int]:
    """Indices of ``forces`` in the order their stiffness is added (by ``stiffness_rank``,
    stable): a fixed summation order, so a run is reproducible to the bit."""
    return sorted(range(len(forces)), key=lambda i: forces[i].stiffness_rank)


@functools.lru_cache(maxsize=16)
def _shift_series(k_joint: float) -> tuple[tuple[tuple[float, ...], bool], ...]:
    """:meth:`Simulator._definite_factorization`'s shift series (N/m, σ = ``SHIFTS`` × k_joint),
    each with whether G is projected: the first three shifts on the exact matrix, then every
    shift on the projected one (made once: every iteration takes them)."""
    return ((0.0, *(s * k_joint for s in SHIFTS[:3])), False), ((0.0, *(s * k_joint for s in SHIFTS)), True)


@dataclass(frozen=True)
class StepInfo:
    """Diagnostics of one step. Lengths m, forces N, energy J. ``collision_pairs``: module pairs
    within the barrier range d_max; ``min_collision_distance``: the smallest distance over the
    broad-phase candidates (exact below d_max; beyond it possibly a separating-axis lower bound;
    inf without candidates). ``iterations``: Newton iterations taken; ``chord_moves``: moves
    taken before them with the last step's factorization; ``residual``: the largest vertex move
    of the last Newton update, m (≤ ``newton_tol`` when ``converged``)."""

    step: int
    time: float
    max_displacement: float
    spring_energy: float
    max_joint_gap: float
    contacts: int
    slipping: int
    collision_pairs: int
    min_collision_distance: float
    iterations: int = 0
    residual: float = 0.0
    converged: bool = True
    chord_moves: int = 0


class Simulator:
    """Quasi-static tendon-driven truss simulation of one ``Scenario`` (see module docstring).

    ``q`` (4N, 3) m is the current state; ``time`` s; ``steps``; tendons are commanded by name
    through their maximum lengths l_k (m), clipped to each tendon's [min_length, max_length].
    """

    def __init__(self, scenario: Scenario, collision_backend: str = "coal", blas_threads: int | None = 1) -> None:
        self.scenario = scenario
        self.blas_threads = blas_threads
        self.truss = scenario.truss
        self.params = scenario.params
        self.tendon_names = self.truss.tendon_names
        self._tendon_index = {n: k for k, n in enumerate(self.tendon_names)}
        self._springs = SpringModel(self.truss, self.params.k_edge, self.params.k_joint)
        self._conns = self.truss.connection_pairs()
        self._conn_first = np.ascontiguousarray(self._conns[:, 0], dtype=np.int64)  # the state check's joint ends
        self._conn_second = np.ascontiguousarray(self._conns[:, 1], dtype=np.int64)
        self._tendons = self.truss.tendon_pairs()
        pairs = np.concatenate([self._conns, self._tendons]).astype(np.int64)
        self._assembler = ReducedAssembler(pairs, self.truss.n_modules, joints=len(self._conns), k_joint=self.params.k_joint)
        self._limits = np.array([[t.min_length, t.max_length] for t in self.truss.tendons]).reshape(-1, 2)
        self._limit_pairs = [(float(lo), float(hi)) for lo, hi in self._limits]
        orient = module_orientations(scenario.q0)
        base = regular_template(self.truss.side)
        mirrored = base[[1, 0, 2, 3]]
        self._templates = np.where(orient[:, None, None] > 0, base[None], mirrored[None])
        self._template_scales = template_scales(self._templates)
        self._templates_t = np.ascontiguousarray(np.swapaxes(self._templates, 1, 2))
        p = self.params
        self._collision = (
            SelfCollision(
                self.truss.n_modules,
                self.collision_exclusions(),
                d_min=p.collision_d_min,
                d_max=p.collision_d_max,
                gamma_beta=p.gamma_beta,
                backend=collision_backend,
                margin=2.0 * p.max_step,
                exact_within=p.collision_d_max,  # farther pairs: a bound, resolved when they limit a step
                regular_side=self.truss.side,
                direction=p.collision_direction,
                **self._collision_shape(),
            )
            if p.self_collision
            else None
        )
        initial = np.array([t.length for t in self.truss.tendons], dtype=float)
        self._loads = Loads(gravity_forces(self.truss.module_mass, p.gravity))
        self._joint_springs = JointSprings(self._springs)
        self._tendon_force = Tendons(self._tendons, p.gamma_t, initial, p.tendon_max_tension)
        self._contact = None if self._collision is None else SelfContact(self._collision, p.gamma_beta)
        self._mode = ModeDrag(p.dt)
        self._friction = GroundFriction(p, self.truss.n_vertices) if (p.ground and p.friction and p.mu > 0) else None
        #: The step's forces in the order their forces are summed (:mod:`trussbot_core.forcing`).
        self.forces: list[Force] = [self._loads, self._joint_springs, self._tendon_force]
        self._preload = JointPreload(self._conns, p.joint_preload, p.joint_closure) if p.joint_preload > 0.0 and len(self._conns) else None
        self.forces += [self._preload] if self._preload is not None else []
        self.forces += [GroundBarrier(p)] if p.ground else []
        # the joints' torsion springs (torsion.py); none at k_torsion = 0 (the paper's model)
        self.forces += [JointTorsion(self.truss.connections[:, [0, 2]], scenario.q0, p.k_torsion)] if p.k_torsion > 0 else []
        self.forces += [self._contact] if self._contact is not None else []
        self.forces += [Drag(p.drag, p.dt), self._mode]
        self.forces += [self._friction] if self._friction is not None else []
        self._index_forces()
        self.reset()

    def _collision_shape(self) -> dict[str, Any]:
        """The SelfCollision keywords of the configured module shape (solid or open frame)."""
        p = self.params
        if p.collision_shape == "solid":
            return {}
        return {"shape": p.collision_shape, "frame": (p.frame_bar_radius, p.frame_corner_radius, p.frame_corner_length)}

    def collision_exclusions(self) -> np.ndarray:
        """(P, 2) module pairs never tested for collision: those sharing a joint, and those that
        touch in the assembled start configuration (e.g. the 2-DoF truss's modules 4 and 5,
        whose removed joint leaves their free corners coincident). Touching by construction is
        not a collision; a barrier there would blow them apart."""
        joined = self.truss.connected_module_pairs()
        probe = SelfCollision(self.truss.n_modules, joined, d_min=0.0, d_max=self.params.collision_d_max, backend="numpy", **self._collision_shape())
        res = probe.detect(self.scenario.q0)
        tol = 1e-9 * self.truss.side
        if len(res.pairs) and np.any(res.distances < -tol):
            k = int(np.argmin(res.distances))
            i, j = res.pairs[k]
            raise ValueError(
                f"{self.scenario.source}: modules {i} and {j} interpenetrate by {-res.distances[k]:.3g} m in the start "
                "configuration; a self-collision barrier cannot act on solids that already overlap"
            )
        touching = res.pairs[np.abs(res.distances) <= tol] if len(res.pairs) else np.zeros((0, 2), np.int64)
        return np.unique(np.sort(np.concatenate([joined, touching.reshape(-1, 2)]), axis=1), axis=0)

    # -- state ----------------------------------------------------------------------------------

    @property
    def q(self) -> np.ndarray:
        """(4N, 3) m: the current vertices, every module an exact regular tetrahedron."""
        return self._q

    @q.setter
    def q(self, value: np.ndarray) -> None:
        """Place every module's regular tetrahedron (its template) closest to the corners
        ``value`` (4N, 3), m (batched Kabsch: the state stays a set of rigid modules, which the
        step and the collision detector rely on). ValueError for a wrong shape or non-finite
        values."""
        value = np.asarray(value, dtype=float)
        if value.shape != (self.truss.n_vertices, 3):
            raise ValueError(f"q must have shape ({self.truss.n_vertices}, 3), got {value.shape}")
        if not np.isfinite(value).all():
            raise ValueError("q must be finite")
        self._q = project_modules(value, self._templates)
        self._previous_q: np.ndarray | None = None  # no motion to extrapolate from a placed state
        self._older_q: np.ndarray | None = None  # the state a step before that (``predictor`` "quadratic")
        self._last_factorization: Factorization | None = None  # nor a previous step's matrix

    def reset(self) -> None:
        """Back to the scenario's initial vertices and tendon lengths, time 0; no user loads,
        no mode drag."""
        self.q = self.scenario.q0
        self.time = 0.0
        self.steps = 0
        self._max_lengths = np.array([t.length for t in self.truss.tendons], dtype=float)
        self._targets = self._max_lengths.copy()
        self._start_centroid = self.q.mean(axis=0)
        self.last_info: StepInfo | None = None
        self._loads.external = np.zeros_like(self.q)
        for force in self.forces:
            force.reset(self.q)

    def add_force(self, force: Force) -> None:
        """Add a force (a :class:`~trussbot_core.forcing.Force`) to every following step; its
        forces are summed after the built-in ones."""
        if not isinstance(force, Force):
            raise TypeError(f"a force must be a trussbot_core.forcing.Force, got {type(force).__name__}")
        force.reset(self.q)
        self.forces.append(force)
        self._index_forces()
        self._last_factorization = None  # the matrix has a new term

    def _index_forces(self) -> None:
        """What the step keeps about :attr:`forces`, made again whenever the list changes: the
        order their stiffness is added in, the forces whose moves can switch a term on, and the
        self-contact term's place (``_contact_state``)."""
        self._stiffness_order = _stiffness_order(self.forces)
        self._kinked = kinked_forces(self.forces)
        self._contact_at = -1 if self._contact is None else self.forces.index(self._contact)

    @property
    def _max_lengths(self) -> np.ndarray:
        """(T,) current maximum lengths l_k, m: the tendon force's own array."""
        return self._tendon_force.max_lengths

    @_max_lengths.setter
    def _max_lengths(self, value: np.ndarray) -> None:
        self._tendon_force.max_lengths = value

    @property
    def external_forces(self) -> np.ndarray:
        """(V, 3) N, user loads added to every step's forces (e.g. a push or a payload); set it
        or write into it."""
        return self._loads.external

    @external_forces.setter
    def external_forces(self, value: np.ndarray) -> None:
        value = np.asarray(value, dtype=float)
        if value.shape != self._q.shape:
            raise ValueError(f"external_forces must have shape {self._q.shape}, got {value.shape}")
        self._loads.external = value

    @property
    def mode_drag(self) -> tuple[np.ndarray, float] | None:
        """(ŵ (V, 3) unit-norm pattern, c N·s/m) or None: a drag c·(ŵ·q̇) along one pattern of
        motion only (``forcing.ModeDrag``), which paces a driven mechanism — e.g. the ring's
        eversion under a couple — while every other mode stays quasi-static."""
        return self._mode.mode

    @mode_drag.setter
    def mode_drag(self, value: tuple[np.ndarray, float] | None) -> None:
        self._mode.mode = value

    def set_tendon_lengths(self, lengths: Mapping[str, float], immediately: bool = False) -> None:
        """Command maximum lengths l_k (m) by tendon name; values are clipped to the tendon's
        limits. The tendons move towards them at ``params.tendon_speed`` over the following
        steps, or at once with ``immediately`` (placing a tendon, not winding it).

        Unknown names or non-finite values raise ValueError (nothing is changed)."""
        updates = {}
        for name, value in lengths.items():
            if name not in self._tendon_index:
                raise ValueError(f"unknown tendon {name!r}; known: {self.tendon_names}")
            v = float(value)
            if not math.isfinite(v):
                raise ValueError(f"tendon {name!r}: length must be finite, got {value!r}")
            k = self._tendon_index[name]
            lo, hi = self._limit_pairs[k]
            updates[k] = min(max(v, lo), hi)  # plain floats: called every step by the drivers
        for k, v in updates.items():
            self._targets[k] = v
            if immediately:
                self._max_lengths[k] = v

    def tendon_max_lengths(self) -> np.ndarray:
        """(T,) current maximum lengths l_k, m (where the ramp towards the targets has got to)."""
        return self._max_lengths.copy()

    def tendon_targets(self) -> np.ndarray:
        """(T,) commanded maximum lengths, m."""
        return self._targets.copy()

    def tendon_lengths(self) -> np.ndarray:
        """(T,) actual vertex-to-vertex tendon lengths, m."""
        p = self._tendons
        return np.asarray(np.linalg.norm(self.q[p[:, 1]] - self.q[p[:, 0]], axis=1))

    def tendon_tensions(self) -> np.ndarray:
        """(T,) tendon tensions, N."""
        return tendon_forces(self.q, self._tendons, self._max_lengths, self.params.gamma_t, self.params.tendon_max_tension).tensions

    # -- the step -------------------------------------------------------------------------------

    def _step_matrix(self, it: Iterate, project: bool) -> StepMatrix:
        """The forces' parts of the reduced Hessian at ``it``, added in their ``stiffness_rank``
        order (:class:`~trussbot_core.forcing.StepMatrix`)."""
        matrix = StepMatrix(np.zeros((self.truss.n_vertices, 3)), project=project)
        for i in self._stiffness_order:
            self.forces[i].add_stiffness(it.terms[i], matrix)
        return matrix

    def _factorize(self, it: Iterate, shifts: Sequence[float] = (0.0,), project: bool = False) -> tuple[Factorization, StepMatrix]:
        """Factorization of the reduced Hessian at ``it``: Jᵀ(K_joint + the forces' vertex
        terms + σ·I)J + their rank-one and module terms + G, with the rotational geometric
        stiffness G of every module under the total force (its PSD part if ``project``), for the
        first shift σ of ``shifts`` (N/m) that makes it positive definite (LinAlgError if
        none); also the forces' parts it was made of."""
        matrix = self._step_matrix(it, project)
        diag = matrix.vertex_stiffness()
        blocks = geometric_stiffness(it.frame, it.force, project)
        for extra in matrix.module_blocks:
            blocks = blocks + extra
        joint_blocks = sum(matrix.joint_blocks[1:], matrix.joint_blocks[0]) if matrix.joint_blocks else None
        gap_blocks = sum(matrix.joint_gap_blocks[1:], matrix.joint_gap_blocks[0]) if matrix.joint_gap_blocks else None
        which, pair_blocks = matrix.joined_pair_blocks()
        factorization = self._assembler.assemble(
            it.frame,
            pair_blocks,
            diag,
            matrix.joined_rank_one(),
            which=which,
            module_blocks=blocks,
            joint_blocks=joint_blocks,
            shifts=shifts,
            joint_gap_blocks=gap_blocks,
        )
        return factorization, matrix

    def _newton_direction(self, it: Iterate) -> Direction:
        """ξ (6N,) solving H ξ = JᵀF at ``it`` with the exact Hessian H when it is positive
        definite; where it is not (negative curvature from the prestress: G), with G
        PSD-projected module by module, plus a Levenberg–Marquardt shift σ if that is not
        enough (σ = ``SHIFTS`` × k_joint per vertex coordinate, the first that factorizes):
        a descent direction either way. Global rank-one terms (the mode drag) by
        Sherman–Morrison (one) or Woodbury (several) on the same factors. If that move would
        switch on one-sided terms of forces that ask for it always (slack tendons it would
        stretch: ``Force.activations``), it is solved again with them in the model
        (:meth:`_switched`). The factors are kept for a retry (:meth:`_retry_direction`)."""
        rhs = it.reduced_force
        factorization, matrix = self._definite_factorization(it)
        shift = factorization.shift if isinstance(factorization, DenseCholesky | BandedCholesky) else 0.0
        exact = shift == 0.0 and not matrix.project
        x = solved = np.asarray(factorization.solve(rhs))
        reduced = [it.frame.reduce_forces(w) for w, _ in matrix.global_rank_one]
        rows = np.stack(reduced, axis=1) if reduced else np.zeros((len(rhs), 0))  # (6N, m)
        stiffness = np.array([c for _, c in matrix.global_rank_one]) if reduced else _NO_STIFFNESS
        if len(stiffness) == 1:
            g, c = reduced[0], matrix.global_rank_one[0][1]
            a_inv_g = np.asarray(factorization.solve(g))
            x = x - a_inv_g * (c * float(g @ x) / (1.0 + c * float(g @ a_inv_g)))
        elif len(stiffness) > 1:
            x = woodbury(solved, np.asarray(factorization.solve(rows)).reshape(rows.shape), rows, stiffness)
        direction = self._direction(it, x, factorization, rhs, rows, stiffness, exact, solved)
        switched = self._switched(it, direction, retry=False)
        return direction if switched is None else self._direction(it, switched, factorization, rhs, rows, stiffness, exact, solved)

    @staticmethod
    def _direction(
        it: Iterate,
        xi: np.ndarray,
        factorization: Factorization,
        rhs: np.ndarray,
        rows: np.ndarray,
        stiffness: np.ndarray,
        exact: bool,
        solved: np.ndarray,
    ) -> Direction:
        """The :class:`Direction` of the move ``xi`` at ``it`` (``solved``: the factors' A⁻¹rhs),
        with its vertex moves J ξ and their largest norm made once for every check of the move."""
        moves = it.frame.expand(xi)
        return Direction(xi, factorization, rhs, rows, stiffness, exact, moves, largest_norm(moves), solved)

    def _retry_direction(self, it: Iterate, plain: Direction) -> np.ndarray | None:
        """The move solved with the one-sided terms of the forces that ask for it only after a
        failed line search (sliding contacts the plain move would take back to stick), or None."""
        return self._switched(it, plain, retry=True)

    def _switched(self, it: Iterate, plain: Direction, retry: bool) -> np.ndarray | None:
        """ξ with the terms the plain move (capped at ``max_step``) would switch on, of the
        forces whose ``activate_on_retry`` is ``retry`` (:func:`~trussbot_core.newton.switched_move`)."""
        dq, update = plain.moves, plain.largest
        if update > self.params.max_step:
            dq = dq * (self.params.max_step / update)  # a new array: ``plain.moves`` is kept as it is
        return switched_move(plain, joined_activations(self._kinked, it, dq, retry))

    def _definite_factorization(self, it: Iterate) -> tuple[Factorization, StepMatrix]:
        """The factorization of :meth:`_newton_direction`'s matrix: exact, else shifted, else with
        the geometric stiffness projected, then shifted too (the first that is positive definite)."""
        for shifts, project in _shift_series(self.params.k_joint):
            try:
                return self._factorize(it, shifts, project)
            except np.linalg.LinAlgError:
                continue
        raise SimulationDiverged(f"step {self.steps + 1}: the reduced Hessian stays indefinite under every shift")

    def _collision_step_limit(self, q: np.ndarray, dq: np.ndarray, res: CollisionResult | None) -> float:
        """Largest fraction (≤ 1) of ``dq`` (V, 3) from ``q`` that closes no candidate pair's gap
        by more than half (conservative advancement: a pair cannot jump through the barrier
        range in one move); ``res`` the detection at ``q``. Pairs the detector only bounded
        (proven beyond d_max, no force) are resolved exactly here if a bound would limit the
        move, so the limit is the one the exact distances of all candidates give (an exact
        distance is at least its bound: a pair its bound did not limit stays unlimiting).
        One compiled loop (``compiled.collision_step_fraction``)."""
        detector = self._collision
        if detector is None or res is None or len(res.pairs) == 0:
            return 1.0
        d_min = self.params.collision_d_min
        moves = np.ascontiguousarray(dq, dtype=float)
        fraction, bounded = compiled.collision_step_fraction(moves, res.pairs, res.distances, res.exact, d_min)
        if bounded:
            loose = (~res.exact).nonzero()[0]
            distances = res.distances.copy()
            distances[loose] = detector.narrow_phase(q, res.pairs.take(loose, axis=0))[0]
            fraction = compiled.collision_step_fraction(moves, res.pairs, distances, np.ones_like(res.exact), d_min)[0]
        return float(fraction)

    def step(self) -> StepInfo:
        """Advance one time step ``params.dt``; returns diagnostics. Raises SimulationDiverged.

        BLAS runs single-threaded inside the step (``blas_threads``): its matrices are small,
        and BLAS threads only contend with each other there (docs/performance.md)."""
        if self.blas_threads is None:
            return self._step()
        changed = limit_blas_threads(self.blas_threads)  # try/finally: cheaper than a context manager
        try:
            return self._step()
        finally:
            for lib, count in changed:
                lib.set_num_threads(count)

    def _advance_tendons(self) -> None:
        """Move every tendon's maximum length towards its commanded target by at most
        ``tendon_speed``·dt (the servo winds at a finite speed)."""
        reach = self.params.tendon_speed * self.params.dt
        self._max_lengths = self._max_lengths + np.minimum(np.maximum(self._targets - self._max_lengths, -reach), reach)  # np.clip's values, fewer calls

    def _evaluate(self, q: np.ndarray) -> Iterate:
        """Energy (J), total force (V, 3) N and every force's term at the iterate ``q`` of the
        current step (each force summed in the order of :attr:`forces`)."""
        frame = RigidFrame(q)
        total = np.zeros(q.shape)
        terms = [force.evaluate(q, frame, total) for force in self.forces]
        energy = 0.0
        for term in terms:
            energy += term.energy
        return Iterate(q, frame, energy, total, tuple(terms))

    def _contact_state(self, it: Iterate) -> ContactState | None:
        """The self-collision force's findings at ``it`` (None without self-collision)."""
        if self._contact is None:
            return None
        at = self._contact_at
        if at >= len(self.forces) or self.forces[at] is not self._contact:  # the list was changed by hand
            at = self._contact_at = self.forces.index(self._contact)
        state: ContactState = it.terms[at].data
        return state

    def _step(self) -> StepInfo:
        p = self.params
        q0 = self._q
        if not compiled.all_finite(q0):
            raise SimulationDiverged(f"step {self.steps + 1}: the state holds non-finite vertex positions")
        self._advance_tendons()
        for force in self.forces:
            force.begin_step(q0)
        it = self._evaluate(q0)
        update = self._update_at_rest(it)
        converged = update <= REST_FRACTION * p.newton_tol
        chords = 0
        if not converged:
            it = self._predicted_start(it)
            if p.chord_moves:
                it, chords = self._chord_moves(it)
        iterations = 0
        while not converged and iterations < p.newton_max_iter:
            iterations += 1
            direction = self._newton_direction(it)
            self._last_factorization = direction.factorization if direction.exact else None
            update, scale = self._move_length(it, direction.xi, direction.moves, direction.largest)
            if update <= p.newton_tol and scale == 1.0:
                converged = True  # the iterate is within newton_tol of where Newton goes next: keep it
                break
            trial, accepted = self._line_search(it, direction.xi, scale)
            if not accepted and (retry := self._retry_direction(it, direction)) is not None:
                trial = self._line_search(it, retry, self._move_length(it, retry)[1])[0]
            it = trial
        q_new = it.q
        max_gap = self._check(q_new)
        for force in self.forces:
            force.end_step(q_new)
        self._older_q, self._previous_q, self._q = self._previous_q, q0, q_new
        self.steps += 1
        self.time = self.steps * p.dt
        self.last_info = self._step_info(it, q0, max_gap, iterations, update, converged, chords)
        return self.last_info

    def _update_at_rest(self, start: Iterate) -> float:
        """The largest vertex move (m) of the Newton update at the step's start solved with the
        last step's last factorization (a truss at rest hardly changes its matrix from one step
        to the next), or inf where there is none (a shifted or projected matrix is not kept: its
        smaller update would hide a slow drift along a soft mode), the step has global
        low-rank terms, or the move would be capped. Below ``REST_FRACTION`` × ``newton_tol`` the start
        is taken as converged without a new factorization (StepInfo.iterations 0)."""
        if self._last_factorization is None or self._mode.mode is not None:
            return math.inf
        xi = np.asarray(self._last_factorization.solve(start.reduced_force))
        update, scale = self._move_length(start, xi)
        return update if scale == 1.0 else math.inf

    def _predicted_start(self, start: Iterate) -> Iterate:
        """The step's first iterate: the start ``start`` moved on along the path the last steps
        took (a quasi-static path moves smoothly, so the extrapolation begins the Newton loop
        nearer its solution), if that lowers the energy and closes no collision gap by more than
        half; else ``start`` itself. ``predictor`` "linear": every module moved on by the last
        step's rigid motion; "quadratic": by the last two steps' motions extrapolated to second
        order (``rigid.extrapolate_motion_quadratic``), and where that is not taken (or there is
        no step before the last) the linear one."""
        if self._previous_q is None:
            return start
        if self.params.predictor == "quadratic" and self._older_q is not None:
            curved = extrapolate_motion_quadratic(self._older_q, self._previous_q, start.q, self._templates, self._template_scales, self._templates_t)
            taken = self._lower_start(start, curved)
            if taken is not None:
                return taken
        guess = extrapolate_motion(self._previous_q, start.q, self._templates, self._template_scales, self._templates_t)
        taken = self._lower_start(start, guess)
        return start if taken is None else taken

    def _chord_moves(self, it: Iterate) -> tuple[Iterate, int]:
        """The iterate after at most ``chord_moves`` moves from ``it`` solved with the last
        step's factorization, and how many were kept (a chord method: the matrix of the nearby
        state the last step converged to, no assembly, no factorization). Each move is capped
        as a Newton move (:meth:`_move_length`) and kept only if it meets Armijo's condition at
        that length; the first that does not hands over to the Newton loop. None are tried
        without a kept factorization or with global low-rank terms (as :meth:`_update_at_rest`)."""
        factorization = self._last_factorization
        if factorization is None or self._mode.mode is not None:
            return it, 0
        kept = 0
        while kept < self.params.chord_moves:
            xi = np.asarray(factorization.solve(it.reduced_force))
            trial, accepted = self._line_search(it, xi, self._move_length(it, xi)[1], halvings=0)
            if not accepted:
                break
            it, kept = trial, kept + 1
        return it, kept

    def _lower_start(self, start: Iterate, guess: np.ndarray) -> Iterate | None:
        """The iterate at ``guess`` (4N, 3) if the move there from ``start`` closes no collision
        gap by more than half and lowers the energy, else None."""
        contact = self._contact_state(start)
        if self._collision_step_limit(start.q, guess - start.q, None if contact is None else contact.result) < 1.0:
            return None
        trial = self._evaluate(guess)
        return trial if energy_change(start, trial) < 0.0 else None

    def _step_info(self, it: Iterate, q0: np.ndarray, max_gap: float, iterations: int, update: float, converged: bool, chords: int = 0) -> StepInfo:
        """The diagnostics of a step from ``q0`` that ended at the iterate ``it``."""
        contact = self._contact_state(it)
        friction = None if self._friction is None else it.terms[self.forces.index(self._friction)].data
        return StepInfo(
            step=self.steps,
            time=self.time,
            max_displacement=largest_norm(it.q - q0),
            spring_energy=self._spring_energy(it),
            max_joint_gap=max_gap,
            contacts=0 if self._friction is None else len(self._friction.start.at),
            slipping=0 if friction is None else int(np.count_nonzero(friction.slipping)),
            collision_pairs=0 if contact is None else contact.n_pairs,
            min_collision_distance=math.inf if contact is None else contact.min_distance,
            iterations=iterations,
            residual=update,
            converged=converged,
            chord_moves=chords,
        )

    def _spring_energy(self, it: Iterate) -> float:
        """The joints' energy at ``it``, J: their springs and, where set, the bands' preload."""
        energy: float = it.terms[self.forces.index(self._joint_springs)].data
        if self._preload is not None:
            energy += it.terms[self.forces.index(self._preload)].energy
        return energy

    def _move_length(self, it: Iterate, xi: np.ndarray, moves: np.ndarray | None = None, largest: float = math.nan) -> tuple[float, float]:
        """The largest vertex move of ``xi`` at ``it`` (m) and the fraction of it the step may
        take: capped at ``max_step`` (trust region) and by the collision-safe limit. ``moves``
        (V, 3) m and ``largest`` m: J ``xi`` and its largest row norm, if already made."""
        p = self.params
        if moves is None:
            dq = it.frame.expand(xi)
            update = largest_norm(dq)
        else:
            dq, update = moves, largest
        if not math.isfinite(update):
            raise SimulationDiverged(f"step {self.steps + 1}: non-finite Newton update")
        scale = min(1.0, p.max_step / update) if update > 0 else 1.0
        contact = self._contact_state(it)
        scale *= self._collision_step_limit(it.q, dq if scale == 1.0 else scale * dq, None if contact is None else contact.result)
        return update, scale

    def _line_search(self, it: Iterate, xi: np.ndarray, scale: float, halvings: int = LINE_SEARCH_HALVINGS) -> tuple[Iterate, bool]:
        """:func:`~trussbot_core.newton.line_search` along ``xi`` from ``it`` (at most
        ``halvings`` halvings), each trial the exact rigid motion projected onto the templates."""

        def trial(step: np.ndarray) -> Iterate:
            return self._evaluate(move_and_project(it.frame, step, self._templates, self._template_scales))

        return line_search(it, xi, scale, halvings, trial)

    def _check(self, q: np.ndarray) -> float:
        """Raise SimulationDiverged on a meaningless state; return the largest joint gap (m)."""
        side = self.truss.side
        drift, gap = compiled.state_extent(q, self._start_centroid, self._conn_first, self._conn_second)  # drift NaN if any coordinate is
        if not math.isfinite(drift):
            raise SimulationDiverged(f"step {self.steps + 1}: non-finite vertex positions")
        if drift > 1e3 * side * max(1, self.truss.n_modules):
            raise SimulationDiverged(f"step {self.steps + 1}: vertices ran away ({drift:.3g} m from the start along an axis)")
        if gap > side:  # 0 without joints
            raise SimulationDiverged(f"step {self.steps + 1}: a joint opened to {gap:.4g} m (> one side {side} m): the truss came apart")
        return gap

    def edge_errors(self) -> np.ndarray:
        """(N, 6) |edge length − side| of the current state, m."""
        m = self.q.reshape(-1, 4, 3)
        d = m[:, MODULE_EDGES[:, 0]] - m[:, MODULE_EDGES[:, 1]]
        return np.asarray(np.abs(np.linalg.norm(d, axis=2) - self.truss.side))
