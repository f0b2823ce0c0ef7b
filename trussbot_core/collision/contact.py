"""Self-collision of tetrahedral modules: :class:`SelfCollision` runs the broad phase, the
separating-axis bound, the narrow phase and the barrier forces of the pairs within d_max.

This is the paper's Sec. III-B (eq. 8–11) with the corrections and the pipeline described in
docs/collision.md.
"""

from __future__ import annotations

import math
from typing import Literal, cast

import numpy as np

from .. import compiled
from ..barrier import DEFAULT_BETA_MAX, barrier_open, barrier_with_derivative, check_range
from ..kernels import cross
from .broad import BroadPhase
from .features import FEATURE_TOLERANCE, barycentric_weights, feature_mask, regular_barycentric_weights
from .narrow import BACKENDS, FrameNarrow, NarrowPhase, axis_gaps, near_points
from .result import NO_CONTACTS, CollisionForces, CollisionResult, Contacts

__all__ = ["DEFAULT_D_MAX", "DEFAULT_D_MIN", "DEFAULT_GAMMA_BETA", "SelfCollision", "gap_gradients"]

DEFAULT_D_MIN = 0.0
"""Default d_min, m: solid tetrahedra may touch but not overlap."""
DEFAULT_D_MAX = 2.0e-3
"""Default d_max, m (0.035 of the 57.5 mm module side; docs/collision.md)."""
DEFAULT_GAMMA_BETA = 1.0
"""Default barrier strength γ_β, N (paper: 1.0 in kg·N·mm units, i.e. 1 N)."""

Direction = Literal["centroid", "witness", "contact"]

_CIRCUMRADIUS = math.sqrt(6.0) / 4.0  # circumradius of the regular tetrahedron of unit edge


