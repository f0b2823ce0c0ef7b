"""What one detection produces: :class:`CollisionResult` (the candidate pairs and their
distances) and :class:`CollisionForces` (the barrier forces and the per-pair terms of their
stiffness)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np

from .. import compiled

__all__ = ["CollisionForces", "CollisionResult", "Contacts"]


class Contacts(NamedTuple):
    """The A pairs of a :class:`CollisionResult` that receive a force (d < d_max), as the force
    pass needs them: ``rows`` (A,) into the result's pairs; ``pairs`` (A, 2) their modules and
    ``sides`` (2A,) the same, modules i then modules j; ``distances`` (A,) m; ``offsets`` (A, 3)
    centroid offsets c_i − c_j, m; ``beta``, ``slope`` (A,) barrier and dβ/dd (1/m);
    ``masks`` (2A, 4) the corners of the closest features (bool, or with ``direction="contact"``
    the closest points' clipped barycentric weights) and ``points`` (2A, 3) the closest points,
    m, rows of module i then of module j; ``n_penetrating`` of them with d ≤ d_min."""

    rows: np.ndarray
    pairs: np.ndarray
    sides: np.ndarray
    distances: np.ndarray
    offsets: np.ndarray
    beta: np.ndarray
    slope: np.ndarray
    masks: np.ndarray
    points: np.ndarray
    n_penetrating: int


NO_CONTACTS = Contacts(
    np.zeros(0, np.int64), np.zeros((0, 2), np.int64), np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 3)),
    np.zeros(0), np.zeros(0), np.zeros((0, 4), bool), np.zeros((0, 3)), 0,
)  # fmt: skip
for _empty in NO_CONTACTS[:-1]:
    _empty.flags.writeable = False
"""The :class:`Contacts` of no pair (read-only: one shared by every result without a contact)."""


@dataclass(frozen=True)
class CollisionResult:
    """Narrow-phase outcome of one step for the K broad-phase candidate pairs.

    - pairs: (K, 2) module indices, i < j; distances: (K,) signed, m (< 0: overlap depth);
      exact where ``exact`` (K,) bool, otherwise a separating-axis lower bound ≥ the detector's
      ``exact_within`` (such pairs get no force: ``exact_within`` ≥ d_max).
    - d_max: the force cutoff used, m; beta_max: the barrier's cap.
    - contacts: the pairs within d_max (:class:`Contacts`), the only ones whose closest points
      and features the detection resolves.

    Per pair, derived from ``contacts`` on first read (a simulator step reads none of them):
    :attr:`points_i` / :attr:`points_j`, :attr:`vertices_i` / :attr:`vertices_j`,
    :attr:`n_capped`. The closest points of the exact pairs beyond d_max are not computed
    (``SelfCollision.narrow_phase(q, pairs)`` gives them).
    """

    pairs: np.ndarray
    distances: np.ndarray
    exact: np.ndarray
    d_max: float
    beta_max: float
    contacts: Contacts

    def _per_pair(self, values: np.ndarray, fill: float | bool) -> np.ndarray:
        """(K, ...) the rows ``values`` (A, ...) of the pairs within d_max, ``fill`` elsewhere
        (its type is the result's: bool or float)."""
        out = np.full((len(self.pairs), *values.shape[1:]), fill, dtype=bool if isinstance(fill, bool) else float)
        out[self.contacts.rows] = values
        return out

    @cached_property
    def points_i(self) -> np.ndarray:
        """(K, 3) closest points on module i of the pairs within d_max, m; NaN for the others."""
        return self._per_pair(self.contacts.points[: len(self.contacts.rows)], np.nan)

    @cached_property
    def points_j(self) -> np.ndarray:
        """(K, 3) closest points on module j of the pairs within d_max, m; NaN for the others."""
        return self._per_pair(self.contacts.points[len(self.contacts.rows) :], np.nan)

    @cached_property
    def vertices_i(self) -> np.ndarray:
        """(K, 4) bool, the corners of module i's closest feature (vertex, edge or face) for the
        pairs within d_max; all four for penetrating pairs and for pairs beyond d_max (their
        features are not resolved)."""
        return self._per_pair(self.contacts.masks[: len(self.contacts.rows)], True)

    @cached_property
    def vertices_j(self) -> np.ndarray:
        """(K, 4) bool, :attr:`vertices_i` of module j."""
        return self._per_pair(self.contacts.masks[len(self.contacts.rows) :], True)

    @cached_property
    def n_capped(self) -> int:
        """Pairs within d_max whose barrier hit β_max (penetrating ones included)."""
        return int(np.count_nonzero(self.contacts.beta >= self.beta_max))

    @property
    def n_penetrating(self) -> int:
        """Pairs with d ≤ d_min."""
        return self.contacts.n_penetrating

    @property
    def active(self) -> np.ndarray:
        """(K,) bool: pairs that receive a force (d < d_max)."""
        return np.asarray(self.distances < self.d_max)

    @property
    def min_distance(self) -> float:
        """Smallest distance over the candidate pairs, m (inf if none; a lower bound ≥
        ``exact_within`` when no pair was resolved exactly)."""
        return float(compiled.smallest(np.ascontiguousarray(self.distances, dtype=float)))


@dataclass(frozen=True)
class CollisionForces:
    """Barrier forces of one configuration, and per pair that receives one what its stiffness
    needs (the simulator's rank-one terms).

    - forces: (4N, 3) N on every vertex.
    - pairs: (K, 2) the pairs with d < d_max; slopes: (K,) dβ/dd of their barrier, 1/m.
    - directions: (K, 3) unit û: module i is pushed along +û, module j along −û.
    - shares_i / shares_j: (K, 4) the fraction of the pair force on each corner of module i / j
      (1/|V_p| on the closest feature, 0 elsewhere).
    """

    forces: np.ndarray
    pairs: np.ndarray
    slopes: np.ndarray
    directions: np.ndarray
    shares_i: np.ndarray
    shares_j: np.ndarray
