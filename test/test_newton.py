"""The Newton loop's kink handling and predictor: the terms a move would switch on, against
independent computations, and what they change in the step."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from trussbot_core import forcing
from trussbot_core.config import load_scenario
from trussbot_core.forcing import STICK_STIFFNESS, FrictionStart, GroundFriction, Tendons
from trussbot_core.integrator import Simulator
from trussbot_core.params import ModelParams, ParamError
from trussbot_core.reduced import RigidFrame
from trussbot_core.rigid import extrapolate_motion, move_modules, project_modules, regular_template


def _modules(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(4n, 3) regular tetrahedra of side 0.0575 m scattered in space, and their templates."""
    base = regular_template(0.0575)
    q = (base[None] + rng.uniform(-0.3, 0.3, size=(n, 1, 3))).reshape(-1, 3)
    templates = np.broadcast_to(base, (n, 4, 3)).copy()
    return project_modules(move_modules(q, 0.3 * rng.normal(size=6 * n)), templates), templates


def test_tendon_activations_are_the_slack_tendons_the_move_would_stretch() -> None:
    rng = np.random.default_rng(0)
    q, _ = _modules(4, rng)
    pairs = np.array([[1, 6], [2, 13], [5, 15], [0, 10]])
    lengths = np.linalg.norm(q[pairs[:, 1]] - q[pairs[:, 0]], axis=1)
    max_lengths = lengths + np.array([-1e-3, 2e-6, 3e-6, 5e-3])  # tendon 0 taut; 1, 2 just slack; 3 far
    tendons = Tendons(pairs, 5e4, max_lengths)
    frame = RigidFrame(q)
    term = tendons.evaluate(q, frame, np.zeros_like(q))
    xi = np.zeros(24)
    xi[18:21] = 1e-5 * (q[13] - q[2]) / lengths[1]  # module 3 moves 10 µm along tendon 1: it stretches
    dq = frame.expand(xi)
    u = (q[pairs[:, 1]] - q[pairs[:, 0]]) / lengths[:, None]
    change = np.einsum("kc,kc->k", u, dq[pairs[:, 1]] - dq[pairs[:, 0]])
    stretch = lengths - max_lengths
    expected = [k for k in range(4) if stretch[k] <= 0 and stretch[k] + change[k] > 0]
    act = tendons.activations(term, frame, dq)
    assert 1 in expected and 0 not in expected and 3 not in expected  # the taut one and the far one never
    assert act is not None
    np.testing.assert_allclose(act.offset, stretch[expected], rtol=1e-12)
    np.testing.assert_array_equal(act.stiffness, np.full(len(expected), 5e4))
    for col, k in enumerate(expected):
        w = np.zeros_like(q)
        w[pairs[k, 1]], w[pairs[k, 0]] = u[k], -u[k]
        np.testing.assert_allclose(act.rows[:, col], frame.reduce_forces(w), atol=1e-15)
        np.testing.assert_allclose(act.rows[:, col] @ xi, change[k], rtol=1e-12)  # gᵀξ: its length change


def test_friction_retry_activations_are_the_sliding_contacts_the_move_takes_back() -> None:
    rng = np.random.default_rng(1)
    q, _ = _modules(2, rng)
    friction = GroundFriction(ModelParams(), len(q))
    at = np.array([0, 3, 5, 6])
    slip = np.array([[2e-4, 0.0], [0.0, -3e-4], [1e-9, 0.0], [-1e-4, 1e-4]])  # contact 5 sticks (1 nm)
    caps = np.full(4, 0.02)  # μ|N|, N: stick range 2 µm
    friction.start = FrictionStart(at, q[at, :2] - slip, caps)
    frame = RigidFrame(q)
    term = friction.evaluate(q, frame, np.zeros_like(q))
    dq = np.zeros_like(q)
    dq[0, 0] = -3e-4  # back through its anchor
    dq[3, 1] = +1e-4  # back, but still sliding
    dq[6, :2] = [2e-4, -2e-4]  # back through its anchor
    act = friction.activations(term, frame, dq)
    assert act is not None and GroundFriction.activate_on_retry and not Tendons.activate_on_retry
    reach = 0.02 / STICK_STIFFNESS
    sizes = np.linalg.norm(slip, axis=1)
    taken = [0, 3]  # rows of at 0 and 6
    np.testing.assert_allclose(act.offset, sizes[taken] - reach, rtol=1e-9)
    for col, k in enumerate(taken):
        w = np.zeros_like(q)
        w[at[k], :2] = slip[k] / sizes[k]
        np.testing.assert_allclose(act.rows[:, col], frame.reduce_forces(w), atol=1e-15)


