"""Internal spring energy of the truss (the springs of K = AᵀCA), its gradient and Hessian.

Each module edge is a linear spring of rest length ``side`` and stiffness ``k_edge``; each
connection is three axis springs of zero rest length and stiffness ``k_joint`` (eq. 5):

    E(q) = ½ k_edge Σ_edges (|p_a − p_b| − s)²  +  ½ k_joint Σ_connections |p_a − p_b|²

The forces ``−∇E`` are taken at the current, possibly prestressed geometry; the Hessian adds the
geometric (prestress) term that K built at a welded geometry omits.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .topology import Truss


def _pair_block_matrix(pairs: np.ndarray, blocks: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """Assemble Σ_k [[B, −B], [−B, B]] for (P, 2) vertex pairs and (P, 3, 3) blocks B."""
    i, j = pairs[:, 0], pairs[:, 1]
    ax = np.arange(3)
    r = 3 * np.stack([i, i, j, j], axis=1)[:, :, None, None] + ax[None, None, :, None]
    c = 3 * np.stack([i, j, i, j], axis=1)[:, :, None, None] + ax[None, None, None, :]
    v = np.stack([blocks, -blocks, -blocks, blocks], axis=1)
    shape = (3 * n_vertices, 3 * n_vertices)
    r_full = np.broadcast_to(r, v.shape).ravel()
    c_full = np.broadcast_to(c, v.shape).ravel()
    return sp.csr_matrix((v.ravel(), (r_full, c_full)), shape=shape)


def spring_energy(truss: Truss, q: np.ndarray, k_edge: float, k_joint: float) -> tuple[float, np.ndarray]:
    """Energy E (J) and gradient ∇E (V, 3) in N of the truss springs at ``q`` (V, 3), m."""
    e = truss.edges()
    c = truss.connection_pairs()
    d = q[e[:, 0]] - q[e[:, 1]]
    length = np.linalg.norm(d, axis=1)
    stretch = length - truss.side
    gap = q[c[:, 0]] - q[c[:, 1]]
    energy = 0.5 * k_edge * float(stretch @ stretch) + 0.5 * k_joint * float(np.sum(gap * gap))
    grad = np.zeros_like(q)
    f_edge = (k_edge * stretch / length)[:, None] * d
    np.add.at(grad, e[:, 0], f_edge)
    np.add.at(grad, e[:, 1], -f_edge)
    np.add.at(grad, c[:, 0], k_joint * gap)
    np.add.at(grad, c[:, 1], -k_joint * gap)
    return energy, grad


def spring_hessian(truss: Truss, q: np.ndarray, k_edge: float, k_joint: float, geometric: bool = True) -> sp.csr_matrix:
    """Hessian of E, shape (3V, 3V), N/m.

    With ``geometric=False`` this is exactly K = AᵀCA at ``q``. The geometric term of a
    stretched edge, k_edge (1 − s/L)(I − d̂d̂ᵀ), is clipped at zero for compressed edges so the
    matrix stays positive semi-definite (a safe Newton model).
    """
    e = truss.edges()
    c = truss.connection_pairs()
    d = q[e[:, 0]] - q[e[:, 1]]
    length = np.linalg.norm(d, axis=1)
    u = d / length[:, None]
    outer = u[:, :, None] * u[:, None, :]
    blocks = k_edge * outer
    if geometric:
        factor = np.maximum(k_edge * (1.0 - truss.side / length), 0.0)
        blocks = blocks + factor[:, None, None] * (np.eye(3)[None] - outer)
    joint_blocks = np.broadcast_to(k_joint * np.eye(3), (len(c), 3, 3))
    n = truss.n_vertices
    return (_pair_block_matrix(e, blocks, n) + _pair_block_matrix(c, joint_blocks, n)).tocsr()


def relax(
    truss: Truss,
    q0: np.ndarray,
    k_edge: float,
    k_joint: float,
    gtol: float = 1e-9,
    max_iter: int = 300,
) -> tuple[np.ndarray, float, int]:
    """Minimise the spring energy from ``q0`` by Levenberg–Marquardt-damped Newton (sparse LU).

    The damping λ (N/m) shrinks after every accepted step and grows after a rejected one, so
    rigid motions and the ring's soft mechanism never get unbounded steps. Returns
    (q (V, 3), energy J, iterations); stops when the largest vertex force is below
    ``gtol · k_edge · side`` (N).
    """
    q = q0.copy()
    energy, grad = spring_energy(truss, q, k_edge, k_joint)
    n = q.size
    damping = k_joint
    eye = sp.identity(n, format="csr")
    it = 0
    for it in range(1, max_iter + 1):
        if np.max(np.abs(grad)) < gtol * k_edge * truss.side:
            break
        hess = spring_hessian(truss, q, k_edge, k_joint)
        while True:
            step = -spla.spsolve((hess + damping * eye).tocsc(), grad.ravel()).reshape(q.shape)
            trial = q + step
            e_trial, g_trial = spring_energy(truss, trial, k_edge, k_joint)
            if e_trial < energy:
                q, energy, grad = trial, e_trial, g_trial
                damping = max(damping / 3.0, 1e-12 * k_joint)
                break
            damping *= 4.0
            if damping > 1e6 * k_edge:
                return q, energy, it
    return q, energy, it
