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

from . import compiled
from .topology import MODULE_EDGES, Truss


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


class SpringModel:
    """The springs of one truss with their index arrays and scatter matrices built once.

    ``energy_gradient(q)`` is :func:`spring_energy` for this truss, without rebuilding the
    edge and connection lists or scattering with ``np.add.at`` at every call: the six edges of
    every module are gathered with fixed index lists and scattered with a constant corner–edge
    incidence; the joint gradient is k_joint·(p_v − p_partner) when every vertex is in at most
    one joint (the standard patterns), else one product with the (V, M) connection incidence.
    """

    def __init__(self, truss: Truss, k_edge: float, k_joint: float) -> None:
        self.side = truss.side
        self.k_edge = k_edge
        self.k_joint = k_joint
        self._conns = truss.connection_pairs()
        m = len(self._conns)
        #: (4, 6) +1 / −1: edge e = (a, b) of MODULE_EDGES pushes corner a by +f_e and b by −f_e
        self._edge_incidence = np.zeros((4, 6))
        self._edge_incidence[MODULE_EDGES[:, 0], np.arange(6)] = 1.0
        self._edge_incidence[MODULE_EDGES[:, 1], np.arange(6)] = -1.0
        edges = truss.edges()
        #: (6N,) vertex indices of the ends a, b of every edge, module by module
        self._edge_a, self._edge_b = edges[:, 0].copy(), edges[:, 1].copy()
        rows = np.concatenate([self._conns[:, 0], self._conns[:, 1]])
        #: (V,) the vertex joined to each vertex (itself if none), if no vertex is in two joints
        self._partner: np.ndarray | None = None
        #: (V, M) sparse, otherwise: column c holds +k_joint at joint c's first vertex, −k_joint at its second
        self._joint_scatter: sp.csr_matrix | None = None
        #: (M,) the first vertex of every joint
        self._first = np.ascontiguousarray(self._conns[:, 0])
        #: rows of q gathered at once: the edge ends a, b (then the partners, if any)
        self._gather = np.concatenate([self._edge_a, self._edge_b])
        if np.bincount(rows, minlength=truss.n_vertices).max(initial=0) <= 1:
            self._partner = np.arange(truss.n_vertices)
            self._partner[self._conns[:, 0]] = self._conns[:, 1]
            self._partner[self._conns[:, 1]] = self._conns[:, 0]
            self._gather = np.concatenate([self._gather, self._partner])
        else:
            cols = np.concatenate([np.arange(m), np.arange(m)])
            signs = np.concatenate([np.full(m, k_joint), np.full(m, -k_joint)])
            self._joint_scatter = sp.csr_matrix((signs, (rows, cols)), shape=(truss.n_vertices, m))

    def energy_gradient(self, q: np.ndarray, edge_forces: bool = True) -> tuple[float, np.ndarray]:
        """Energy E (J) and gradient ∇E (V, 3) in N of the springs at ``q`` (V, 3), m.

        ``edge_forces=False`` leaves the edge springs out of the gradient (not of E): their
        forces are internal to each module, pairs ±f along the edge, so they exert no net force
        and no torque on it and add nothing to a rigid-module step (Jᵀ∇E_edge = 0)."""
        e = len(self._edge_a)
        rows = q.take(self._gather, axis=0)  # one gather: edge ends a, then b, then joint partners
        d = rows[:e] - rows[e : 2 * e]  # (6N, 3): p_a − p_b
        length = np.sqrt(np.einsum("ek,ek->e", d, d))
        stretch = length - self.side
        energy = 0.5 * self.k_edge * float(np.einsum("e,e->", stretch, stretch))
        energy_j, grad_j = self._joints(q, rows[2 * e :])
        if not edge_forces:
            return energy + energy_j, grad_j
        f_edge = (self.k_edge * stretch / length)[:, None] * d
        grad = (self._edge_incidence @ f_edge.reshape(-1, 6, 3)).reshape(-1, 3)
        return energy + energy_j, grad + grad_j

    def add_joint_forces(self, q: np.ndarray, total: np.ndarray) -> float:
        """Energy E (J) of the springs at ``q`` (V, 3) m; adds the joint springs' forces
        −∇E_joint (N) into ``total`` (V, 3): ``energy_gradient(q, edge_forces=False)``, in one
        compiled loop where every vertex is in at most one joint (the standard patterns)."""
        if self._partner is None or not len(self._conns):
            energy, grad = self.energy_gradient(q, edge_forces=False)
            total -= grad
            return energy
        return float(compiled.joint_springs(q, self._edge_a, self._edge_b, self.side, self.k_edge, self._partner, self._first, self.k_joint, total))

    def _joints(self, q: np.ndarray, partners: np.ndarray) -> tuple[float, np.ndarray]:
        """Energy (J) and gradient (V, 3) N of the joint springs alone; ``partners`` (V, 3) the
        position of the vertex joined to each vertex (itself if none) when no vertex is in two
        joints, else unused.

        With every vertex in at most one joint, vertex v's gradient is k_joint·(p_v − p_partner)
        (zero for a free vertex), the same bits as the scatter product; otherwise the scatter."""
        if not len(self._conns):
            return 0.0, np.zeros_like(q)
        if self._partner is not None:
            diff = q - partners  # row c0 of a joint (c0, c1) is its gap
            gap = diff.take(self._first, axis=0)
            grad = self.k_joint * diff
        else:
            assert self._joint_scatter is not None
            gap = q[self._conns[:, 0]] - q[self._conns[:, 1]]
            grad = self._joint_scatter @ gap
        return 0.5 * self.k_joint * float(np.einsum("mk,mk->", gap, gap)), grad


