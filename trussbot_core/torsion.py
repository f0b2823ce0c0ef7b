"""Torsional stiffness of the joints: a rotational spring at every connection.

The paper's joints are zero-length translational springs (a ball joint: the two modules turn
freely about the shared corner). A rubber band wound round two corners also resists their
relative *rotation*; the paper (Section V-A) names that as the missing term behind the
gripper's end modules. Here each connection c = (module i, module j) carries

    E_c = ½ k_torsion |θ_c|²,   θ_c = log(ΔR_j ΔR_iᵀ)  (a rotation vector, rad),

ΔR_m the rotation of module m from its assembled placement, so θ_c is the change of the two
modules' relative orientation since assembly (|θ_c| is the same whichever module's frame it is
measured in). k_torsion in N·m/rad, per connection; 0 is the paper's model.

Derivatives are in the simulator's reduced coordinates, where a module's rotation is
perturbed on the left in the world frame, R ← exp(δθ) R (``rigid.move_modules``). With
a = δθ_i, b = δθ_j, ΔR_j ΔR_iᵀ ← exp(b) D exp(−a), and (J_l the left Jacobian of SO(3))

    ∂E/∂a = −kθ,  ∂E/∂b = +kθ         (torques kθ on i, −kθ on j: equal and opposite)
    ∂²E/∂a² = ∂²E/∂b² = k (I + c(θ) [θ]×²),   ∂²E/∂a∂b = −k J_l⁻¹(θ) = −k (I − ½[θ]× + c(θ)[θ]×²),
    c(θ) = (1 − (|θ|/2) cot(|θ|/2)) / |θ|²  (→ 1/12 at 0).

That Hessian is exact (it includes the curvature of the exponential map) and has one small
negative eigenvalue, −k|θ|²/8 to leading order, for θ ≠ 0 (the energy is not convex in these
coordinates); ``project`` returns its positive semidefinite part instead, for the step's
fallback when the matrix is indefinite. Translations do not enter: the spring acts on the
rotations only (the translational joint spring holds the corners together).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .forcing import Force, StepMatrix, Term
from .reduced import RigidFrame

#: Below this |θ| (rad) c(θ) uses its series 1/12 + |θ|²/720 (the closed form loses digits).
SMALL_ANGLE = 1e-3


def skew(v: np.ndarray) -> np.ndarray:
    """(K, 3, 3) cross-product matrices [v]× of ``v`` (K, 3)."""
    out = np.zeros((len(v), 3, 3))
    out[:, 0, 1], out[:, 0, 2], out[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    out[:, 1, 0], out[:, 2, 0], out[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    return out


def _c_of(angle: np.ndarray) -> np.ndarray:
    """c(θ) = (1 − (θ/2)cot(θ/2))/θ² for angles (K,) in [0, π]."""
    small = angle < SMALL_ANGLE
    a = np.where(small, 1.0, angle)
    half = 0.5 * a
    closed = (1.0 - half * np.cos(half) / np.sin(half)) / (a * a)
    return np.asarray(np.where(small, 1.0 / 12.0 + angle * angle / 720.0, closed))


def module_rotations(arms: np.ndarray, rest_arms: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation of every module from its rest placement: for a regular tetrahedron
    Σ r₀r₀ᵀ = σI, so R = Σ_v r_v r₀_vᵀ / σ exactly when r_v = R r₀_v (then orthonormalised by
    scipy against round-off). ``arms``, ``rest_arms`` (N, 4, 3) corners about the centroid."""
    sigma = np.einsum("nvk,nvk->n", rest_arms, rest_arms) / 3.0
    m = np.swapaxes(arms, 1, 2) @ rest_arms / sigma[:, None, None]
    return np.asarray(Rotation.from_matrix(m).as_matrix()).reshape(-1, 3, 3)


