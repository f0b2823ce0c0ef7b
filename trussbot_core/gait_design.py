"""A ring gait taken from the eversion itself (``trussbot derive-gait``).

The 31-ring's prestressed mechanism is its eversion: a uniform couple about the mean circle
turns it inside out (``scenarios.eversion_couple``). This module drives the ring along that
path in the full simulator, records the length of every candidate tendon (every pair of joints
not on one module) along it, and builds a five-phase layout from the record:

1. per fifth of the turn, the candidates that shorten steadily (no step lengthens them by more
   than ``monotone_tol``), ranked by how much they shorten over the fifth;
2. two per fifth, on two different sides of the ring's triangle (the paper: "each tendon pair
   locates at the two triangular sides before contracting"), each with a spool on its own
   motor module (ten distinct modules; the spool module shares the joint at its end);
3. contracted = the tendon's length at the end of its fifth; released = its longest along the
   whole path + ``release_margin`` (a released tendon must never hold the ring back).

``verify_gait`` runs the result in the full simulator. Lengths m, angles degrees.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .config import Scenario
from .experiments.common import module_centroids
from .experiments.ring import all_edge_angle_series, drive_with_couple, ring_metrics, run_ring_gait
from .gait import GaitPattern
from .integrator import Simulator, StepInfo
from .topology import Tendon

PHASES = 5


@dataclass(frozen=True)
class EversionPath:
    """Samples ``q`` (S, V, 3) m of the ring driven along its eversion, their mean module twist
    ``twist_deg`` (S,), and every step's diagnostics."""

    q: np.ndarray
    twist_deg: np.ndarray
    infos: tuple[StepInfo, ...]


def eversion_path(scenario: Scenario, torque: float = 0.03, pace_drag: float = 30.0, turn_deg: float = 360.0, max_steps: int = 1500) -> EversionPath:
    """Drive ``scenario``'s ring by a couple of ``torque`` N·m per module about its mean circle
    (paced by ``pace_drag`` N·s/m along the couple's pattern, ``scenarios.drive_with_couple``)
    until the mean module turn reaches ``turn_deg`` (or ``max_steps``)."""
    sim = Simulator(replace(scenario, truss=scenario.truss.with_tendons(()), gait=None))
    qs, infos = drive_with_couple(sim, torque, max_steps, pace_drag, until_deg=turn_deg)
    twist = np.degrees(all_edge_angle_series(qs)).mean(axis=1)
    return EversionPath(qs, twist - twist[0], tuple(infos))


