"""The joints' torsion springs (torsion.py, k_torsion): derivatives against finite differences
of the energy, the couples, validation, and nothing changed at k_torsion = 0."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from trussbot_core import scenarios
from trussbot_core.config import CONFIG_DIR, ConfigError, load_scenario
from trussbot_core.integrator import Simulator
from trussbot_core.params import ModelParams
from trussbot_core.reduced import RigidFrame
from trussbot_core.rigid import geometric_stiffness, move_modules
from trussbot_core.torsion import JointTorsion

DATA = Path(__file__).parent / "data"
K = 0.02


@pytest.fixture(scope="module")
def gripper() -> tuple[np.ndarray, JointTorsion, int]:
    sc = load_scenario("gripper")
    return sc.q0, JointTorsion(sc.truss.connections[:, [0, 2]], sc.q0, K), sc.truss.n_modules


def _rotated(q0: np.ndarray, n: int, scale: float, seed: int) -> np.ndarray:
    x = np.random.default_rng(seed).normal(size=(n, 6))
    x[:, :3] *= 0.01
    x[:, 3:] *= scale
    return move_modules(q0, x.ravel())


def _gradient(t: JointTorsion, q: np.ndarray) -> np.ndarray:
    frame = RigidFrame(q)
    return -frame.reduce_forces(t.vertex_forces(frame, t.angles(frame)))


def _hessian(t: JointTorsion, q: np.ndarray, n: int, project: bool = False) -> np.ndarray:
    diag, off = t.hessian_blocks(t.angles(RigidFrame(q)), project)
    h = np.zeros((6 * n, 6 * n))
    for m in range(n):
        h[6 * m : 6 * m + 6, 6 * m : 6 * m + 6] += diag[m]
    for c, (i, j) in enumerate(t.pairs):
        h[6 * i : 6 * i + 6, 6 * j : 6 * j + 6] += off[c]
        h[6 * j : 6 * j + 6, 6 * i : 6 * i + 6] += off[c].T
    return h


@pytest.mark.parametrize("scale", [1e-3, 0.5])
def test_gradient_and_hessian_match_finite_differences_of_the_energy(gripper: tuple[np.ndarray, JointTorsion, int], scale: float) -> None:
    q0, t, n = gripper
    q = _rotated(q0, n, scale, seed=1)
    theta = t.angles(RigidFrame(q))
    assert np.abs(theta).max() > 0.5 * scale  # the modules really turned relative to each other

    def energy(xi: np.ndarray) -> float:
        return t.energy(t.angles(RigidFrame(move_modules(q, xi))))

    eye = np.eye(6 * n)
    h = 1e-6
    g_fd = np.array([(energy(h * e) - energy(-h * e)) / (2 * h) for e in eye])
    g = _gradient(t, q)
    assert np.abs(g - g_fd).max() <= 1e-7 * max(np.abs(g_fd).max(), K * 1e-3)
    assert np.abs(g.reshape(n, 6)[:, :3]).max() <= 1e-15  # torques only: no net force on any module
    # Hessian: central differences of the energy's gradient along each reduced direction
    hess = _hessian(t, q, n)
    step = 1e-5
    cols = [(_gradient(t, move_modules(q, step * e)) - _gradient(t, move_modules(q, -step * e))) / (2 * step) for e in eye]
    h_fd = np.array(cols).T
    # the gradient at a moved state is a left-perturbation derivative there; its change along e
    # equals He up to the symmetric part of the exponential map's curvature, so compare the
    # energy's own second differences on a few directions as well
    assert np.abs(hess - hess.T).max() <= 1e-12
    rng = np.random.default_rng(2)
    for _ in range(6):
        u = rng.normal(size=6 * n)
        u /= np.linalg.norm(u)
        d = 1e-4
        second = (energy(d * u) - 2 * energy(np.zeros(6 * n)) + energy(-d * u)) / d**2
        assert second == pytest.approx(float(u @ hess @ u), rel=1e-5, abs=1e-9)
    assert np.abs(0.5 * (h_fd + h_fd.T) - hess).max() <= 1e-6 * K


def test_small_rotations_give_the_linear_spring(gripper: tuple[np.ndarray, JointTorsion, int]) -> None:
    """At the assembled state the Hessian is k[[I, −I], [−I, I]] on each connection's rotations."""
    q0, t, n = gripper
    diag, off = t.hessian_blocks(t.angles(RigidFrame(q0)))
    assert np.abs(t.angles(RigidFrame(q0))).max() < 1e-12
    counts = np.bincount(t.pairs.ravel(), minlength=n)
    assert np.allclose(diag[:, 3:, 3:], K * counts[:, None, None] * np.eye(3), atol=1e-14)
    assert np.allclose(off[:, 3:, 3:], -K * np.eye(3), atol=1e-14)
    assert np.abs(diag[:, :3]).max() == 0.0 and np.abs(off[:, :3]).max() == 0.0


