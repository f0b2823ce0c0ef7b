"""Truss topology: modules, connections between their corners, tendons.

A truss of N regular tetrahedral modules has 4N vertices (module ``i``'s corner ``a`` is vertex
``4*i + a``) and 6N edges. A connection ``[i, a, j, b]`` joins corner ``a`` of module ``i`` to
corner ``b`` of module ``j`` (a compliant rubber-band joint). The standard TrussBot pattern joins
module ``i`` to modules ``i±1`` and ``i±2`` (docs/geometry.md): corner v2 of module ``i``
meets v1 of module ``i+1``, v3 of module ``i`` meets v0 of module ``i+2``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from itertools import combinations

import numpy as np

#: Side of the hardware modules (paper Section IV), m.
HARDWARE_SIDE = 0.0575

#: The six edges of a tetrahedron as corner pairs.
MODULE_EDGES = np.array(list(combinations(range(4), 2)), dtype=np.int64)


@dataclass(frozen=True)
class Tendon:
    """A tendon between two corners; it pulls only while longer than its maximum length.

    ``a``/``b`` are ``(module, corner)``; lengths in metres. ``length`` is the initial maximum
    length l_k; commands are limited to ``[min_length, max_length]``.
    """

    name: str
    a: tuple[int, int]
    b: tuple[int, int]
    length: float
    min_length: float
    max_length: float


@dataclass(frozen=True)
class Truss:
    """Topology and physical constants of one truss (no positions).

    Attributes:
        name: human-readable name.
        n_modules: N.
        side: tetrahedron side length, m.
        connections: (M, 4) int rows ``[i, a, j, b]``.
        tendons: the tendons, in command order.
        module_mass: (N,) kg.
    """

    name: str
    n_modules: int
    side: float
    connections: np.ndarray
    tendons: tuple[Tendon, ...] = ()
    module_mass: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def n_vertices(self) -> int:
        return 4 * self.n_modules

    @property
    def n_connections(self) -> int:
        return int(self.connections.shape[0])

    @staticmethod
    def vertex(module: int, corner: int) -> int:
        """Index of corner ``corner`` of module ``module`` in the (4N, 3) vertex array."""
        return 4 * module + corner

    def edges(self) -> np.ndarray:
        """(6N, 2) vertex indices of every module edge, module by module."""
        base = 4 * np.arange(self.n_modules, dtype=np.int64)[:, None, None]
        return (base + MODULE_EDGES[None]).reshape(-1, 2)

    def connection_pairs(self) -> np.ndarray:
        """(M, 2) vertex indices joined by the connections."""
        c = self.connections
        return np.stack([4 * c[:, 0] + c[:, 1], 4 * c[:, 2] + c[:, 3]], axis=1)

    def tendon_pairs(self) -> np.ndarray:
        """(T, 2) vertex indices of the tendon end points."""
        pairs = [(self.vertex(*t.a), self.vertex(*t.b)) for t in self.tendons]
        return np.array(pairs, dtype=np.int64).reshape(-1, 2)

    def connected_module_pairs(self) -> np.ndarray:
        """(P, 2) sorted, unique module pairs that share at least one joint."""
        if self.n_connections == 0:
            return np.zeros((0, 2), dtype=np.int64)
        pairs = np.sort(self.connections[:, [0, 2]], axis=1)
        return np.unique(pairs, axis=0)

    @property
    def tendon_names(self) -> list[str]:
        return [t.name for t in self.tendons]

    def with_tendons(self, tendons: tuple[Tendon, ...]) -> Truss:
        return replace(self, tendons=tuple(tendons))


def _standard_connections(n_modules: int, closed: bool) -> np.ndarray:
    """Connections of the standard pattern: (i, v2)-(i+1, v1) and (i, v3)-(i+2, v0)."""
    i = np.arange(n_modules)
    if closed:
        first = np.stack([i, np.full_like(i, 2), (i + 1) % n_modules, np.full_like(i, 1)], axis=1)
        second = np.stack([i, np.full_like(i, 3), (i + 2) % n_modules, np.full_like(i, 0)], axis=1)
    else:
        j = i[:-1]
        k = i[:-2]
        first = np.stack([j, np.full_like(j, 2), j + 1, np.full_like(j, 1)], axis=1)
        second = np.stack([k, np.full_like(k, 3), k + 2, np.full_like(k, 0)], axis=1)
    rows = np.concatenate([first, second])
    order = np.lexsort((rows[:, 1], rows[:, 0]))
    return rows[order].astype(np.int64)


def _standard(kind: str, n_modules: int, side: float, module_mass: float, minimum: int) -> Truss:
    if n_modules < minimum:
        raise ValueError(f"a {kind} needs at least {minimum} modules, got {n_modules}")
    return Truss(
        name=f"{kind}{n_modules}",
        n_modules=n_modules,
        side=side,
        connections=_standard_connections(n_modules, closed=kind == "ring"),
        module_mass=np.full(n_modules, float(module_mass)),
    )


def chain(n_modules: int, side: float = HARDWARE_SIDE, module_mass: float = 0.0) -> Truss:
    """An open chain of ``n_modules`` (>= 2): M = 2N - 3 connections."""
    return _standard("chain", n_modules, side, module_mass, minimum=2)


def ring(n_modules: int, side: float = HARDWARE_SIDE, module_mass: float = 0.0) -> Truss:
    """A closed ring of ``n_modules`` (>= 5): M = 2N connections, indices modulo N."""
    return _standard("ring", n_modules, side, module_mass, minimum=5)


def two_chain(side: float = HARDWARE_SIDE, module_mass: float = 0.0) -> Truss:
    """The paper's 2-DoF truss: a 10-module chain without the joint (4, v2)-(5, v1).

    Two 5-module chains (0-4 and 5-9) joined at (3, v3)-(5, v0) and (4, v3)-(6, v0); modules 4
    and 5 each keep one free corner.
    """
    base = chain(10, side, module_mass)
    c = base.connections
    keep = ~((c[:, 0] == 4) & (c[:, 1] == 2) & (c[:, 2] == 5) & (c[:, 3] == 1))
    return replace(base, name="two-chain", connections=c[keep])


def free_corners(truss: Truss) -> np.ndarray:
    """(F, 2) ``(module, corner)`` of every corner that has no connection."""
    used = np.zeros((truss.n_modules, 4), dtype=bool)
    c = truss.connections
    used[c[:, 0], c[:, 1]] = True
    used[c[:, 2], c[:, 3]] = True
    return np.argwhere(~used)
