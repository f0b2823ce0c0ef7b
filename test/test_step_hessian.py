"""The Newton loop's matrix against the Jacobian of its own reduced force.

On the everting ring in its gait (tendons taut, corners on the ground with friction) the reduced
Hessian the loop factorizes must be the derivative of the reduced force Jᵀf under the loop's own
moves (``rigid.move_and_project``), computed here by central differences: that is what makes
Newton's method converge quadratically where the energy is smooth, and what a missing term (the
rotational geometric stiffness, a tendon's geometric part, the lagged friction's stiffness)
would break.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from trussbot_core.config import load_scenario
from trussbot_core.integrator import Simulator
from trussbot_core.newton import Direction, Iterate
from trussbot_core.rigid import geometric_stiffness, move_and_project
from trussbot_core.scenarios import ring_schedule

#: Central-difference step on every reduced coordinate, m or rad: small against the state's
#: nearest kinks (tendons taut by 52 and 69 nm, contacts 1.6–7.8 nm from the edge of their
#: stick range), large against round-off.
EPS = 1e-10


def _first_exact_direction(sim: Simulator, monkeypatch: pytest.MonkeyPatch) -> tuple[Iterate, Direction]:
    """The iterate and direction of the next step's first Newton iteration with the exact matrix."""
    found: list[tuple[Iterate, Direction]] = []
    solve = Simulator._newton_direction

    def record(self: Simulator, it: Iterate) -> Direction:
        direction = solve(self, it)
        if direction.exact and not found:
            found.append((it, direction))
        return direction

    monkeypatch.setattr(Simulator, "_newton_direction", record)
    sim.step()
    assert found, "no exact Newton direction in the step"
    return found[0]


@pytest.fixture(scope="module")
def ring_in_gait() -> tuple[Simulator, dict[str, float]]:
    """The ring 40 steps into its gait (as ``trussbot simulate ring`` starts it), and the next
    targets; without chord moves, whose further-converged start would leave all four ground
    contacts sliding there (one here): H's softest mode is then softer (smallest eigenvalue
    0.0013 against 0.0036, largest 1.3e5), and the contraction below amplifies the differences'
    truncation along it (0.05 at that state, while H still matches the differences entry by
    entry to 1e-6)."""
    sc = load_scenario("ring-mm-gravity")
    sc = replace(sc, params=sc.params.with_overrides(chord_moves=0))
    assert sc.gait is not None
    sim = Simulator(sc)
    first = sc.gait.targets(0)
    start = {n: max(float(v), first[n]) for n, v in zip(sim.tendon_names, sim.tendon_lengths(), strict=True) if n in first}
    schedule = ring_schedule(sc, start)
    for k in range(40):
        sim.set_tendon_lengths(schedule(k)[0])
        sim.step()
    return sim, schedule(40)[0]


def test_the_step_matrix_is_the_jacobian_of_the_reduced_force(ring_in_gait: tuple[Simulator, dict[str, float]], monkeypatch: pytest.MonkeyPatch) -> None:
    sim, targets = ring_in_gait
    sim.set_tendon_lengths(targets)
    it, direction = _first_exact_direction(sim, monkeypatch)
    n = len(direction.rhs)
    matrix = np.linalg.inv(np.asarray(direction.factorization.solve(np.eye(n))))
    matrix += (direction.rows * direction.stiffness) @ direction.rows.T

    def reduced_force(xi: np.ndarray) -> np.ndarray:
        trial = sim._evaluate(move_and_project(it.frame, xi, sim._templates, sim._template_scales))
        return np.asarray(trial.frame.reduce_forces(trial.force))

    jacobian = np.empty((n, n))
    for k in range(n):
        step = np.zeros(n)
        step[k] = EPS
        jacobian[:, k] = -(reduced_force(step) - reduced_force(-step)) / (2.0 * EPS)

    terms = {type(force).__name__: term for force, term in zip(sim.forces, it.terms, strict=True)}
    assert np.count_nonzero(terms["Tendons"].data.tensions) >= 2  # the state exercises every term
    assert np.count_nonzero(terms["Ground"].data) >= 3  # vertices within the barrier's range (stiffness > 0)
    assert sim._friction is not None and len(sim._friction.start.at) >= 3
    assert np.abs(matrix - jacobian).max() < 1e-6 * np.abs(matrix).max()
    # Newton's contraction on the linearised force, the spectral radius of I − H⁻¹J: near zero
    # for quadratic convergence (what is left is the differences' truncation near the kinks
    # above). Without the rotational geometric stiffness it is far from zero.
    assert _contraction(matrix, jacobian) < 1e-2
    geometric = geometric_stiffness(it.frame, it.force, False)
    without = matrix.copy()
    for i, block in enumerate(geometric):
        without[6 * i : 6 * i + 6, 6 * i : 6 * i + 6] -= block
    assert _contraction(without, jacobian) > 0.1


def _contraction(matrix: np.ndarray, jacobian: np.ndarray) -> float:
    """Spectral radius of I − matrix⁻¹ jacobian."""
    return float(np.abs(np.linalg.eigvals(np.eye(len(matrix)) - np.linalg.solve(matrix, jacobian))).max())
