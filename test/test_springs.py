"""SpringModel.energy_gradient (the per-step spring forces) against the reference spring_energy."""

from __future__ import annotations

import numpy as np
import pytest

from trussbot_core import geometry, springs, topology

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


def test_exact_hessian_is_the_gradients_derivative_and_the_clipped_one_psd() -> None:
    """spring_hessian(clip_compressed=False) against central differences of spring_energy's
    gradient on a state with stretched and compressed edges; the clipped form is PSD."""
    truss = topology.ring(6, 1.0)
    q = np.random.default_rng(3).normal(scale=0.6, size=(truss.n_vertices, 3))
    stretch = np.linalg.norm(q[truss.edges()[:, 0]] - q[truss.edges()[:, 1]], axis=1) - truss.side
    assert (stretch < 0).any() and (stretch > 0).any()
    exact = springs.spring_hessian(truss, q, K_EDGE, K_JOINT, clip_compressed=False).toarray()
    h = 1e-6
    numeric = np.empty_like(exact)
    for k in range(q.size):
        dq = np.zeros(q.size)
        dq[k] = h
        plus = springs.spring_energy(truss, q + dq.reshape(q.shape), K_EDGE, K_JOINT)[1].ravel()
        minus = springs.spring_energy(truss, q - dq.reshape(q.shape), K_EDGE, K_JOINT)[1].ravel()
        numeric[:, k] = (plus - minus) / (2 * h)
    np.testing.assert_allclose(exact, numeric, rtol=0.0, atol=1e-6 * K_EDGE)
    clipped = springs.spring_hessian(truss, q, K_EDGE, K_JOINT).toarray()
    assert np.linalg.eigvalsh(clipped).min() > -1e-9 * K_EDGE
    assert np.linalg.eigvalsh(exact).min() < -1e-3 * K_JOINT  # the compressed edges' negative curvature the clip removes


def test_relax_switches_to_the_exact_hessian_only_after_exact_after() -> None:
    """With ``exact_after`` beyond the iterations taken the relaxation is the PSD one to the bit;
    switched early it reaches equilibrium too (largest force below the tolerance)."""
    truss = topology.ring(31, 1.0)
    q0 = geometry.lobed_helix(31, 1.0, geometry.equal_four_bar_psi(), 3, 0.15, 2)
    plain, e_plain, it_plain = springs.relax(truss, q0, K_EDGE, K_JOINT, gtol=1e-9, max_iter=2000)
    late, _, it_late = springs.relax(truss, q0, K_EDGE, K_JOINT, gtol=1e-9, max_iter=2000, exact_after=it_plain)
    assert np.array_equal(plain, late) and it_late == it_plain
    early, e_early, it_early = springs.relax(truss, q0, K_EDGE, K_JOINT, gtol=1e-9, max_iter=2000, exact_after=it_plain // 2)
    assert it_early < 2000
    assert np.abs(springs.spring_energy(truss, early, K_EDGE, K_JOINT)[1]).max() < 1e-9 * K_EDGE
    assert e_early == pytest.approx(e_plain, rel=1e-3)
