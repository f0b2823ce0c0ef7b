"""What one detection produces: :class:`CollisionResult` (the candidate pairs and their
distances) and :class:`CollisionForces` (the barrier forces and the per-pair terms of their
stiffness)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any, NamedTuple

import numpy as np

from .narrow import NarrowPhase

__all__ = ["CollisionForces", "CollisionResult"]


_DEFERRED_FIELDS = frozenset({"points_i", "points_j", "vertices_i", "vertices_j", "n_capped"})
"""Fields of a :class:`SelfCollision` result computed on first access (the step reads none)."""


@dataclass(frozen=True)
class CollisionResult:
    """Narrow-phase outcome of one step for the K broad-phase candidate pairs.

    - pairs: (K, 2) module indices, i < j; distances: (K,) signed, m (< 0: overlap depth);
      exact where ``exact`` (K,) bool, otherwise a separating-axis lower bound ≥ the detector's
      ``exact_within`` (such pairs get no force: ``exact_within`` ≥ d_max).
    - points_i / points_j: (K, 3) closest points on module i / j, m (NaN where not ``exact``).
    - vertices_i / vertices_j: (K, 4) bool, corners of the closest feature (vertex, edge or face)
      of module i / j for the pairs within d_max (those that receive a force); all four for
      penetrating pairs and for pairs beyond d_max (their features are not resolved).
    - n_penetrating: pairs with d ≤ d_min; n_capped: pairs within d_max whose barrier hit β_max
      (penetrating ones included); d_max: the force cutoff used, m.

    A result of :class:`SelfCollision` computes the fields in :data:`_DEFERRED_FIELDS` when one
    of them is first read (a simulator step reads only pairs and distances); they hold the
    values an eager computation gives: the closest points of the exact pairs beyond d_max come
    from the same narrow phase run then on a copy of the corners.
    """

    pairs: np.ndarray
    distances: np.ndarray
    points_i: np.ndarray
    points_j: np.ndarray
    vertices_i: np.ndarray
    vertices_j: np.ndarray
    n_penetrating: int
    n_capped: int
    d_max: float
    exact: np.ndarray

    @classmethod
    def _deferred(cls, resolve: Callable[[], dict[str, Any]], **eager: Any) -> CollisionResult:
        """A result with the ``eager`` fields set whose others (:data:`_DEFERRED_FIELDS`) are
        ``resolve()``'s, called when one is first read."""
        result = object.__new__(cls)
        result.__dict__.update(eager, _resolve=resolve)
        return result

    def __getattr__(self, name: str) -> Any:
        # reached only for attributes that are not set: the deferred fields of a _deferred result
        state = self.__dict__
        if name not in _DEFERRED_FIELDS or "_resolve" not in state:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        state.update(state["_resolve"]())
        del state["_resolve"]
        return state[name]

    def __getstate__(self) -> dict[str, Any]:
        """Every field, deferred ones resolved (pickle and copy)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @property
    def active(self) -> np.ndarray:
        """(K,) bool: pairs that receive a force (d < d_max)."""
        return np.asarray(self.distances < self.d_max)

    @property
    def min_distance(self) -> float:
        """Smallest distance over the candidate pairs, m (inf if none; a lower bound ≥
        ``exact_within`` when no pair was resolved exactly)."""
        return float(self.distances.min()) if self.distances.size else float("inf")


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


class _Active(NamedTuple):
    """The A pairs of a :class:`CollisionResult` that receive a force (d < d_max), as the force
    pass needs them: ``rows`` (A,) into the result's pairs; ``pairs`` (A, 2) their modules and
    ``sides`` (2A,) the same, modules i then modules j; ``distances`` (A,) m; ``offsets`` (A, 3)
    centroid offsets c_i − c_j, m; ``beta``, ``slope`` (A,) barrier and dβ/dd (1/m);
    ``masks`` (2A, 4) bool closest-feature corners and ``points`` (2A, 3) closest points, m,
    rows of module i then of module j; ``n_penetrating`` of them with d ≤ d_min."""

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


def _no_active() -> _Active:
    """An :class:`_Active` of no pair."""
    return _Active(
        np.zeros(0, np.int64), np.zeros((0, 2), np.int64), np.zeros(0, np.int64), np.zeros(0),
        np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros((0, 4), bool), np.zeros((0, 3)), 0,
    )  # fmt: skip


def _deferred_fields(
    narrow: NarrowPhase, mods: np.ndarray, pairs: np.ndarray, exact: np.ndarray, active: _Active, beta_max: float
) -> dict[str, Any]:
    """The :data:`_DEFERRED_FIELDS` of a :class:`SelfCollision` result for modules ``mods``
    (N, 4, 3), m, candidate ``pairs`` (K, 2), ``exact`` (K,) bool and its pairs in range
    ``active``: the closest points of the exact pairs beyond d_max (the force pass does not
    need them) from ``narrow`` again."""
    k, rows = len(pairs), active.rows
    a = len(rows)
    points_i, points_j = np.full((2, k, 3), np.nan)
    points_i[rows], points_j[rows] = active.points[:a], active.points[a:]
    rest = exact.copy()
    rest[rows] = False
    rest = rest.nonzero()[0]
    if len(rest):
        _, points_i[rest], points_j[rest] = narrow(mods, pairs.take(rest, axis=0))
    verts = np.ones((2, k, 4), dtype=bool)
    verts[:, rows] = active.masks.reshape(2, a, 4)
    return {
        "points_i": points_i,
        "points_j": points_j,
        "vertices_i": verts[0],
        "vertices_j": verts[1],
        "n_capped": int(np.count_nonzero(active.beta >= beta_max)),
    }
