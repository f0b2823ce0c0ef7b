"""The unit reading of the paper's parameters (kg, N, mm → SI) against its alternatives."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from trussbot_core.config import Scenario, load_scenario
from trussbot_core.integrator import SimulationDiverged, Simulator
from trussbot_core.params import N_PER_MM, ModelParams

WEIGHT = 0.025 * 9.81  # one passive module, N


def pulled_pair(params: ModelParams) -> Simulator:
    """Two joined modules in free space, pulled apart by one module's weight."""
    sc = load_scenario("chain", modules=2)
    sim = Simulator(Scenario(name="pair", truss=sc.truss, params=replace(params, ground=False, gravity=0.0), q0=sc.q0))
    conn = sc.truss.connection_pairs()[0]
    axis = sim.q[4:].mean(axis=0) - sim.q[:4].mean(axis=0)
    axis /= np.linalg.norm(axis)
    sim.external_forces[:4] = -WEIGHT / 4 * axis
    sim.external_forces[4:] = WEIGHT / 4 * axis
    sim.conn = conn  # type: ignore[attr-defined]
    return sim


def joint_gap(sim: Simulator) -> float:
    a, b = sim.conn  # type: ignore[attr-defined]
    return float(np.linalg.norm(sim.q[a] - sim.q[b]))


def test_paper_values_read_in_newton_per_mm() -> None:
    p = ModelParams()
    assert p.k_edge == 100 * N_PER_MM and p.k_joint == 0.14 * N_PER_MM and p.gamma_t == 50 * N_PER_MM


def test_a_joint_sags_by_weight_over_stiffness_like_a_rubber_band() -> None:
    sim = pulled_pair(ModelParams())
    for _ in range(400):
        sim.step()
    # static equilibrium of a zero-length joint spring: gap = F / k_joint = 1.75 mm
    assert joint_gap(sim) == pytest.approx(WEIGHT / sim.params.k_joint, rel=1e-3)
    assert joint_gap(sim) < 0.05 * sim.truss.side


def test_reading_the_stiffness_in_newton_per_metre_tears_the_truss_apart() -> None:
    soft = replace(ModelParams(), k_joint=0.14, k_edge=100.0)
    sim = pulled_pair(soft)
    with pytest.raises(SimulationDiverged, match="came apart"):
        for _ in range(20000):
            sim.step()


def test_a_taut_tendon_holds_its_commanded_length_to_tension_over_gain() -> None:
    sim = Simulator(load_scenario("gripper"))
    target = 0.7 * sim.truss.tendons[0].length
    sim.set_tendon_lengths({"close": target})
    for _ in range(200):
        sim.step()
    tension = sim.tendon_tensions()[0]
    assert 0.0 < tension < 50.0
    assert sim.tendon_lengths()[0] - target == pytest.approx(tension / sim.params.gamma_t, rel=1e-6)
    assert sim.tendon_lengths()[0] - target < 1e-3  # within a millimetre of the command
