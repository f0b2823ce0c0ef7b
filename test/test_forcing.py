"""The force protocol: a force added to a simulator is one class, and the step finds the
equilibrium of its potential as an independent minimiser does."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import minimize

from trussbot_core.config import Scenario, load_scenario
from trussbot_core.forcing import Force, StepMatrix, Term
from trussbot_core.integrator import Simulator
from trussbot_core.reduced import RigidFrame
from trussbot_core.rigid import move_modules
from trussbot_core.springs import spring_energy


class Tethers(Force):
    """Zero-length springs k (N/m) from every vertex to its anchor (V, 3), m."""

    def __init__(self, anchors: np.ndarray, k: float) -> None:
        self.anchors = anchors
        self.k = k

    def evaluate(self, q: np.ndarray, frame: RigidFrame, total: np.ndarray) -> Term:
        stretch = q - self.anchors
        total -= self.k * stretch
        return Term(0.5 * self.k * float(np.einsum("vk,vk->", stretch, stretch)))

    def add_stiffness(self, term: Term, matrix: StepMatrix) -> None:
        matrix.axes += self.k


def pulled_pair() -> tuple[Simulator, np.ndarray]:
    """Two joined modules in free space; module 1's tethers pulled 5 mm off its start, sideways."""
    sc = load_scenario("chain", modules=2)
    sim = Simulator(Scenario(name="pair", truss=sc.truss, params=replace(sc.params, ground=False, gravity=0.0), q0=sc.q0))
    anchors = sim.q.copy()
    anchors[4:] += np.array([0.005, 0.002, -0.003])
    return sim, anchors


def test_an_added_force_reaches_the_minimum_an_independent_minimiser_finds() -> None:
    sim, anchors = pulled_pair()
    k = 20.0
    sim.add_force(Tethers(anchors, k))
    for _ in range(60):
        info = sim.step()
    assert info.converged and info.iterations <= 4  # its Hessian is in the step: Newton converges fast

    q0 = sim.scenario.q0
    truss = sim.truss
    p = sim.params

    def energy(xi: np.ndarray) -> float:
        q = move_modules(q0, xi)
        joints, _ = spring_energy(truss, q, p.k_edge, p.k_joint)
        return joints + 0.5 * k * float(((q - anchors) ** 2).sum())

    best = minimize(energy, np.zeros(12), method="BFGS", options={"gtol": 1e-12})
    expected = move_modules(q0, best.x)
    assert np.abs(sim.q - expected).max() < 1e-6  # m; the pull moves module 1 by ~5 mm
    assert np.abs(sim.q - q0).max() > 1e-3


def test_add_force_rejects_what_is_not_a_force() -> None:
    sim, _ = pulled_pair()
    with pytest.raises(TypeError, match=r"must be a trussbot_core\.forcing\.Force"):
        sim.add_force(object())  # type: ignore[arg-type]


def test_the_built_in_forces_are_listed_in_summation_order() -> None:
    sim = Simulator(load_scenario("ring"))
    names = [type(f).__name__ for f in sim.forces]
    assert names[:3] == ["Loads", "JointSprings", "Tendons"]
    assert {"Ground", "SelfContact", "Drag", "ModeDrag"} <= set(names)
    assert names.index("GroundFriction") == len(names) - 1  # friction lags the normal force: last


def test_a_term_is_a_frozen_dataclass_with_its_defaults() -> None:
    """Term's own __init__ (slots) keeps the dataclass's behaviour: defaults, keywords,
    equality, replace, frozen fields; the shared empty term is one of them."""
    from dataclasses import FrozenInstanceError

    from trussbot_core.forcing import NO_TERM

    work = np.ones((4, 3))
    term = Term(1.5, data="d", work_forces=work)
    assert (term.energy, term.data, term.work_forces) == (1.5, "d", work)
    assert Term(2.0) == Term(2.0, None, None) and Term(2.0).data is None and Term(2.0).work_forces is None
    assert replace(term, energy=3.0) == Term(3.0, "d", work)
    assert Term(0.0) == NO_TERM
    with pytest.raises(FrozenInstanceError):
        term.energy = 0.0  # type: ignore[misc]
