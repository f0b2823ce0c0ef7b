"""Topology: connection pattern, corner labels, counts (paper Sec. II-A, docs/geometry.md)."""

from __future__ import annotations

import numpy as np
import pytest

from trussbot_core import topology
from trussbot_core.topology import Tendon, Truss, chain, free_corners, ring, two_chain


def _corner_use(truss: Truss) -> np.ndarray:
    """(N, 4) number of connections at every corner."""
    used = np.zeros((truss.n_modules, 4), dtype=int)
    for i, a, j, b in truss.connections:
        used[i, a] += 1
        used[j, b] += 1
    return used


def _module_neighbours(truss: Truss) -> set[tuple[int, int]]:
    return {(int(i), int(j)) for i, j in truss.connected_module_pairs()}


@pytest.mark.parametrize("n", [2, 3, 4, 5, 10, 31])
def test_chain_counts(n: int) -> None:
    t = chain(n)
    assert t.n_vertices == 4 * n
    assert t.edges().shape == (6 * n, 2)
    assert t.n_connections == 2 * n - 3
    assert t.connections.shape == (2 * n - 3, 4)
    assert t.side == pytest.approx(0.0575)


def test_edges_are_the_six_corner_pairs_of_every_module() -> None:
    t = chain(3)
    e = t.edges()
    for i in range(3):
        block = e[6 * i : 6 * i + 6]
        assert {tuple(sorted(r)) for r in block.tolist()} == {(4 * i + a, 4 * i + b) for a in range(4) for b in range(a + 1, 4)}


@pytest.mark.parametrize("n", [4, 7, 12])
def test_chain_corner_labels(n: int) -> None:
    """v2 of module i meets v1 of i+1, v3 of i meets v0 of i+2; nothing else."""
    t = chain(n)
    rows = {tuple(r) for r in t.connections.tolist()}
    expected = {(i, 2, i + 1, 1) for i in range(n - 1)} | {(i, 3, i + 2, 0) for i in range(n - 2)}
    assert rows == expected


@pytest.mark.parametrize("n", [4, 9])
def test_chain_corner_use(n: int) -> None:
    """Interior modules use all four corners, the end modules two; no corner is used twice."""
    used = _corner_use(chain(n))
    assert used.max() == 1
    assert used.sum(axis=1).tolist() == [2, 3] + [4] * (n - 4) + [3, 2]
    # end modules: module 0 joins by v2, v3; module N-1 by v0, v1
    assert used[0].tolist() == [0, 0, 1, 1]
    assert used[-1].tolist() == [1, 1, 0, 0]


def test_chain_module_neighbours_are_i_pm_1_and_i_pm_2() -> None:
    n = 9
    pairs = _module_neighbours(chain(n))
    assert pairs == {(i, i + 1) for i in range(n - 1)} | {(i, i + 2) for i in range(n - 2)}


@pytest.mark.parametrize("n", [5, 8, 31])
def test_ring_counts_and_closure(n: int) -> None:
    r, c = ring(n), chain(n)
    assert r.n_connections == 2 * n
    used = _corner_use(r)
    assert np.all(used == 1), "every corner of a ring is joined exactly once"
    extra = {tuple(x) for x in r.connections.tolist()} - {tuple(x) for x in c.connections.tolist()}
    assert len(extra) == 3, "closing a chain into a ring adds 3 connections (paper Sec. II-B)"
    assert {tuple(sorted((row[0], row[2]))) for row in extra} == {(0, n - 2), (0, n - 1), (1, n - 1)}


def test_ring_module_neighbours_wrap_around() -> None:
    n = 12
    pairs = _module_neighbours(ring(n))
    expected = {tuple(sorted((i, (i + d) % n))) for i in range(n) for d in (1, 2)}
    assert pairs == expected


def test_two_chain_topology() -> None:
    t = two_chain()
    c10 = chain(10)
    assert t.n_modules == 10
    assert t.n_connections == c10.n_connections - 1 == 16
    rows = {tuple(r) for r in t.connections.tolist()}
    assert (4, 2, 5, 1) not in rows
    # the two 5-module chains are joined at exactly two points
    between = [r for r in rows if (r[0] < 5) != (r[2] < 5)]
    assert sorted(between) == [(3, 3, 5, 0), (4, 3, 6, 0)]
    chain_free = {tuple(x) for x in free_corners(c10).tolist()}
    assert chain_free == {(0, 0), (0, 1), (1, 0), (8, 3), (9, 2), (9, 3)}
    # modules 4 and 5 each keep one more free corner
    assert {tuple(x) for x in free_corners(t).tolist()} - chain_free == {(4, 2), (5, 1)}


def test_vertex_indexing_and_pairs() -> None:
    t = chain(4).with_tendons((Tendon("k", (1, 2), (3, 0), 0.1, 0.01, 0.2),))
    assert Truss.vertex(3, 2) == 14
    assert t.tendon_pairs().tolist() == [[6, 12]]
    assert t.tendon_names == ["k"]
    pairs = t.connection_pairs()
    for (i, a, j, b), (u, v) in zip(t.connections, pairs, strict=True):
        assert (u, v) == (4 * i + a, 4 * j + b)
    assert chain(4).tendon_pairs().shape == (0, 2)


def test_builders_reject_too_few_modules() -> None:
    with pytest.raises(ValueError, match="at least 2"):
        chain(1)
    with pytest.raises(ValueError, match="at least 5"):
        ring(4)


def test_module_edges_constant() -> None:
    assert topology.MODULE_EDGES.tolist() == [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]