def spring_energy(truss: Truss, q: np.ndarray, k_edge: float, k_joint: float) -> tuple[float, np.ndarray]:
    """Energy E (J) and gradient ∇E (V, 3) in N of the truss springs at ``q`` (V, 3), m.

    The gradient is scattered with one ``np.bincount`` per coordinate over the edge ends, then
    the joint ends (the order of the sums is that of successive ``np.add.at``: same bits).
    Use :class:`SpringModel` to evaluate the same truss many times."""
    e = truss.edges()
    c = truss.connection_pairs()
    d = q[e[:, 0]] - q[e[:, 1]]
    length = np.linalg.norm(d, axis=1)
    stretch = length - truss.side
    gap = q[c[:, 0]] - q[c[:, 1]]
    energy = 0.5 * k_edge * float(stretch @ stretch) + 0.5 * k_joint * float(np.sum(gap * gap))
    f_edge = (k_edge * stretch / length)[:, None] * d
    ends = np.concatenate([e[:, 0], e[:, 1], c[:, 0], c[:, 1]])
    terms = np.concatenate([f_edge, -f_edge, k_joint * gap, -k_joint * gap])
    grad = np.column_stack([np.bincount(ends, weights=terms[:, k], minlength=len(q)) for k in range(3)])
    return energy, grad


def spring_hessian(
    truss: Truss, q: np.ndarray, k_edge: float, k_joint: float, geometric: bool = True, clip_compressed: bool = True
) -> sp.csr_matrix:
    """Hessian of E, shape (3V, 3V), N/m.

    With ``geometric=False`` this is exactly K = AᵀCA at ``q``. The geometric term of an edge,
    k_edge (1 − s/L)(I − d̂d̂ᵀ), is clipped at zero for compressed edges (``clip_compressed``)
    so the matrix stays positive semi-definite (a safe Newton model); without the clip it is
    the exact Hessian.
    """
    e = truss.edges()
    c = truss.connection_pairs()
    d = q[e[:, 0]] - q[e[:, 1]]
    length = np.linalg.norm(d, axis=1)
    u = d / length[:, None]
    outer = u[:, :, None] * u[:, None, :]
    blocks = k_edge * outer
    if geometric:
        factor = k_edge * (1.0 - truss.side / length)
        factor = np.maximum(factor, 0.0) if clip_compressed else factor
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
    exact_after: int | None = None,
) -> tuple[np.ndarray, float, int]:
    """Minimise the spring energy from ``q0`` by Levenberg–Marquardt-damped Newton (sparse LU).

    The damping λ (N/m) shrinks after every accepted step and grows after a rejected one, so
    rigid motions and the ring's soft mechanism never get unbounded steps. The model is the
    PSD Hessian (compressed edges' geometric terms clipped): safe far from equilibrium, but on
    a prestressed truss whose compressed edges it leaves out it converges only linearly; after
    ``exact_after`` iterations (None: never) it is the exact Hessian, the damping keeping the
    steps descending. Returns (q (V, 3), energy J, iterations); stops when the largest vertex
    force is below ``gtol · k_edge · side`` (N).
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
        hess = spring_hessian(truss, q, k_edge, k_joint, clip_compressed=exact_after is None or it <= exact_after)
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