def joint_candidates(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Every pair of joints that could carry a tendon: (pairs (P, 2) into the joints, the joints'
    vertex pairs (M, 2)); pairs of joints of one module (fixed distance) are left out."""
    joints = scenario.truss.connection_pairs()
    modules = joints // 4
    i, j = np.triu_indices(len(joints), 1)
    shared = (modules[i, 0, None] == modules[j]).any(axis=1) | (modules[i, 1, None] == modules[j]).any(axis=1)
    return np.column_stack([i, j])[~shared], joints


def joint_lengths(qs: np.ndarray, joints: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """(S, P) distances between the joint midpoints of ``pairs`` over samples ``qs``, m."""
    mid = 0.5 * (qs[:, joints[:, 0]] + qs[:, joints[:, 1]])
    return np.asarray(np.linalg.norm(mid[:, pairs[:, 0]] - mid[:, pairs[:, 1]], axis=2))


def triangle_sides(q: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(K,) index 0–2 of the side of the ring's triangle each of ``points`` (K, 3) lies on: the
    module centroids' radius about the ring's centre is fitted by a + b·cos 3(φ − φ₀); its
    three lobes (corners) are at φ₀ + k·120°, and side k spans the sector after corner k."""
    c = module_centroids(q)
    centre = c[:, :2].mean(axis=0)
    rel = c[:, :2] - centre
    phi = np.arctan2(rel[:, 1], rel[:, 0])
    radius = np.linalg.norm(rel, axis=1)
    basis = np.column_stack([np.ones_like(phi), np.cos(3 * phi), np.sin(3 * phi)])
    coef = np.linalg.lstsq(basis, radius, rcond=None)[0]
    lobe = np.arctan2(coef[2], coef[1]) / 3.0
    p = points[:, :2] - centre
    angle = (np.arctan2(p[:, 1], p[:, 0]) - lobe) % (2 * np.pi)
    return np.asarray(np.minimum((angle // (2 * np.pi / 3)).astype(int), 2))


@dataclass(frozen=True)
class Choice:
    """One tendon of the layout: ``spool`` (module, corner) and ``far`` (module, corner) ends,
    the phase, its lengths (m) at the fifth's start and end and its longest along the path."""

    phase: int
    spool: tuple[int, int]
    far: tuple[int, int]
    start_length: float
    contracted: float
    longest: float
    side: int


def _ends(joint: np.ndarray) -> list[tuple[int, int]]:
    """The two (module, corner) copies of a joint given by its vertex pair."""
    return [(int(v) // 4, int(v) % 4) for v in joint]


def choose_layout(
    path: EversionPath, scenario: Scenario, monotone_tol: float = 5e-4, per_phase: int = 2
) -> list[Choice]:
    """Per fifth of ``path``'s turn, ``per_phase`` steadily shortening joint pairs that shorten
    most, on different sides of the triangle, with a spool on a motor module not used yet."""
    pairs, joints = joint_candidates(scenario)
    lengths = joint_lengths(path.q, joints, pairs)
    turn = abs(path.twist_deg[-1])
    bounds = [int(np.searchsorted(np.abs(path.twist_deg), turn * k / PHASES)) for k in range(PHASES + 1)]
    bounds[-1] = len(path.q) - 1
    used: set[int] = set()
    layout: list[Choice] = []
    for phase in range(PHASES):
        s0, s1 = bounds[phase], max(bounds[phase + 1], bounds[phase] + 1)
        window = lengths[s0 : s1 + 1]
        steady = np.asarray((np.diff(window, axis=0) <= monotone_tol).all(axis=0))
        gain = window[0] - window[-1]
        order = [k for k in np.argsort(-gain) if steady[k] and gain[k] > 0]
        q0 = path.q[s0]
        mids = 0.5 * (q0[joints[pairs[:, 0], 0]] + q0[joints[pairs[:, 1], 0]])
        sides = triangle_sides(q0, mids)
        taken_sides: set[int] = set()
        for k in order:
            if len([c for c in layout if c.phase == phase]) == per_phase:
                break
            if int(sides[k]) in taken_sides:
                continue
            spool = next(((m, c) for end in (0, 1) for m, c in _ends(joints[pairs[k, end]]) if m not in used), None)
            if spool is None:
                continue
            spool_joint = 0 if spool in _ends(joints[pairs[k, 0]]) else 1
            far = _ends(joints[pairs[k, 1 - spool_joint]])[0]
            used.add(spool[0])
            taken_sides.add(int(sides[k]))
            layout.append(Choice(phase, spool, far, float(window[0, k]), float(window[-1, k]), float(lengths[:, k].max()), int(sides[k])))
        if len([c for c in layout if c.phase == phase]) < per_phase:
            raise ValueError(f"phase {phase + 1}: fewer than {per_phase} steadily shortening tendons on distinct sides and motor modules")
    return layout


def layout_scenario(scenario: Scenario, layout: list[Choice], release_margin: float = 0.01, steps_per_phase: int = 48, ramp_steps: int = 40) -> Scenario:
    """``scenario`` with ``layout``'s tendons (named pair<k>_a/b) and gait."""
    tendons = []
    contracted, released = {}, {}
    phases: list[list[str]] = [[] for _ in range(PHASES)]
    for choice in layout:
        name = f"pair{choice.phase + 1}_{'ab'[len(phases[choice.phase])]}"
        phases[choice.phase].append(name)
        a = 4 * choice.spool[0] + choice.spool[1]
        b = 4 * choice.far[0] + choice.far[1]
        length = float(np.linalg.norm(scenario.q0[a] - scenario.q0[b]))
        tendons.append(Tendon(name=name, a=choice.spool, b=choice.far, length=length, min_length=0.005, max_length=0.3))
        contracted[name] = choice.contracted
        released[name] = min(choice.longest + release_margin, 0.3)
    truss = scenario.truss.with_tendons(tuple(tendons))
    gait = GaitPattern(tuple(tuple(p) for p in phases), contracted, released, steps_per_phase, ramp_steps)
    return replace(scenario, truss=truss, gait=gait)


def verify_gait(scenario: Scenario, cycles: int = 1) -> dict[str, Any]:
    """Run the gait of ``scenario`` in the full simulator; its ring metrics (twist per cycle,
    drift, …) plus Newton statistics."""
    infos: list[StepInfo] = []
    result = run_ring_gait(scenario, cycles=cycles, on_step=lambda sim, *_: infos.append(sim.last_info) if sim.last_info else None)
    metrics = ring_metrics(np.asarray(result.trajectory.q), (scenario.gait.steps_per_phase * PHASES) if scenario.gait else 1)
    metrics.pop("tracked_angle_deg", None)
    metrics["completed"] = result.completed
    metrics["iterations_mean"] = float(np.mean([i.iterations for i in infos])) if infos else 0.0
    metrics["unconverged_steps"] = sum(not i.converged for i in infos)
    return metrics


def layout_yaml(base: dict[str, Any], scenario: Scenario, header: str) -> str:
    """A configuration file (YAML text) of ``base`` (the parsed source configuration) with the
    tendons and gait of ``scenario`` (a :func:`layout_scenario`), after the comment ``header``."""
    import yaml

    gait = scenario.gait
    assert gait is not None
    data = {k: v for k, v in base.items() if k not in ("tendons", "gait")}
    data["tendons"] = [
        {"name": t.name, "a": list(t.a), "b": list(t.b), "min_length": t.min_length, "max_length": t.max_length} for t in scenario.truss.tendons
    ]
    data["gait"] = {
        "steps_per_phase": gait.steps_per_phase,
        "ramp_steps": gait.ramp_steps,
        "phases": [list(p) for p in gait.phases],
        "contracted": {k: round(v, 5) for k, v in gait.contracted.items()},
        "released": {k: round(v, 5) for k, v in gait.released.items()},
    }
    comment = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    return comment + str(yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=140))