def test_the_predictor_repeats_the_last_rigid_motion() -> None:
    """Moving each module on by the motion that took it from ``before`` to ``now`` equals
    applying that module motion (rotation about the centroid, translation) once more."""
    rng = np.random.default_rng(2)
    q0, templates = _modules(5, rng)
    xi = np.concatenate([[0.01, -0.02, 0.005, 0.1, -0.2, 0.05]] * 5) * rng.uniform(0.5, 1.5, size=30)
    q1 = project_modules(move_modules(q0, xi), templates)
    np.testing.assert_allclose(extrapolate_motion(q0, q1, templates), move_modules(q1, xi), atol=1e-14)


def _gait_side_by_side(config: str, param: str, values: tuple[str | int, str | int], steps: int) -> dict[str | int, int]:
    """Newton iterations of ``config``'s first ``steps`` gait steps, run once with each of the
    two ``values`` of the parameter ``param``, side by side; asserts that every step of both
    converges and that the two runs stay at the same states (to the tolerance's scale, 1e-7 m:
    within 2e-6 m) after each."""
    from trussbot_core.scenarios import ring_schedule

    sc = load_scenario(config)
    runs = {value: Simulator(replace(sc, params=sc.params.with_overrides(**{param: value}))) for value in values}
    schedule = ring_schedule(sc, {})
    iterations = {value: 0 for value in values}
    for k in range(steps):
        for value, sim in runs.items():
            sim.set_tendon_lengths(schedule(k)[0])
            info = sim.step()
            assert info.converged, (value, k)
            iterations[value] += info.iterations
        assert np.abs(runs[values[0]].q - runs[values[1]].q).max() < 2e-6, k
    print(f"\n{config} gait steps 1-{steps}, {param}: {iterations} Newton iterations")
    return iterations


def test_the_quadratic_predictor_reaches_the_same_states_in_fewer_iterations() -> None:
    """The ring's gait is a smooth path: begun from the last two steps' motions extrapolated to
    second order, every one of its first 60 steps converges to the state the linear predictor's
    run reaches (to the tolerance's scale, 1e-7 m) in fewer Newton iterations."""
    iterations = _gait_side_by_side("ring-mm-gravity", "predictor", ("linear", "quadratic"), 60)
    assert iterations["quadratic"] < 0.95 * iterations["linear"], iterations


def test_friction_stick_in_every_move_reaches_the_same_states_in_fewer_iterations_on_the_1g_ring() -> None:
    """``friction_stick: every_move`` (the rings' configs; the default is ``retry``): the 1 g
    ring's sliding contacts get their stick branch in every Newton move, not only on a retry.
    Over its first 120 gait steps every step converges to the state the retry's run reaches (to
    the tolerance's scale, 1e-7 m), in fewer iterations."""
    assert ModelParams().friction_stick == "retry"
    params = load_scenario("ring").params
    assert params.friction_stick == "every_move"
    assert not GroundFriction(params, 4).activate_on_retry
    assert GroundFriction(params.with_overrides(friction_stick="retry"), 4).activate_on_retry
    iterations = _gait_side_by_side("ring", "friction_stick", ("retry", "every_move"), 120)
    assert iterations["every_move"] < 0.95 * iterations["retry"], iterations