class SelfCollision:
    """Barrier forces between solid tetrahedral modules that do not share a joint.

    Parameters: ``n_modules`` N; ``excluded_pairs`` (P, 2) module pairs that share a joint (any
    order); ``d_min`` < ``d_max`` distances, m; ``gamma_beta`` γ_β, N; ``backend`` "coal" (GJK)
    | "numpy" (exact, slower) or any :data:`~.narrow.NarrowPhase` callable; ``direction`` "centroid" (paper) | "witness" | "contact" (the witness
    normal applied at the closest points through their barycentric weights: the exact gradient
    of the gap, so the barrier is the force of the potential γ_β·Φ(d)); ``beta_max`` barrier cap;
    ``feature_tol`` barycentric threshold of the closest-feature corners; ``margin`` (m) extra
    broad-phase reach; ``exact_within`` (m, ≥ d_max): candidate pairs whose separating-axis
    lower bound is already ≥ this skip the narrow phase (inf: every candidate is resolved);
    ``regular_side`` (m or None): every module is a regular tetrahedron of this edge length (up
    to round-off), so the closest features come from the closed-form
    :func:`regular_barycentric_weights` instead of a Cramer solve per point (None: any shape);
    ``shape`` "solid" (tetrahedra, ``backend``'s narrow phase) or "frame" (open frames of capsules,
    :class:`FrameNarrow` with ``frame`` = (bar radius, corner radius, corner length), m).
    """

    def __init__(
        self,
        n_modules: int,
        excluded_pairs: np.ndarray,
        d_min: float = DEFAULT_D_MIN,
        d_max: float = DEFAULT_D_MAX,
        gamma_beta: float = DEFAULT_GAMMA_BETA,
        backend: str | NarrowPhase = "coal",
        *,
        direction: str = "centroid",
        beta_max: float = DEFAULT_BETA_MAX,
        feature_tol: float = FEATURE_TOLERANCE,
        margin: float = 0.0,
        exact_within: float = np.inf,
        regular_side: float | None = None,
        shape: str = "solid",
        frame: tuple[float, float, float] | None = None,
    ) -> None:
        if n_modules < 1:
            raise ValueError(f"n_modules must be >= 1, got {n_modules}")
        check_range(d_min, d_max)
        if gamma_beta < 0.0 or beta_max <= 0.0:
            raise ValueError(f"need gamma_beta >= 0 and beta_max > 0, got {gamma_beta}, {beta_max}")
        if not (backend in BACKENDS if isinstance(backend, str) else callable(backend)):
            raise ValueError(f"backend must be one of {sorted(BACKENDS)} or a narrow-phase callable, got {backend!r}")
        if direction not in ("centroid", "witness", "contact"):
            raise ValueError(f"direction must be 'centroid', 'witness' or 'contact', got {direction!r}")
        ex = np.asarray(excluded_pairs, dtype=np.int64).reshape(-1, 2)
        if ex.size and (ex.min() < 0 or ex.max() >= n_modules):
            raise ValueError(f"excluded_pairs must index modules 0..{n_modules - 1}")
        self.n_modules = int(n_modules)
        self.d_min = float(d_min)
        self.d_max = float(d_max)
        self.gamma_beta = float(gamma_beta)
        self.beta_max = float(beta_max)
        #: the narrow phase's name (that of its class when one was passed)
        self.backend = backend if isinstance(backend, str) else type(backend).__name__
        self.direction = cast(Direction, direction)
        self.feature_tol = float(feature_tol)
        if margin < 0.0:
            raise ValueError(f"margin must be >= 0, got {margin}")
        #: extra broad-phase reach, m: pairs up to d_max + margin apart get distances (no force
        #: beyond d_max), so a caller can limit a step before a pair crosses the barrier range.
        self.margin = float(margin)
        if not exact_within >= d_max:
            raise ValueError(f"exact_within must be >= d_max = {d_max}, got {exact_within}")
        #: candidates proven at least this far apart (m) are not passed to the narrow phase
        self.exact_within = float(exact_within)
        self._broad_phase = BroadPhase(self.n_modules, ex)
        if regular_side is not None and not regular_side > 0.0:
            raise ValueError(f"regular_side must be > 0 (m) or None, got {regular_side}")
        #: edge length of the regular modules, m (None: general tetrahedra)
        self.regular_side = None if regular_side is None else float(regular_side)
        if shape not in ("solid", "frame"):
            raise ValueError(f"shape must be 'solid' or 'frame', got {shape!r}")
        #: "solid" tetrahedra (``backend``'s narrow phase) or an open "frame" (:class:`FrameNarrow` of
        #: ``frame`` = (bar radius, corner radius, corner length), m; its own exact distances)
        self.shape = shape
        if shape == "frame":
            self._narrow: NarrowPhase = FrameNarrow(*(frame or (1.5875e-3, 0.0, 0.0)))
        else:
            self._narrow = BACKENDS[backend]() if isinstance(backend, str) else backend
        #: how far a module reaches beyond its tetrahedron, m (bounds and cutoff widen by twice this)
        self._inflation = self._narrow.inflation if isinstance(self._narrow, FrameNarrow) else 0.0
        self.result: CollisionResult | None = None
        #: the forces of no pair (read-only, shared by every call that finds none)
        self._no_forces = _read_only_forces(self._forces(NO_CONTACTS))

    # -- phases --------------------------------------------------------------------------------

    def _modules(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (4 * self.n_modules, 3):
            raise ValueError(f"q must have shape ({4 * self.n_modules}, 3), got {q.shape}")
        if not compiled.all_finite(q):
            raise ValueError("q contains non-finite values")
        return q.reshape(self.n_modules, 4, 3)

    def cutoff(self, q: np.ndarray) -> float:
        """Broad-phase centroid cutoff 2R + d_max + margin, m; R = largest centroid–corner distance."""
        mods = self._modules(q)
        return self._cutoff(mods - mods.mean(axis=1)[:, None])

    def _cutoff(self, rel: np.ndarray) -> float:
        """Cutoff from the corners relative to their centroids ``rel`` (N, 4, 3), m; with
        ``regular_side`` also checks R against the regular circumradius s·√6/4."""
        radius = float(compiled.largest_row_norm(np.ascontiguousarray(rel, dtype=float).reshape(-1, 3)))
        if self.regular_side is not None and abs(radius - self.regular_side * _CIRCUMRADIUS) > 1e-6 * self.regular_side:
            raise ValueError(
                f"regular_side={self.regular_side} m but a module corner is {radius} m from its centroid "
                f"(regular: {self.regular_side * _CIRCUMRADIUS} m)"
            )
        return 2.0 * radius + 2.0 * self._inflation + max(self.d_max, 0.0) + self.margin

    def broad_phase(self, q: np.ndarray) -> np.ndarray:
        """Candidate pairs (K, 2), i < j, lexicographically sorted: centroid distance ≤
        :meth:`cutoff`, excluded pairs removed."""
        mods = self._modules(q)
        cent = mods.mean(axis=1)
        return self._broad(mods - cent[:, None], cent)[0]

    def _broad(self, rel: np.ndarray, cent: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Candidate pairs (K, 2) for corners ``rel`` (N, 4, 3) relative to centroids ``cent``
        (N, 3), m, with their centroid offsets c_i − c_j (K, 3), m, and squared lengths (K,), m²."""
        if self.n_modules < 2:
            return np.zeros((0, 2), dtype=np.int64), np.zeros((0, 3)), np.zeros(0)
        return self._broad_phase.candidates(cent, self._cutoff(rel))

    def narrow_phase(
        self, q: np.ndarray, pairs: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Backend distances for module ``pairs`` (K, 2) of ``q`` (4N, 3): signed d (K,), m, and
        closest points p_i, p_j (K, 3), m (no broad phase, no exclusion)."""
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        return self._narrow(self._modules(q), pairs)

    def detect(self, q: np.ndarray) -> CollisionResult:
        """Broad + narrow phase for vertices ``q`` (4N, 3), m; also stored in :attr:`result`."""
        return self._detect(self._modules(q))

    def _distances(
        self, mods: np.ndarray, pairs: np.ndarray, offsets: np.ndarray, lengths2: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Signed distances (K,) and exactness (K,) of ``pairs`` of modules ``mods`` (N, 4, 3)
        with centroid offsets (K, 3) and their squared lengths (K,) – the narrow phase for every
        pair whose separating-axis bound is below ``exact_within`` – then the rows (A,) with
        d < d_max and their closest points (2A, 3), m: p_i of each, then p_j."""
        k = len(pairs)
        if k == 0:
            return _NO_DISTANCES
        if not math.isfinite(self.exact_within):
            d, act, points = near_points(self._narrow, mods, pairs, self.d_max)
            return d, np.ones(k, dtype=bool), act, points
        d = axis_gaps(mods, pairs, offsets, lengths2)
        if self._inflation:
            d -= 2.0 * self._inflation  # a frame lies within its tetrahedron inflated by this
        exact = d < self.exact_within
        idx = exact.nonzero()[0]
        if not len(idx):
            return d, exact, idx, _NO_POINTS
        d[idx], near, points = near_points(self._narrow, mods, pairs.take(idx, axis=0), self.d_max)
        return d, exact, idx.take(near), points

    def _detect(
        self, mods: np.ndarray, cent: np.ndarray | None = None, rel: np.ndarray | None = None
    ) -> CollisionResult:
        """:class:`CollisionResult` of modules ``mods`` (N, 4, 3), m (stored in :attr:`result`),
        with what the forces of its pairs within d_max need (its :class:`Contacts`); ``cent``
        (N, 3) their centroids and ``rel`` (N, 4, 3) the corners relative to them, m (default:
        computed)."""
        if cent is None:
            cent = mods.sum(axis=1) * 0.25
        if rel is None:
            rel = mods - cent[:, None]
        return self._store(mods, rel, cent, *self._resolve(mods, cent, rel))

    def _store(
        self, mods: np.ndarray, rel: np.ndarray, cent: np.ndarray, pairs: np.ndarray, offsets: np.ndarray,
        d: np.ndarray, exact: np.ndarray, act: np.ndarray, points: np.ndarray,
    ) -> CollisionResult:  # fmt: skip
        """The :class:`CollisionResult` of :meth:`_resolve`'s findings (with the general path's
        :class:`Contacts` of the pairs within d_max), stored in :attr:`result`."""
        contacts = self._contacts(mods, rel, cent, pairs, offsets, d, act, points) if len(act) else NO_CONTACTS
        self.result = CollisionResult(pairs, d, exact, self.d_max, self.beta_max, contacts)
        return self.result

    def _resolve(
        self, mods: np.ndarray, cent: np.ndarray, rel: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Broad phase, separating-axis bound and narrow phase: the candidate pairs (K, 2), their
        centroid offsets (K, 3), distances (K,) and exactness (K,), the rows (A,) within d_max
        and their closest points (2A, 3), m."""
        pairs, offsets, lengths2 = self._broad(rel, cent)
        d, exact, act, points = self._distances(mods, pairs, offsets, lengths2)
        return pairs, offsets, d, exact, act, points

    def _contacts(
        self, mods: np.ndarray, rel: np.ndarray, cent: np.ndarray, pairs: np.ndarray, offsets: np.ndarray,
        d: np.ndarray, act: np.ndarray, points: np.ndarray,
    ) -> Contacts:  # fmt: skip
        """:class:`Contacts` of the candidate ``pairs`` (K, 2) at rows ``act`` (A ≥ 1,), d < d_max,
        with closest points ``points`` (2A, 3), m (of modules ``mods``, corners ``rel`` relative
        to centroids ``cent``; centroid ``offsets`` (K, 3) and distances ``d`` (K,) of all K)."""
        pairs_act = pairs.take(act, axis=0)
        sides = pairs_act.T.ravel()
        d_act = d.take(act)
        a = len(act)
        if d_act.min() > self.d_min:  # none penetrates: every pair is pushed at its closest features
            beta, slope = barrier_open(d_act, self.d_min, self.d_max, self.beta_max)
            masks = self._feature_sets(mods, rel, cent, sides, points)
            n_penetrating = 0
        else:
            beta, slope = barrier_with_derivative(d_act, self.d_min, self.d_max, self.beta_max)
            masks = np.ones((2, a, 4), dtype=float if self.direction == "contact" else bool)  # all four corners for the penetrating ones
            feature = (d_act > self.d_min).nonzero()[0]
            if len(feature):
                both = np.concatenate([feature, feature + a])
                found = self._feature_sets(mods, rel, cent, sides.take(both), points.take(both, axis=0))
                masks[:, feature] = found.reshape(2, -1, 4)
            masks = masks.reshape(2 * a, 4)
            n_penetrating = a - len(feature)
        return Contacts(act, pairs_act, sides, d_act, offsets.take(act, axis=0), beta, slope, masks, points, n_penetrating)

    def _feature_sets(
        self, mods: np.ndarray, rel: np.ndarray, cent: np.ndarray, sides: np.ndarray, points: np.ndarray
    ) -> np.ndarray:
        """:func:`closest_vertex_sets` (M, 4) of ``points`` (M, 3), m, on modules ``sides`` (M,)."""
        if self.regular_side is None:
            weights = barycentric_weights(mods.take(sides, axis=0), points)
        else:
            offsets = points - cent.take(sides, axis=0)
            weights = regular_barycentric_weights(rel.take(sides, axis=0), offsets, self.regular_side)
        if self.direction == "contact":  # the closest point's own weights (≥ 0, summing to 1)
            clipped = np.maximum(weights, 0.0)
            return np.asarray(clipped / clipped.sum(axis=1, keepdims=True))
        return feature_mask(weights, self.feature_tol)

    def forces_from(self, q: np.ndarray, result: CollisionResult) -> np.ndarray:
        """Per-vertex forces (4N, 3), N, for a :class:`CollisionResult` of the same ``q``."""
        return self._forces_from(self._modules(q), result).forces

    def _forces_from(self, mods: np.ndarray, result: CollisionResult) -> CollisionForces:
        act = np.flatnonzero(result.distances < result.d_max)
        pairs = result.pairs[act]
        d_act = result.distances[act]
        cent = mods.sum(axis=1) * 0.25
        # the general barrier: a result of another detector may hold distances ≥ this d_max
        beta, slope = barrier_with_derivative(d_act, self.d_min, self.d_max, self.beta_max)
        masks = np.concatenate([result.vertices_i[act], result.vertices_j[act]])
        points = np.concatenate([result.points_i[act], result.points_j[act]])
        offsets = cent[pairs[:, 0]] - cent[pairs[:, 1]]
        n_penetrating = int(np.count_nonzero(~(d_act > self.d_min)))
        return self._forces(Contacts(act, pairs, pairs.T.ravel(), d_act, offsets, beta, slope, masks, points, n_penetrating))

    def _forces(self, contacts: Contacts) -> CollisionForces:
        """Barrier forces of the pairs ``contacts`` (:class:`CollisionForces`)."""
        a = len(contacts.rows)
        if not a:
            none = np.zeros((0, 4))
            return CollisionForces(np.zeros((self.n_modules * 4, 3)), np.zeros((0, 2), np.int64), np.zeros(0), np.zeros((0, 3)), none, none)
        # the contact points' direction only for separated pairs: for overlaps, p_i − p_j points *into* the other body
        witness_above = max(self.d_min, 0.0) if self.direction in ("witness", "contact") else math.inf
        forces, u, share = compiled.barrier_pushes(
            np.ascontiguousarray(contacts.offsets, dtype=float),
            np.ascontiguousarray(contacts.points, dtype=float),
            np.ascontiguousarray(contacts.distances, dtype=float),
            np.ascontiguousarray(contacts.beta, dtype=float),
            np.ascontiguousarray(contacts.masks, dtype=float),
            np.ascontiguousarray(contacts.sides, dtype=np.int64),
            self.gamma_beta,
            witness_above,
            self.n_modules,
        )
        return CollisionForces(forces, contacts.pairs, contacts.slope, u, share[:a], share[a:])

    def forces(self, q: np.ndarray) -> np.ndarray:
        """Self-collision forces (4N, 3), N, on vertices ``q`` (4N, 3), m; see :attr:`result`."""
        return self.contact_forces(q).forces

    def contact_forces(
        self, q: np.ndarray, centroids: np.ndarray | None = None, arms: np.ndarray | None = None
    ) -> CollisionForces:
        """Detection (stored in :attr:`result`) and barrier forces for vertices ``q`` (4N, 3), m,
        with the per-pair terms a stiffness needs (:class:`CollisionForces`).

        A caller that has them may pass the module ``centroids`` (N, 3), m, as computed here
        (``q.reshape(N, 4, 3).sum(axis=1) * 0.25``), and the ``arms`` (4N, 3), m, each vertex
        minus its module's centroid (e.g. ``reduced.RigidFrame(q)``'s ``centre`` and ``r``);
        the result is that of ``contact_forces(q)`` when they hold those bits."""
        mods = self._modules(q)
        self._check_frame(centroids, arms)
        return self._forces(self._detect(mods, centroids, None if arms is None else arms.reshape(self.n_modules, 4, 3)).contacts)

    def _check_frame(self, centroids: np.ndarray | None, arms: np.ndarray | None) -> None:
        """ValueError unless ``centroids`` is (N, 3) and ``arms`` (4N, 3) (or None)."""
        if centroids is not None and centroids.shape != (self.n_modules, 3):
            raise ValueError(f"centroids must have shape ({self.n_modules}, 3), got {centroids.shape}")
        if arms is not None and arms.shape != (4 * self.n_modules, 3):
            raise ValueError(f"arms must have shape ({4 * self.n_modules}, 3), got {arms.shape}")

    def contact_gradients(self, q: np.ndarray, centroids: np.ndarray, arms: np.ndarray) -> tuple[CollisionForces, np.ndarray]:
        """:meth:`contact_forces` of vertices ``q`` (4N, 3) with their module ``centroids``
        (N, 3) and ``arms`` (4N, 3), m, and the gradients (A, 12) of the pairs' gaps in module
        coordinates (:func:`gap_gradients`). Regular modules pushed along the contact normal
        with no pair penetrating (a step's usual state) take one compiled loop for contacts,
        forces and gradients (``compiled.open_barrier_contacts``); others the general path."""
        mods = self._modules(q)
        self._check_frame(centroids, arms)
        rel = arms.reshape(self.n_modules, 4, 3)
        pairs, offsets, d, exact, act, points = self._resolve(mods, centroids, rel)
        if not len(act):  # no pair within d_max (a step's most common state): no force at all
            self.result = CollisionResult(pairs, d, exact, self.d_max, self.beta_max, NO_CONTACTS)
            return self._no_forces, _NO_GRADIENTS
        d_act = d.take(act)
        if self.regular_side is None or self.direction != "contact" or not d_act.min() > self.d_min:
            forces = self._forces(self._store(mods, rel, centroids, pairs, offsets, d, exact, act, points).contacts)
            return forces, gap_gradients(forces, rel)
        pairs_act = pairs.take(act, axis=0)
        sides = np.ascontiguousarray(pairs_act.T).ravel()
        offsets_act = offsets.take(act, axis=0)
        beta, slope, masks, vertex_forces, u, shares, grads = compiled.open_barrier_contacts(
            np.ascontiguousarray(rel), np.ascontiguousarray(centroids), sides, np.ascontiguousarray(points), d_act, offsets_act,
            self.d_min, self.d_max, self.beta_max, self.regular_side, self.gamma_beta, self.n_modules,
        )  # fmt: skip
        contacts = Contacts(act, pairs_act, sides, d_act, offsets_act, beta, slope, masks, points, 0)
        self.result = CollisionResult(pairs, d, exact, self.d_max, self.beta_max, contacts)
        a = len(act)
        return CollisionForces(vertex_forces, pairs_act, slope, u, shares[:a], shares[a:]), grads

    @property
    def min_distance(self) -> float:
        """Smallest pair distance of the last :meth:`detect` / :meth:`forces`, m (inf if none)."""
        return self.result.min_distance if self.result is not None else float("inf")


_NO_GRADIENTS = np.zeros((0, 12))
_NO_GRADIENTS.flags.writeable = False
_NO_POINTS = np.zeros((0, 3))
_NO_POINTS.flags.writeable = False
#: ``SelfCollision._distances`` of no candidate pair (read-only, shared: no caller writes into them)
_NO_DISTANCES = (np.zeros(0), np.ones(0, dtype=bool), np.zeros(0, np.int64), _NO_POINTS)
for _empty in _NO_DISTANCES:
    _empty.flags.writeable = False


def _read_only_forces(forces: CollisionForces) -> CollisionForces:
    """``forces`` with every array made read-only (a shared result no caller may change)."""
    for values in vars(forces).values():
        values.flags.writeable = False
    return forces


def gap_gradients(forces: CollisionForces, rel: np.ndarray) -> np.ndarray:
    """(A, 12) the gradients of the pairs' gaps in module coordinates: the gap's rate is
    Σ_a w_a û·δp_a on module i minus the same on module j, i.e. per module û·δt + (Σ w r × û)·δθ,
    so the rows are (û, Σ w r × û, −û, −Σ w r × û), with the force shares w (``forces``) and the
    corners relative to their centroids ``rel`` (N, 4, 3), m."""
    k = len(forces.pairs)
    if not k:
        return np.zeros((0, 12))
    arms = np.einsum("ka,kac->kc", np.concatenate([forces.shares_i, forces.shares_j]), rel.take(forces.pairs.T.ravel(), axis=0))
    lever = cross(arms, np.concatenate([forces.directions, forces.directions]))
    return np.concatenate([forces.directions, lever[:k], -forces.directions, -lever[k:]], axis=1)
