"""The step's forces: one small protocol, one class per term of the incremental potential.

A :class:`Force` contributes to a Newton iterate of the step (``integrator.Simulator``) its
energy (J), its vertex forces (added into the iterate's (V, 3) total, N) and its part of the
reduced Hessian (:class:`StepMatrix`). Forces that lag something over a step (friction's
anchors, the drag's start) get :meth:`Force.begin_step` and :meth:`Force.end_step`. A new
force — a torsion spring at the joints, a pipe to climb — is one subclass added with
``Simulator.add_force``; the step loops over its forces and needs no other change.

Stiffness forms (all in N/m or N·m, what ``reduced.ReducedAssembler`` takes): per-vertex
diagonal or (3, 3) blocks, the tendons' vertex-pair blocks, rank-one couplings k·g gᵀ of two
modules' 12 rigid-motion unknowns, (6, 6) blocks per module, and global rank-one terms over
all unknowns (solved by Sherman–Morrison/Woodbury on the same factors). A piecewise force (the
tendons; friction, on a retry) also reports the terms a Newton move would switch to their stiff
branch (:class:`Activation`), so the step can take that stiffness into the move before it
overshoots past their kink.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from . import compiled
from .barrier import DEFAULT_BETA_MAX
from .collision import CollisionResult, SelfCollision
from .forces import (
    AnchoredFriction,
    TendonForces,
    slid_anchors,
    stalled_lengths,
)
from .params import ModelParams
from .reduced import RigidFrame, diagonal_blocks
from .springs import SpringModel

#: Tangential stiffness of a sticking ground contact, N/m (its elastic give: force / k_f).
STICK_STIFFNESS = 1e4


_SET = object.__setattr__


@dataclass(frozen=True, init=False, slots=True)
class Term:
    """One force's contribution at an iterate: ``energy`` J; ``work_forces`` (V, 3) N for a
    force that is not the gradient of its energy (it enters the line search as the work it
    does, see ``integrator``), else None; ``data``: what its stiffness and diagnostics need.
    Frozen, with slots and its own ``__init__`` (every force makes one per evaluation)."""

    energy: float
    data: Any = None
    work_forces: np.ndarray | None = None

    def __init__(self, energy: float, data: Any = None, work_forces: np.ndarray | None = None) -> None:
        _SET(self, "energy", energy)
        _SET(self, "data", data)
        _SET(self, "work_forces", work_forces)


#: The term of a force that contributes nothing at an iterate (shared: a Term is frozen).
NO_TERM = Term(0.0)


@dataclass
class StepMatrix:
    """The parts of the reduced Hessian the forces add at one iterate (the joint springs'
    constant part and the modules' rotational geometric stiffness are the integrator's).

    ``axes`` (V, 3) N/m: per-vertex stiffness on x, y, z; ``blocks`` (V, 3, 3) N/m, if a force
    needs full vertex blocks (then used instead of ``axes``, which it includes);
    ``pair_blocks``: (indices (K,) among the assembler's non-joint vertex pairs, blocks
    (K, 3, 3) N/m), e.g. the taut tendons; ``rank_one``: (module pairs (K, 2), g (K, 12),
    k (K,)); ``module_blocks`` (N, 6, 6); ``joint_blocks`` (M, 6, 6): each joint's off-diagonal
    block (rows the module of its first vertex); ``joint_gap_blocks`` (M, 3, 3) N/m: a
    symmetric stiffness on each joint's gap p_a − p_b (e.g. the bands' preload);
    ``global_rank_one``: (pattern (V, 3), c N/m) for a term c·(ŵ·δq)² over every vertex.
    ``project``: the step asks for PSD parts (the exact matrix was indefinite), which a force
    with indefinite curvature should give."""

    axes: np.ndarray
    blocks: np.ndarray | None = None
    pair_blocks: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    rank_one: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=list)
    module_blocks: list[np.ndarray] = field(default_factory=list)
    joint_blocks: list[np.ndarray] = field(default_factory=list)
    joint_gap_blocks: list[np.ndarray] = field(default_factory=list)
    global_rank_one: list[tuple[np.ndarray, float]] = field(default_factory=list)
    project: bool = False

    def full_blocks(self) -> np.ndarray:
        """(V, 3, 3) vertex blocks, created from ``axes`` on first use."""
        if self.blocks is None:
            self.blocks = diagonal_blocks(self.axes)
        return self.blocks

    def vertex_stiffness(self) -> np.ndarray:
        """What the assembler takes as its diagonal: ``blocks`` if any force made them, else ``axes``."""
        return self.axes if self.blocks is None else self.blocks

    def joined_pair_blocks(self) -> tuple[np.ndarray, np.ndarray]:
        """Every vertex-pair block as one (indices (K,), blocks (K, 3, 3)) pair."""
        if len(self.pair_blocks) == 1:
            return self.pair_blocks[0]
        if not self.pair_blocks:
            return np.zeros(0, np.int64), np.zeros((0, 3, 3))
        which, blocks = zip(*self.pair_blocks, strict=True)
        return np.concatenate(which), np.concatenate(blocks)

    def joined_rank_one(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Every rank-one coupling as one (pairs, g, k) triple, or None."""
        if not self.rank_one:
            return None
        if len(self.rank_one) == 1:
            return self.rank_one[0]
        pairs, grads, stiff = zip(*self.rank_one, strict=True)
        return np.concatenate(pairs), np.concatenate(grads), np.concatenate(stiff)