def test_projected_hessian_is_positive_semidefinite_and_couples_have_no_geometric_stiffness(gripper: tuple[np.ndarray, JointTorsion, int]) -> None:
    q0, t, n = gripper
    q = _rotated(q0, n, 0.7, seed=3)
    assert np.linalg.eigvalsh(_hessian(t, q, n)).min() < -1e-6 * K  # the exact one is not convex here
    assert np.linalg.eigvalsh(_hessian(t, q, n, project=True)).min() >= -1e-12
    frame = RigidFrame(q)
    forces = t.vertex_forces(frame, t.angles(frame))
    assert np.abs(geometric_stiffness(frame, forces, project=False)).max() <= 1e-15


def test_k_torsion_is_validated() -> None:
    with pytest.raises(ValueError, match="k_torsion"):
        ModelParams(k_torsion=-1.0)
    assert ModelParams().k_torsion == 0.0 and "k_torsion" in ModelParams().as_dict()


def test_config_accepts_and_checks_k_torsion(tmp_path: Path) -> None:
    text = (CONFIG_DIR / "gripper.yaml").read_text().replace("params:\n", "params:\n  k_torsion: KT\n", 1)
    good = tmp_path / "g.yaml"
    good.write_text(text.replace("KT", "0.01"))
    assert load_scenario(str(good)).params.k_torsion == 0.01
    bad = tmp_path / "b.yaml"
    bad.write_text(text.replace("KT", "-0.01"))
    with pytest.raises(ConfigError, match="k_torsion"):
        load_scenario(str(bad))


def test_zero_torsion_changes_nothing() -> None:
    """k_torsion = 0 (no torsion force in the step) runs the same trajectory, to the bit, as the
    step with a torsion force of zero stiffness added: every term it adds is an exact zero."""
    for name, steps in (("gripper", 30), ("ring-mm-gravity", 12)):
        sc = load_scenario(name)
        assert sc.params.k_torsion == 0.0
        plain, with_zero = Simulator(sc), Simulator(sc)
        assert not any(isinstance(f, JointTorsion) for f in plain.forces)
        with_zero.add_force(JointTorsion(sc.truss.connections[:, [0, 2]], sc.q0, 0.0))
        pull = {t.name: 0.8 * t.length for t in sc.truss.tendons[:2]}
        plain.set_tendon_lengths(pull)
        with_zero.set_tendon_lengths(pull)
        for _ in range(steps):
            plain.step()
            with_zero.step()
        np.testing.assert_array_equal(with_zero.q, plain.q)
        assert np.abs(plain.q - sc.q0).max() > 1e-4  # the runs moved


def test_torsion_holds_the_relative_orientation_in_a_step() -> None:
    """With k_torsion the gripper still converges, and its joints twist less than without."""
    base = load_scenario("gripper")
    twist = {}
    for k in (0.0, 0.05):
        sc = replace(base, params=base.params.with_overrides(k_torsion=k))
        res = scenarios.run_gripper(sc, steps=60)
        assert res.completed
        t = JointTorsion(sc.truss.connections[:, [0, 2]], sc.q0, 1.0)
        twist[k] = float(np.linalg.norm(t.angles(RigidFrame(np.asarray(res.trajectory.q)[-1])), axis=1).max())
    assert twist[0.05] < twist[0.0]
    sim = Simulator(replace(base, params=base.params.with_overrides(k_torsion=0.05)))
    info = sim.step()
    assert info.converged