def test_chord_moves_reach_the_same_states_in_fewer_newton_iterations_on_the_1g_ring() -> None:
    """``chord_moves: 3`` (the rings' configs; default 0): up to three moves with the last
    step's factorization before the Newton loop. Over the 1 g ring's first 120 gait steps every
    step still converges (the loop's own test) to the state the run without them reaches, in
    fewer Newton iterations; the parameter refuses what is not a count in its range."""
    assert ModelParams().chord_moves == 0
    assert load_scenario("ring").params.chord_moves == 3
    for bad in (-1, 1.5, 101):
        with pytest.raises(ParamError, match="chord_moves"):
            ModelParams().with_overrides(chord_moves=bad)
    iterations = _gait_side_by_side("ring", "chord_moves", (0, 3), 120)
    assert iterations[3] < 0.9 * iterations[0], iterations


def test_chord_moves_are_bounded_and_each_lowers_the_energy() -> None:
    """The chord moves of a step lowered E (each kept one met Armijo's condition, the collision
    forces entering as their work), at most ``chord_moves`` are kept in a step, and the first
    step (no factorization kept yet) takes none."""
    from trussbot_core.newton import Iterate, energy_change
    from trussbot_core.scenarios import ring_schedule

    sc = load_scenario("ring")
    sim = Simulator(sc)
    schedule = ring_schedule(sc, {})
    changes: list[float] = []
    original = sim._chord_moves

    def recorded(it: Iterate) -> tuple[Iterate, int]:
        out, kept = original(it)
        changes.append(energy_change(it, out))
        return out, kept

    sim._chord_moves = recorded  # type: ignore[method-assign]
    kept = []
    for k in range(60):
        sim.set_tendon_lengths(schedule(k)[0])
        kept.append(sim.step().chord_moves)
    assert kept[0] == 0 and max(kept) <= 3 and sum(kept) > 0, kept
    assert max(changes) <= 0.0, max(changes)


def test_semi_smooth_tendons_reach_the_same_equilibria_in_fewer_iterations(monkeypatch: pytest.MonkeyPatch) -> None:
    """The ring's contracted tendons sit taut by ~0.1 µm at equilibrium: without the tendons'
    kink in the model the loop cycles across it. From the same states, the step with it ends
    where the step without it ends (both converged, to the tolerance's scale) in fewer
    iterations."""
    sc = load_scenario("ring-mm-gravity")
    sc = replace(sc, params=replace(sc.params, newton_max_iter=200))  # both reach convergence
    from trussbot_core.scenarios import ring_schedule

    schedule = ring_schedule(sc, {})
    lead = Simulator(sc)
    with_kink, without = [], []
    for k in range(40):
        targets = schedule(k)[0]
        sims = []
        for semi_smooth in (True, False):
            sim = Simulator(sc)
            sim.q = lead.q
            sim.set_tendon_lengths({n: float(v) for n, v in zip(sim.tendon_names, lead.tendon_max_lengths(), strict=True)}, immediately=True)
            sim.set_tendon_lengths(targets)
            if not semi_smooth:
                monkeypatch.setattr(forcing.Tendons, "activations", lambda self, term, frame, dq: None)
            info = sim.step()
            monkeypatch.undo()
            assert info.converged
            (with_kink if semi_smooth else without).append(info.iterations)
            sims.append(sim)
        assert np.abs(sims[0].q - sims[1].q).max() < 1e-6
        lead.set_tendon_lengths(targets)
        lead.step()
    print(f"\nring-mm-gravity steps 1-40 from the same states: {sum(with_kink)} Newton iterations with the tendons' kink in the model, {sum(without)} without")
    assert sum(with_kink) < 0.8 * sum(without), (with_kink, without)