class Activation(NamedTuple):
    """Stiff branches of piecewise forces that a Newton move would enter from the soft side of
    their kink: a slack tendon it would stretch, a sliding ground contact it would bring back
    to stick. The step adds each to its quadratic model as a spring ½c(e + gᵀξ)² (semi-smooth
    Newton), exact on the stiff side of the kink, so the move stops where the term takes up
    load instead of overshooting along the softness the iterate's Hessian shows there.
    ``rows`` (6N, m): g = Jᵀw, the reduced gradient of each term's coordinate along w (m);
    ``stiffness`` c (m,) N/m; ``offset`` e (m,) m: where along g the added spring's force is
    zero (a tendon's stretch, ≤ 0; a contact's slip beyond its stick range, ≥ 0)."""

    rows: np.ndarray
    stiffness: np.ndarray
    offset: np.ndarray


class Force:
    """A term of the step's potential (the module docstring). Subclasses implement
    :meth:`evaluate`; the other hooks default to nothing. Forces are summed in the simulator's
    order, their stiffness in the order of ``stiffness_rank`` (then the simulator's order): a
    fixed order of floating-point sums, so runs repeat to the bit."""

    #: Where this force's stiffness is added among the others' (lower first).
    stiffness_rank = 0
    #: Whether the step takes this force's :meth:`activations` into every Newton move (False) or
    #: only into a retry after the plain move failed its line search (True).
    activate_on_retry = False

    def reset(self, q: np.ndarray) -> None:
        """Back to the start of a run at vertices ``q`` (V, 3), m (drop lagged state)."""

    def begin_step(self, q0: np.ndarray) -> None:
        """A step starts from ``q0`` (V, 3), m: lag what the step holds fixed."""

    def evaluate(self, q: np.ndarray, frame: RigidFrame, total: np.ndarray) -> Term:
        """Add this force at the iterate ``q`` (V, 3) m into ``total`` (V, 3) N; return its term."""
        raise NotImplementedError

    def add_stiffness(self, term: Term, matrix: StepMatrix) -> None:
        """Add the Hessian of this force's energy at ``term``'s iterate into ``matrix``."""

    def activations(self, term: Term, frame: RigidFrame, dq: np.ndarray) -> Activation | None:
        """The terms inactive at ``term``'s iterate that the linearised move ``dq`` (V, 3) m
        would switch on, or None (forces without a one-sided kink)."""
        return None

    def end_step(self, q: np.ndarray) -> None:
        """The step ended at ``q`` (V, 3), m: update the lagged state."""


class Loads(Force):
    """Gravity (eq. 12) and user loads: constant forces, energy −F·q."""

    def __init__(self, gravity: np.ndarray) -> None:
        self.gravity = gravity
        #: (V, 3) N, user loads added to every step's forces (e.g. a push or a payload).
        self.external = np.zeros_like(gravity)

    def evaluate(self, q: np.ndarray, frame: RigidFrame, total: np.ndarray) -> Term:
        return Term(float(compiled.summed_constant_loads(self.gravity, self.external, q, total)))


