"""The objective registry: one function per objective, each a full simulation scored lower-is-better.

- ``ring-twist`` — the ring gait (``scenarios.run_ring_gait``): the largest consistent twist per
  cycle (the mean module twist of the cycle that turns least, in the run's sense of turning; the
  first cycle is left out when there are two or more, see ``ring_score``),
  minus one degree per mm of centroid drift and per degree of net rotation about the vertical,
  per cycle. Searches every gait tendon's contracted and released length, the phase length and
  its ramp, and moves tendon attachments (buildable: ``parameters.random_move``).
- ``gripper-opening`` — the gripper's close/open cycle (``scenarios.run_gripper``): the stroke
  of its jaws, the range of the distance between the free tip corners A and F (mm). Searches the
  closing tendon's calibrated minimum length (how far the servo may wind it: the schedule's
  target is clipped to it), the opening tendon's, and the helix (modules per turn) it is built in.
- ``two-chain-hardware`` — the 2-DoF truss (``scenarios.run_two_chain``): the RMS difference (in
  percentage points) of the four chain contractions from the paper's hardware
  (``scenarios.PAPER_TWO_CHAIN``). Searches the model's joint stiffness ``k_joint``, friction
  ``mu`` and tendon stiffness ``gamma_t`` (the model has no torsional joint stiffness).

Each objective function takes the scenario, the evaluation settings and a per-step callback
(the worker's deadline check) and returns (score, components); a run that stops early raises.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import scenarios
from ..config import Scenario
from ..integrator import SimulationDiverged
from .parameters import Parameter, ParameterSpace

StepHook = Callable[..., None]


@dataclass(frozen=True)
class EvalSettings:
    """How long each evaluation simulates: ``cycles`` (ring), ``steps`` (as ``trussbot simulate
    --steps``: gripper total, two-chain actuation steps), ``settle_steps`` (two-chain settling
    at most), ``timeout_s`` (wall time of one evaluation at most)."""

    cycles: int | None = None
    steps: int | None = None
    settle_steps: int | None = None
    timeout_s: float = 900.0


@dataclass(frozen=True)
class Objective:
    """A registry entry: the experiment it needs, its default space, its score function."""

    name: str
    experiment: str
    description: str
    space: Callable[[Scenario], ParameterSpace]
    score: Callable[[Scenario, EvalSettings, StepHook], tuple[float, dict[str, float]]]
    moves: bool = False


def _fail(result: Any) -> None:
    if not result.completed:
        raise SimulationDiverged(result.reason or "the run stopped early")


# ---------------------------------------------------------------------------------------------
# ring-twist

#: Score penalty per mm of centroid drift per cycle and per degree of net rotation per cycle, deg.
RING_DRIFT_WEIGHT = 1.0
RING_ROTATION_WEIGHT = 1.0


def ring_space(scenario: Scenario) -> ParameterSpace:
    gait = scenario.gait
    if gait is None:
        raise ValueError(f"{scenario.source}: ring-twist needs a gait section")
    names = sorted({n for p in gait.phases for n in p})
    ps = [Parameter(f"gait.contracted_scale.{n}", 0.7, 1.3, 1.0) for n in names]
    ps += [Parameter(f"gait.released_scale.{n}", 0.85, 1.15, 1.0) for n in names]
    spp = gait.steps_per_phase
    ps.append(Parameter("gait.steps_per_phase", max(4, round(0.75 * spp)), max(5, round(1.25 * spp)), spp, integer=True))
    ps.append(Parameter("gait.ramp_fraction", 0.4, 1.0, min(max(gait.ramp_steps / spp, 0.4), 1.0)))
    return ParameterSpace(tuple(ps))


def ring_score(scenario: Scenario, settings: EvalSettings, hook: StepHook) -> tuple[float, dict[str, float]]:
    cycles = settings.cycles or 2
    result = scenarios.run_ring_gait(scenario, cycles=cycles, on_step=hook)
    _fail(result)
    m = result.metrics
    twists = np.asarray(m["mean_twist_per_cycle_deg"], dtype=float)
    if twists.size == 0 or not np.all(np.isfinite(twists)):
        raise ValueError("no complete gait cycle")
    sense = np.sign(twists.sum()) or 1.0
    # the first cycle starts from the assembled ring, not from the gait's own periodic state: it
    # can overshoot once (docs/optimize.md); with 2 or more cycles only the later ones count
    steady = twists[1:] if twists.size >= 2 else twists
    consistent = float(np.min(sense * steady))
    drift_mm = 1e3 * float(m["centroid_drift_m"]) / cycles
    rotation = abs(float(m["net_rotation_deg"])) / cycles
    score = -consistent + RING_DRIFT_WEIGHT * drift_mm + RING_ROTATION_WEIGHT * rotation
    spread = m["module_twist_total_deg"]
    return score, {
        "consistent_twist_deg": consistent,
        "mean_twist_first_cycle_deg": float(twists[0]),
        "tracked_twist_first_cycle_deg": float(m["twist_per_cycle_deg"][0]),
        "drift_mm_per_cycle": drift_mm,
        "net_rotation_deg_per_cycle": rotation,
        "module_twist_spread_deg": float(spread["max"] - spread["min"]),
    }


# ---------------------------------------------------------------------------------------------
# gripper-opening

#: Simulation steps of one gripper evaluation unless ``--steps`` (one close/open cycle).
GRIPPER_EVAL_STEPS = 240


def gripper_space(scenario: Scenario) -> ParameterSpace:
    t = {x.name: x for x in scenario.truss.tendons}
    close, open_ = t["close"], t["open"]
    rest = float(np.linalg.norm(scenario.q0[scenario.truss.vertex(*close.a)] - scenario.q0[scenario.truss.vertex(*close.b)]))
    lo_close = max(close.min_length, scenarios.GRIPPER_CLOSE_LENGTH)
    return ParameterSpace(
        (
            Parameter("tendons.close.min_length", lo_close, max(rest, lo_close + 1e-3), min(max(close.min_length, lo_close), rest)),
            Parameter("tendons.open.min_length", 0.02, 0.09, min(max(open_.min_length, 0.02), 0.09)),
            Parameter("truss.modules_per_turn", 12.0, 20.0, 14.0),
        )
    )


def gripper_score(scenario: Scenario, settings: EvalSettings, hook: StepHook) -> tuple[float, dict[str, float]]:
    result = scenarios.run_gripper(scenario, steps=settings.steps or GRIPPER_EVAL_STEPS, on_step=hook)
    _fail(result)
    qs = np.asarray(result.trajectory.q)
    a, f = scenarios.GRIPPER_POINTS["A"], scenarios.GRIPPER_POINTS["F"]
    d = np.linalg.norm(qs[:, 4 * a[0] + a[1]] - qs[:, 4 * f[0] + f[1]], axis=1)
    stroke = 1e3 * float(d.max() - d.min())
    return -stroke, {"stroke_mm": stroke, "tip_distance_min_mm": 1e3 * float(d.min()), "tip_distance_max_mm": 1e3 * float(d.max())}


# ---------------------------------------------------------------------------------------------
# two-chain-hardware


def two_chain_space(scenario: Scenario) -> ParameterSpace:
    p = scenario.params
    return ParameterSpace(
        (
            Parameter("params.k_joint", 0.1 * p.k_joint, 10.0 * p.k_joint, p.k_joint, log=True),
            Parameter("params.mu", 0.02, 1.0, min(max(p.mu, 0.02), 1.0)),
            Parameter("params.gamma_t", 0.1 * p.gamma_t, 10.0 * p.gamma_t, p.gamma_t, log=True),
        )
    )


def two_chain_contractions(metrics: dict[str, Any]) -> dict[str, float]:
    """The four contractions (%) the paper reports, from ``two_chain_metrics``."""
    r, left = metrics["right_contraction_pct"], metrics["left_contraction_pct"]
    return {
        "right_phase_right_pct": float(r["right"]),
        "right_phase_left_pct": float(left["right"]),
        "left_phase_left_pct": float(left["left"]),
        "left_phase_right_pct": float(r["left"]),
    }


def two_chain_score(scenario: Scenario, settings: EvalSettings, hook: StepHook) -> tuple[float, dict[str, float]]:
    kwargs: dict[str, Any] = {"steps": settings.steps, "on_step": hook}
    if settings.settle_steps is not None:
        kwargs["settle_steps"] = settings.settle_steps
    result = scenarios.run_two_chain(scenario, **kwargs)
    _fail(result)
    sim = two_chain_contractions(result.metrics)
    paper = scenarios.PAPER_TWO_CHAIN
    target = np.array([paper["right_phase"]["right"], paper["right_phase"]["left"], paper["left_phase"]["left"], paper["left_phase"]["right"]])
    residual = np.array(list(sim.values())) - target
    rms = float(np.sqrt(np.mean(residual**2)))
    return rms, {**sim, "rms_residual_pct": rms, "settle_steps": float(result.trajectory.phases.count("settle"))}


OBJECTIVES: dict[str, Objective] = {
    o.name: o
    for o in (
        Objective("ring-twist", "ring", "largest consistent twist per cycle, drift and net rotation penalised", ring_space, ring_score, moves=True),
        Objective("gripper-opening", "gripper", "stroke of the gripper's jaw tips A-F over a close/open cycle", gripper_space, gripper_score),
        Objective("two-chain-hardware", "two-chain", "fit k_joint, mu, gamma_t to the paper's hardware contractions", two_chain_space, two_chain_score),
    )
}


def get_objective(name: str) -> Objective:
    if name not in OBJECTIVES:
        raise KeyError(f"unknown objective {name!r}; known: {', '.join(OBJECTIVES)}")
    return OBJECTIVES[name]
