"""SpringModel.energy_gradient (the per-step spring forces) against the reference spring_energy."""

from __future__ import annotations

import numpy as np
import pytest

from trussbot_core import springs, topology

K_EDGE, K_JOINT = 100.0, 0.14


def _shared_vertex_truss() -> topology.Truss:
    """Three modules whose corner (0, 1) is in two joints: SpringModel's general scatter path."""
    connections = np.array([[0, 1, 1, 0], [0, 1, 2, 0], [1, 2, 2, 3]])
    return topology.Truss("shared", 3, 1.0, connections)


@pytest.mark.parametrize("truss", [topology.ring(31, 1.0), _shared_vertex_truss()], ids=["ring", "shared-vertex"])
@pytest.mark.parametrize("seed", range(5))
def test_energy_gradient_matches_spring_energy(truss: topology.Truss, seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(truss.n_vertices, 3))
    model = springs.SpringModel(truss, K_EDGE, K_JOINT)
    energy, grad = springs.spring_energy(truss, q, K_EDGE, K_JOINT)
    e_full, g_full = model.energy_gradient(q)
    assert e_full == pytest.approx(energy, rel=1e-14)
    np.testing.assert_allclose(g_full, grad, rtol=0.0, atol=1e-12 * np.abs(grad).max())
    # without the edge forces: the joint gradient alone (spring_energy with k_edge = 0), same energy
    e_joint, g_joint = model.energy_gradient(q, edge_forces=False)
    assert e_joint == e_full
    _, grad_joint = springs.spring_energy(truss, q, 0.0, K_JOINT)
    np.testing.assert_allclose(g_joint, grad_joint, rtol=0.0, atol=1e-15 * np.abs(grad_joint).max())


def test_partner_path_only_where_no_vertex_is_in_two_joints() -> None:
    assert springs.SpringModel(topology.ring(31, 1.0), K_EDGE, K_JOINT)._partner is not None
    assert springs.SpringModel(_shared_vertex_truss(), K_EDGE, K_JOINT)._partner is None


def test_partner_path_equals_the_scatter_product() -> None:
    """The k_joint·(p_v − p_partner) gradient has the bits of the sparse incidence product."""
    truss = topology.ring(31, 1.0)
    model = springs.SpringModel(truss, K_EDGE, K_JOINT)
    c = truss.connection_pairs()
    m = len(c)
    rows = np.concatenate([c[:, 0], c[:, 1]])
    vals = np.concatenate([np.full(m, K_JOINT), np.full(m, -K_JOINT)])
    scatter = springs.sp.csr_matrix((vals, (rows, np.tile(np.arange(m), 2))), shape=(truss.n_vertices, m))
    rng = np.random.default_rng(11)
    for _ in range(20):
        q = rng.normal(size=(truss.n_vertices, 3))
        _, grad = model.energy_gradient(q, edge_forces=False)
        assert np.array_equal(grad, scatter @ (q[c[:, 0]] - q[c[:, 1]]))