class JointSprings(Force):
    """The joint springs (eq. 1–4); the modules are rigid, so the edge springs do no work.
    Their stiffness is constant in k_joint and built into the assembler."""

    def __init__(self, springs: SpringModel) -> None:
        self.springs = springs

    def evaluate(self, q: np.ndarray, frame: RigidFrame, total: np.ndarray) -> Term:
        energy = self.springs.add_joint_forces(q, total)  # Jᵀ∇E_edge = 0: rigid modules
        return Term(energy, energy)


class Tendons(Force):
    """Length-controlled tendons (eq. 7): one-sided springs γ_t·max(L − l_k, 0) between vertex
    ``pairs`` (T, 2); ``max_lengths`` (T,) m is set by the simulator as the servos wind. With
    ``max_tension`` > 0 (N, the servo's stall torque / spool radius) the tension saturates
    below it (``forces.saturated_tension``) and a stalled spool stops winding after the step
    (``forces.stalled_lengths``)."""

    def __init__(self, pairs: np.ndarray, gamma_t: float, max_lengths: np.ndarray, max_tension: float = 0.0) -> None:
        self.pairs = np.ascontiguousarray(pairs, dtype=np.int64)
        self.gamma_t = gamma_t
        self.max_lengths = max_lengths
        self.max_tension = max_tension

    def evaluate(self, q: np.ndarray, frame: RigidFrame, total: np.ndarray) -> Term:
        forces, tensions, lengths, directions, energy = compiled.tendon_pull(q, self.pairs, self.max_lengths, self.gamma_t, self.max_tension, total)
        return Term(energy, TendonForces(forces, tensions, lengths, directions))

    def add_stiffness(self, term: Term, matrix: StepMatrix) -> None:
        matrix.pair_blocks.append(tendon_blocks(term.data, self.max_lengths, self.gamma_t, self.max_tension))

    def activations(self, term: Term, frame: RigidFrame, dq: np.ndarray) -> Activation | None:
        """The slack tendons that the move ``dq`` would stretch (its linearised change of their
        length, û·(δp_b − δp_a), exceeds their slack), at their stiffness as they go taut."""
        tendons: TendonForces = term.data
        taken, stretch = compiled.stretched_slack(tendons.tensions, tendons.lengths, tendons.directions, self.max_lengths, self.pairs, np.ascontiguousarray(dq, dtype=float))
        if not len(taken):
            return None
        # û·(δp_b − δp_a) as reduced rows J_bᵀû − J_aᵀû, one compiled loop (compiled.pair_direction_rows)
        rows = compiled.pair_direction_rows(frame.jac, self.pairs, taken, tendons.directions, frame.n_modules)
        # a tendon going taut starts on the linear branch of its tension (the knee is above zero)
        return Activation(rows, np.full(len(taken), self.gamma_t), stretch)

    def end_step(self, q: np.ndarray) -> None:
        if self.max_tension > 0.0:  # tendon_forces' lengths, to the bit
            lengths = compiled.tendon_pull(q, self.pairs, self.max_lengths, self.gamma_t, self.max_tension, np.zeros(q.shape))[2]
            self.max_lengths = stalled_lengths(lengths, self.max_lengths, self.gamma_t, self.max_tension)