def test_a_truss_at_rest_is_stepped_on_the_last_factorization() -> None:
    """At rest (the start's update under the last step's factors far below newton_tol) the step
    takes no new factorization and ends where a full Newton step from the same state ends, to
    the tolerance; a new command is not rest."""
    sc = load_scenario("gripper")
    a = Simulator(sc)
    for _ in range(3):
        a.step()
    b = Simulator(sc)
    b.q = a.q  # placed: no factorization to reuse
    rest, full = a.step(), b.step()
    assert rest.iterations == 0 and rest.converged and full.iterations >= 1
    assert np.abs(a.q - b.q).max() <= sc.params.newton_tol
    a.set_tendon_lengths({sc.truss.tendons[0].name: 0.9 * sc.truss.tendons[0].length})
    assert a.step().iterations >= 1


def test_an_iterates_reduced_force_and_a_moves_expansion_are_the_ones_recomputed() -> None:
    """The kept Jᵀf of an iterate and the plain move's kept J ξ give what computing them again
    gives, to the bit (the step reuses them instead)."""
    sim = Simulator(load_scenario("gripper"))
    for force in sim.forces:
        force.begin_step(sim.q)
    it = sim._evaluate(sim.q)
    assert np.array_equal(it.reduced_force, it.frame.reduce_forces(it.force))
    assert it.reduced_force is it.reduced_force and not it.reduced_force.flags.writeable
    direction = sim._newton_direction(it)
    if direction.moves is not None:
        assert np.array_equal(direction.moves, it.frame.expand(direction.xi))
    assert sim._move_length(it, direction.xi, direction.moves, direction.largest) == sim._move_length(it, direction.xi)


class _KinkedProbe(forcing.Force):
    """A force with a one-sided kink that switches one term on at every move (and counts the calls)."""

    def __init__(self) -> None:
        self.calls = 0

    def evaluate(self, q: np.ndarray, frame: RigidFrame, total: np.ndarray) -> forcing.Term:
        return forcing.NO_TERM

    def activations(self, term: forcing.Term, frame: RigidFrame, dq: np.ndarray) -> forcing.Activation | None:
        self.calls += 1
        rows = np.zeros((6 * frame.n_modules, 1))
        rows[2, 0] = 1.0  # module 0's vertical translation
        return forcing.Activation(rows, np.array([1.0]), np.array([0.0]))


class _SmoothProbe(forcing.Force):
    """A force without a kink (``Force.activations`` as it is)."""

    def evaluate(self, q: np.ndarray, frame: RigidFrame, total: np.ndarray) -> forcing.Term:
        return forcing.NO_TERM


def test_the_activations_are_asked_of_the_kinked_forces_an_added_one_included() -> None:
    """``kinked_forces`` lists the forces that override ``Force.activations``, in order: the
    ring's tendons and friction; a force added with a kink joins them and its activations reach
    the Newton move; one without a kink does not."""
    from trussbot_core.newton import kinked_forces

    sim = Simulator(load_scenario("ring"))
    assert [type(f) for _, f in kinked_forces(sim.forces)] == [Tendons, GroundFriction]
    assert [i for i, _ in sim._kinked] == [sim.forces.index(sim._tendon_force), sim.forces.index(sim._friction)]
    smooth, kinked = _SmoothProbe(), _KinkedProbe()
    sim.add_force(smooth)
    sim.add_force(kinked)
    assert [f for _, f in sim._kinked][-1] is kinked and all(f is not smooth for _, f in sim._kinked)
    assert sim._kinked[-1][0] == len(sim.forces) - 1  # its place among the iterate's terms
    sim.step()
    assert kinked.calls >= 1


def test_the_contact_term_is_found_after_the_forces_were_changed_by_hand() -> None:
    """The self-contact term is read at its kept place among the forces, and found again when
    the list was changed by hand (a force inserted before it)."""
    sim = Simulator(load_scenario("ring"))
    for force in sim.forces:
        force.begin_step(sim.q)
    before = sim._contact_state(sim._evaluate(sim.q))
    sim.forces.insert(0, _SmoothProbe())
    moved = sim._evaluate(sim.q)
    state = sim._contact_state(moved)
    assert state is not None and before is not None and sim.forces[sim._contact_at] is sim._contact
    assert state.n_pairs == before.n_pairs and state.min_distance == before.min_distance