class JointTorsion(Force):
    """Torsion springs of stiffness ``k`` (N·m/rad) at every connection of a truss: a force of
    the step (``forcing.Force``); its torques enter as pure couples, its Hessian as module and
    joint blocks.

    ``module_pairs`` (M, 2): the two modules of each connection (``Truss.connections[:, [0, 2]]``);
    ``q0`` (4N, 3): the assembled vertices, whose module orientations are the springs' rest.
    """

    def __init__(self, module_pairs: np.ndarray, q0: np.ndarray, k: float) -> None:
        self.pairs = np.asarray(module_pairs, dtype=np.int64).reshape(-1, 2)
        self.k = float(k)
        m = np.asarray(q0, dtype=float).reshape(-1, 4, 3)
        self.rest_arms = m - m.mean(axis=1, keepdims=True)
        self.n_modules = len(m)
        #: (N,) σ = |r|²/3 of each module (Σ r rᵀ = σI); a couple ω × r carries torque 2σω
        self._sigma = np.einsum("nvk,nvk->n", self.rest_arms, self.rest_arms) / 3.0

    def angles(self, frame: RigidFrame) -> np.ndarray:
        """(M, 3) rotation vectors θ_c = log(ΔR_j ΔR_iᵀ), rad, at the configuration of ``frame``."""
        rot = module_rotations(frame.r.reshape(-1, 4, 3), self.rest_arms)
        i, j = self.pairs[:, 0], self.pairs[:, 1]
        rel = rot[j] @ np.swapaxes(rot[i], 1, 2)
        return np.asarray(Rotation.from_matrix(rel).as_rotvec()).reshape(-1, 3)

    def energy(self, theta: np.ndarray) -> float:
        """Σ ½k|θ_c|², J."""
        return 0.5 * self.k * float(np.einsum("ck,ck->", theta, theta))

    def torques(self, theta: np.ndarray) -> np.ndarray:
        """(N, 3) net torque on every module, N·m: −∂E/∂δθ (kθ_c on i, −kθ_c on j)."""
        tau = np.zeros((self.n_modules, 3))
        np.add.at(tau, self.pairs[:, 0], self.k * theta)
        np.add.at(tau, self.pairs[:, 1], -self.k * theta)
        return tau

    def vertex_forces(self, frame: RigidFrame, theta: np.ndarray) -> np.ndarray:
        """(V, 3) N: the torques as pure couples f_v = ω × r_v, ω = τ/(2σ), per module. Their
        reduction Jᵀf is (0, τ) exactly, and their rotational geometric stiffness is zero, so
        they can join the simulator's vertex forces unchanged."""
        omega = self.torques(theta) / (2.0 * self._sigma[:, None])
        arms = frame.r.reshape(-1, 4, 3)
        return np.asarray(np.cross(omega[:, None, :], arms).reshape(-1, 3))

    def hessian_blocks(self, theta: np.ndarray, project: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """The Hessian in reduced coordinates as (diagonal (N, 6, 6), off-diagonal (M, 6, 6))
        blocks, N·m/rad: module blocks summed over their connections, and each connection's
        (i, j) block (rows module i, columns module j); only the rotation part (3:, 3:) is
        non-zero. ``project``: the PSD part of each connection's 6 × 6 rotation Hessian."""
        s = skew(theta)
        s2 = s @ s
        angle = np.linalg.norm(theta, axis=1)
        c = _c_of(angle)[:, None, None]
        eye = np.eye(3)[None]
        same = self.k * (eye + c * s2)  # (M, 3, 3) ∂²E/∂a², ∂²E/∂b²
        cross = -self.k * (eye - 0.5 * s + c * s2)  # ∂²E/∂a∂b
        if project:
            full = np.block([[same, cross], [np.swapaxes(cross, 1, 2), same]])
            w, v = np.linalg.eigh(full)
            full = (v * np.maximum(w, 0.0)[:, None, :]) @ np.swapaxes(v, 1, 2)
            same_i, cross, same_j = full[:, :3, :3], full[:, :3, 3:], full[:, 3:, 3:]
        else:
            same_i = same_j = same
        rot = np.zeros((self.n_modules, 3, 3))
        np.add.at(rot, self.pairs[:, 0], same_i)
        np.add.at(rot, self.pairs[:, 1], same_j)
        diag = np.zeros((self.n_modules, 6, 6))
        diag[:, 3:, 3:] = rot
        off = np.zeros((len(self.pairs), 6, 6))
        off[:, 3:, 3:] = cross
        return diag, off

    def evaluate(self, q: np.ndarray, frame: RigidFrame, total: np.ndarray) -> Term:
        theta = self.angles(frame)
        total += self.vertex_forces(frame, theta)
        return Term(self.energy(theta), theta)

    def add_stiffness(self, term: Term, matrix: StepMatrix) -> None:
        diag, off = self.hessian_blocks(term.data, matrix.project)
        matrix.module_blocks.append(diag)
        matrix.joint_blocks.append(off)