def tendon_blocks(tendons: TendonForces, max_lengths: np.ndarray, gamma_t: float, max_tension: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Stiffness of the taut tendons: (indices (K,), Hessian blocks (K, 3, 3) N/m)
    γ_t·ûûᵀ + γ_t·max(1 − l_k/L, 0)·(I − ûûᵀ) (the tension's geometric term); slack ones add
    nothing. Torque-limited (``max_tension`` > 0): dT/dL·ûûᵀ + (T/L)(I − ûûᵀ)."""
    return compiled.taut_tendon_blocks(tendons.tensions, tendons.lengths, tendons.directions, max_lengths, gamma_t, max_tension)


class Ground(Force):
    """The ground's barrier (eq. 13–14) at every vertex, energy γ_n Σ Φ(z)."""

    def __init__(self, params: ModelParams) -> None:
        self.params = params

    def evaluate(self, q: np.ndarray, frame: RigidFrame, total: np.ndarray) -> Term:
        p = self.params
        stiffness, energy = compiled.ground_barrier_into(q, p.ground_height, p.gamma_n, p.ground_d_min, p.ground_d_max, DEFAULT_BETA_MAX, total)
        return Term(energy, stiffness)

    def add_stiffness(self, term: Term, matrix: StepMatrix) -> None:
        matrix.axes[:, 2] += term.data


class ContactState(NamedTuple):
    """What :class:`SelfContact` found at an iterate: the detection ``result``, the pairs in
    range ``n_pairs``, the smallest candidate distance ``min_distance`` m, and the barrier's
    rank-one stiffness (pairs (K, 2), g (K, 12), k (K,) N/m) or None."""

    result: CollisionResult | None
    n_pairs: int
    min_distance: float
    rank_one: tuple[np.ndarray, np.ndarray, np.ndarray] | None


class SelfContact(Force):
    """The self-collision barrier between modules (eq. 8–11). Its forces act along the contact
    direction chosen by the detector, not exactly along its potential's gradient, so they enter
    the line search as their work (``Term.work_forces``)."""

    def __init__(self, detector: SelfCollision, gamma_beta: float) -> None:
        self.detector = detector
        self.gamma_beta = gamma_beta

    def evaluate(self, q: np.ndarray, frame: RigidFrame, total: np.ndarray) -> Term:
        contact, grads = self.detector.contact_gradients(q, frame.centre, frame.r)
        res = self.detector.result
        if res is None or len(res.pairs) == 0:
            return Term(0.0, ContactState(res, 0, np.inf, None))
        dmin = float(res.min_distance)
        if not len(contact.pairs):  # no pair within range: no force
            return Term(0.0, ContactState(res, 0, dmin, None))
        total += contact.forces
        stiff = -self.gamma_beta * contact.slopes
        return Term(0.0, ContactState(res, len(contact.pairs), dmin, (contact.pairs, grads, stiff)), contact.forces)

    def add_stiffness(self, term: Term, matrix: StepMatrix) -> None:
        if term.data.rank_one is not None:
            matrix.rank_one.append(term.data.rank_one)


class Drag(Force):
    """The step's regulariser: a viscous drag (b/dt)(q − q₀), energy ½(b/dt)|q − q₀|². Its
    stiffness comes first, onto the Levenberg–Marquardt shift: (b/dt + σ) + the others."""

    stiffness_rank = -1

    def __init__(self, drag: float, dt: float) -> None:
        self.damping = drag / dt
        self.q0: np.ndarray | None = None

    def begin_step(self, q0: np.ndarray) -> None:
        self.q0 = q0

    def evaluate(self, q: np.ndarray, frame: RigidFrame, total: np.ndarray) -> Term:
        assert self.q0 is not None, "begin_step first"
        return Term(float(compiled.viscous_drag(q, self.q0, self.damping, total)))

    def add_stiffness(self, term: Term, matrix: StepMatrix) -> None:
        matrix.axes += self.damping


class ModeDrag(Force):
    """A drag c·(ŵ·q̇) along one pattern of motion only (force −(c/dt)(ŵ·Δq)ŵ), which paces a
    driven mechanism — e.g. the ring's eversion under a couple — while every other mode stays
    quasi-static. ``mode`` = (ŵ (V, 3) unit-norm pattern, c N·s/m), or None (off)."""

    def __init__(self, dt: float) -> None:
        self.dt = dt
        self.mode: tuple[np.ndarray, float] | None = None
        self.q0: np.ndarray | None = None

    def reset(self, q: np.ndarray) -> None:
        self.mode = None

    def begin_step(self, q0: np.ndarray) -> None:
        self.q0 = q0

    def evaluate(self, q: np.ndarray, frame: RigidFrame, total: np.ndarray) -> Term:
        if self.mode is None:
            return NO_TERM
        assert self.q0 is not None, "begin_step first"
        pattern, coefficient = self.mode
        along = float(np.einsum("vk,vk->", pattern, q - self.q0))
        total -= (coefficient / self.dt * along) * pattern
        return Term(0.5 * coefficient / self.dt * along * along)

    def add_stiffness(self, term: Term, matrix: StepMatrix) -> None:
        if self.mode is not None:
            matrix.global_rank_one.append((self.mode[0], self.mode[1] / self.dt))


@dataclass(frozen=True)
class FrictionStart:
    """What friction lags at a step's start: the ground-contact vertices ``at`` (C,), their
    ``anchors`` (C, 2) m and Coulomb limits ``caps`` (C,) = μ|N|, N."""

    at: np.ndarray
    anchors: np.ndarray
    caps: np.ndarray


class GroundFriction(Force):
    """Coulomb friction (eq. 15, corrected) as an elastic-plastic spring from each ground
    contact to its anchor, the normal force lagged from the step's start
    (``forces.anchored_friction``); after the step sliding contacts drag their anchors along
    (``forces.slid_anchors``), so a held truss does not creep. By default (``friction_stick``
    "retry") its stick branch enters a Newton move only on a retry: added to every move,
    contacts held at the edge of their stick range toggled between stick and slip from one
    iteration to the next and the 2-DoF truss stopped converging (docs/simulator.md, step 4).
    "every_move" adds it to every move, which the rings converge on in fewer iterations."""

    #: the default ("retry"); each instance follows its params' ``friction_stick``
    activate_on_retry = True

    def __init__(self, params: ModelParams, n_vertices: int) -> None:
        self.params = params
        self.activate_on_retry = params.friction_stick == "retry"
        self.anchors = np.full((n_vertices, 2), np.nan)
        self.start = FrictionStart(np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0))

    def reset(self, q: np.ndarray) -> None:
        self.anchors = np.full((len(q), 2), np.nan)

    def _normal(self, q: np.ndarray) -> np.ndarray:
        """The ground's normal force N (V,) N at ``q`` (V, 3) m: ``forces.ground_contact``'s, to
        the bit (``compiled.ground_barrier``)."""
        p = self.params
        return compiled.ground_barrier(np.ascontiguousarray(q, dtype=float), p.ground_height, p.gamma_n, p.ground_d_min, p.ground_d_max, DEFAULT_BETA_MAX)[0]

    def begin_step(self, q0: np.ndarray) -> None:
        p = self.params
        normal = self._normal(q0)
        at = (normal > 0.0).nonzero()[0]
        held = self.anchors.take(at, axis=0)
        fresh = np.isnan(held[:, 0])
        held[fresh] = q0[at[fresh], :2]  # a vertex that touches down anchors where it is
        self.start = FrictionStart(at, held, p.mu * normal.take(at))

    def evaluate(self, q: np.ndarray, frame: RigidFrame, total: np.ndarray) -> Term:
        s = self.start
        if not len(s.at):
            return NO_TERM
        forces, hessian, energy, slipping = compiled.anchored_friction(q, s.at, s.anchors, s.caps, STICK_STIFFNESS, total)
        return Term(energy, AnchoredFriction(forces, hessian, energy, slipping))

    def add_stiffness(self, term: Term, matrix: StepMatrix) -> None:
        friction: AnchoredFriction | None = term.data
        if friction is not None:  # full vertex blocks: the sliding contacts' tangent is anisotropic
            compiled.add_planar_blocks(matrix.full_blocks(), self.start.at, friction.stiffness)

    def activations(self, term: Term, frame: RigidFrame, dq: np.ndarray) -> Activation | None:
        """The sliding contacts that the move ``dq`` would take back along their slip û to
        within the stick range u₀ = μ|N|/k_f of the anchor, or through it: there the friction
        potential's curvature along û jumps from 0 to k_f, and the stick spring ½k_f(û·u)² is
        the exact model from the iterate's slip s = |u| down through the range (its zero offset
        s − u₀ makes its force μ|N| at the range's edge)."""
        friction: AnchoredFriction | None = term.data
        if friction is None or not np.count_nonzero(friction.slipping):  # count_nonzero: no ufunc reduction, unlike .any()
            return None
        s = self.start
        vertices, hats, offsets = compiled.sliding_back(s.at, friction.slipping, frame.centre, frame.r, s.anchors, s.caps, np.ascontiguousarray(dq, dtype=float), STICK_STIFFNESS)
        if not len(vertices):
            return None
        directions = np.zeros((len(vertices), 3))
        directions[:, :2] = hats
        rows = compiled.vertex_direction_rows(frame.jac, vertices, directions, frame.n_modules)  # frame.direction_rows, compiled
        return Activation(rows, np.full(len(vertices), STICK_STIFFNESS), offsets)

    def end_step(self, q: np.ndarray) -> None:
        """Contacts that slid drag their anchors along (to the stick range), vertices off the
        ground lose theirs, vertices that touched down get theirs at the next step's start."""
        s = self.start
        anchors = np.full_like(self.anchors, np.nan)
        if len(s.at):
            anchors[s.at] = slid_anchors(q.take(s.at, axis=0)[:, :2], s.anchors, s.caps, STICK_STIFFNESS)
            off = self._normal(q) <= 0.0
            anchors[off] = np.nan
        self.anchors = anchors
