"""The ring gait (Section V-C, Fig. 8-9): the 31-module ring, five tendon pairs in sequence; one
tracked edge's angle to the ground plane, twist per cycle, centroid drift, net rotation; and
the eversion itself, driven by a couple.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Scenario, load_scenario
from ..integrator import Simulator, StepInfo
from .common import (
    StepCallback,
    Trajectory,
    drive,
    module_centroids,
)
from .registry import Experiment, register

#: The tracked edge: module 0, corners (v0, v1) unless the run says otherwise.
RING_TRACKED_EDGE = (0, 0, 1)


def meridian_angle(q: np.ndarray, module: int, corners: tuple[int, int], centre_xy: np.ndarray | None = None) -> float:
    """Angle (rad, in (−π, π]) of one module edge against the ground plane, measured in the
    ring's local cross-section: the vertical plane through the ring's centre (``centre_xy``,
    default the centroid) and the module's centroid. 0 = edge horizontal pointing outwards,
    +π/2 = pointing up. A full eversion turns it through 2π."""
    q = np.asarray(q)
    if centre_xy is None:
        centre_xy = q[:, :2].mean(axis=0)
    m = q[4 * module : 4 * module + 4]
    radial = m.mean(axis=0)[:2] - centre_xy
    radial = radial / max(np.linalg.norm(radial), 1e-300)
    d = m[corners[1]] - m[corners[0]]
    return float(np.arctan2(d[2], d[:2] @ radial))


def edge_angle_series(qs: np.ndarray, module: int, corners: tuple[int, int]) -> np.ndarray:
    """Unwrapped :func:`meridian_angle` (rad) over samples ``qs`` (S, V, 3)."""
    return np.unwrap(np.array([meridian_angle(q, module, corners) for q in qs]))


def all_edge_angle_series(qs: np.ndarray, corners: tuple[int, int] = (0, 1)) -> np.ndarray:
    """(S, N) unwrapped meridian angles (rad) of edge ``corners`` of every module."""
    qs = np.asarray(qs)
    s, v, _ = qs.shape
    m = qs.reshape(s, v // 4, 4, 3)
    centre = qs[:, :, :2].mean(axis=1)
    radial = m.mean(axis=2)[:, :, :2] - centre[:, None, :]
    radial /= np.maximum(np.linalg.norm(radial, axis=2, keepdims=True), 1e-300)
    d = m[:, :, corners[1]] - m[:, :, corners[0]]
    ang = np.arctan2(d[:, :, 2], np.einsum("smi,smi->sm", d[:, :, :2], radial))
    return np.asarray(np.unwrap(ang, axis=0))


def eversion_couple(q: np.ndarray, torque: float) -> np.ndarray:
    """(V, 3) forces (N): a pure couple of ``torque`` (N·m, signed) on every module about the
    ring's mean circle (axis: the horizontal tangent of the circle about the vertical through
    the ring's centroid, at the module's centroid). Each module's forces f = ω × r (r from its
    centroid) sum to zero; their moment is Σ(|r|² − (r·t)²)ω = ``torque`` along the tangent t
    (and has no other component: the vertex inertia of a regular tetrahedron is isotropic).
    The load that drives the ring's eversion uniformly (docs/ring-gait.md)."""
    m = np.asarray(q).reshape(-1, 4, 3)
    centroid = m.mean(axis=1)
    radial = np.zeros_like(centroid)
    radial[:, :2] = centroid[:, :2] - centroid[:, :2].mean(axis=0)
    radial /= np.maximum(np.linalg.norm(radial, axis=1, keepdims=True), 1e-300)
    tangent = np.cross(np.array([0.0, 0.0, 1.0]), radial)
    arm = m - centroid[:, None, :]
    perpendicular = arm - np.einsum("mvi,mi->mv", arm, tangent)[:, :, None] * tangent[:, None, :]
    scale = torque / np.sum(perpendicular**2, axis=(1, 2))
    return np.asarray((scale[:, None, None] * np.cross(tangent[:, None, :], arm)).reshape(-1, 3))


#: Drag (N·s/m) along the couple's pattern that paces the couple-driven eversion.
COUPLE_PACE_DRAG = 30.0


def drive_with_couple(
    sim: Simulator, torque: float, steps: int, pace_drag: float = COUPLE_PACE_DRAG, until_deg: float | None = None
) -> tuple[np.ndarray, list[StepInfo]]:
    """Step ``sim`` ``steps`` times (or until the mean module turn reaches ``until_deg``) under
    :func:`eversion_couple` (re-aimed every step; ``external_forces`` and ``mode_drag`` are
    overwritten). The couple works on a mechanism that nothing but drag resists, so a drag of
    ``pace_drag`` along the couple's own pattern (``Simulator.mode_drag``) sets its pace while
    every other mode stays quasi-static. Returns the samples (S, V, 3), m, and each step's
    diagnostics."""
    qs = [sim.q.copy()]
    infos = []
    turned = 0.0
    for _ in range(steps):
        couple = eversion_couple(sim.q, torque)
        sim.external_forces[:] = couple
        sim.mode_drag = (couple / np.linalg.norm(couple), pace_drag)
        infos.append(sim.step())
        qs.append(sim.q.copy())
        if until_deg is not None:
            turned += float(np.degrees(np.diff(all_edge_angle_series(np.asarray(qs[-2:])), axis=0)).mean())
            if abs(turned) >= until_deg:
                break
    sim.mode_drag = None
    return np.asarray(qs), infos


def per_cycle(series: np.ndarray, samples_per_cycle: int) -> list[float]:
    """Change of ``series`` over each complete cycle of ``samples_per_cycle`` samples."""
    n = (len(series) - 1) // samples_per_cycle
    return [float(series[(k + 1) * samples_per_cycle] - series[k * samples_per_cycle]) for k in range(n)]


def net_rotation_z(qs: np.ndarray) -> np.ndarray:
    """(S,) cumulative rotation (rad) about the vertical of the module centroids' ground
    projection: 2-D Kabsch between consecutive samples, summed (so full turns count)."""
    qs = np.asarray(qs)
    out = np.zeros(len(qs))
    prev = None
    for k, q in enumerate(qs):
        c = module_centroids(q)[:, :2]
        c = c - c.mean(axis=0)
        if prev is not None:
            h = prev.T @ c
            out[k] = out[k - 1] + np.arctan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
        prev = c
    return out


def ring_metrics(qs: np.ndarray, samples_per_cycle: int, tracked: tuple[int, int, int] = RING_TRACKED_EDGE) -> dict[str, Any]:
    """Fig. 9 metrics from samples ``qs`` (S, V, 3) at one sample per step.

    ``tracked_angle_deg`` (unwrapped, per sample), ``twist_per_cycle_deg`` (tracked edge, per
    complete cycle), ``mean_twist_per_cycle_deg`` (the same edge of every module, averaged),
    ``centroid_drift_m`` (horizontal distance between the first and last centroid),
    ``max_centroid_excursion_m``, ``net_rotation_deg`` (about z, first to last sample)."""
    qs = np.asarray(qs)
    out: dict[str, Any] = {"samples": len(qs)}
    if len(qs) == 0:
        return out
    module, a, b = tracked
    ang = edge_angle_series(qs, module, (a, b))
    all_ang = all_edge_angle_series(qs, (a, b))
    cent = qs.mean(axis=1)
    drift = np.linalg.norm(cent[:, :2] - cent[0, :2], axis=1)
    rot = net_rotation_z(qs)
    out["tracked_edge"] = {"module": module, "corners": [a, b]}
    out["tracked_angle_deg"] = np.degrees(ang).tolist()
    out["twist_per_cycle_deg"] = [float(np.degrees(x)) for x in per_cycle(ang, samples_per_cycle)]
    out["mean_twist_per_cycle_deg"] = [float(np.degrees(x)) for x in per_cycle(all_ang.mean(axis=1), samples_per_cycle)]
    out["total_twist_deg"] = float(np.degrees(ang[-1] - ang[0]))
    out["module_twist_total_deg"] = {"min": float(np.degrees((all_ang[-1] - all_ang[0]).min())), "max": float(np.degrees((all_ang[-1] - all_ang[0]).max()))}
    out["centroid_drift_m"] = float(drift[-1])
    out["max_centroid_excursion_m"] = float(drift.max())
    out["net_rotation_deg"] = float(np.degrees(rot[-1]))
    out["net_rotation_per_cycle_deg"] = [float(np.degrees(x)) for x in per_cycle(rot, samples_per_cycle)]
    return out


@dataclass
class RingResult:
    steps: int
    metrics: dict[str, Any]
    trajectory: Trajectory
    completed: bool = True
    reason: str = ""


def ring_schedule(scenario: Scenario, start: dict[str, float] | None = None) -> Callable[[int], tuple[dict[str, float], str]]:
    """The gait: phase k = (step // steps_per_phase) mod phases; its pair contracted, every
    other gait tendon released (each pair releases as the next contracts), every change ramped
    over the phase's first ``ramp_steps`` (``GaitPattern.ramped``; the first phase from the
    ``start`` lengths, name → m)."""
    gait = scenario.gait
    if gait is None:
        raise ValueError(f"{scenario.source}: the ring experiment needs a gait section")

    def targets(step: int) -> tuple[dict[str, float], str]:
        phase = step // gait.steps_per_phase
        return gait.ramped(step, start), f"pair{phase % len(gait.phases) + 1}"

    return targets


def run_ring_gait(
    scenario: Scenario | None = None,
    cycles: int = 5,
    steps: int | None = None,
    trajectory: Trajectory | None = None,
    on_step: StepCallback | None = None,
    tracked: tuple[int, int, int] = RING_TRACKED_EDGE,
) -> RingResult:
    """Run the ring gait for ``cycles`` cycles (or ``steps`` steps); paper: 5 cycles = 1200."""
    scenario = scenario or load_scenario("ring")
    gait = scenario.gait
    if gait is None:
        raise ValueError(f"{scenario.source}: the ring experiment needs a gait section")
    per_cycle_steps = gait.steps_per_phase * len(gait.phases)
    total = int(steps) if steps is not None else cycles * per_cycle_steps
    sim = Simulator(scenario)
    traj = trajectory if trajectory is not None else Trajectory()
    first = gait.targets(0)  # phase 1 winds from the assembled lengths; released tendons start slack
    start = {n: max(float(length), first[n]) for n, length in zip(sim.tendon_names, sim.tendon_lengths(), strict=True) if n in first}
    completed, reason = drive(sim, total, ring_schedule(scenario, start), traj, on_step)
    return RingResult(steps=traj.steps, metrics=ring_metrics(np.asarray(traj.q), per_cycle_steps, tracked), trajectory=traj, completed=completed, reason=reason)


def _samples_per_cycle(scenario: Scenario, n_samples: int) -> int:
    gait = scenario.gait
    return gait.steps_per_phase * len(gait.phases) if gait is not None else max(n_samples - 1, 1)


def _total_steps(scenario: Scenario, steps: int | None, cycles: int | None) -> int:
    if steps is not None:
        return int(steps)
    gait = scenario.gait
    if gait is None:
        raise ValueError(f"{scenario.source}: the ring experiment needs a gait section")
    return (cycles or 5) * gait.steps_per_phase * len(gait.phases)


def _summary_extra(scenario: Scenario) -> dict[str, Any]:
    extra: dict[str, Any] = {"paper": {"twist_per_cycle_deg": 360.0, "centroid_drift_m": 0.0}}
    if scenario.gait is not None:
        extra |= {"steps_per_phase": scenario.gait.steps_per_phase, "phases_per_cycle": len(scenario.gait.phases)}
    return extra


def _plots(scenario: Scenario, traj: Trajectory, metrics: dict[str, Any], out: Path) -> list[Path]:
    from ..experiment_plots import plot_ring_twist

    spp = scenario.gait.steps_per_phase if scenario.gait is not None else None
    return [Path(plot_ring_twist(metrics, spp, out / "ring_twist.png"))]


def _summary_lines(s: dict[str, Any]) -> list[str]:
    if "twist_per_cycle_deg" not in s:
        return []
    per = ", ".join(f"{v:.1f}" for v in s["twist_per_cycle_deg"]) or "(no complete cycle)"
    mean = ", ".join(f"{v:.1f}" for v in s.get("mean_twist_per_cycle_deg", [])) or "-"
    return [
        f"  twist per cycle (deg): tracked edge {per}; mean over modules {mean}; centroid drift "
        f"{1e3 * s.get('centroid_drift_m', float('nan')):.1f} mm; net rotation {s.get('net_rotation_deg', float('nan')):.1f} deg"
    ]


EXPERIMENT = register(
    Experiment(
        name="ring",
        recognises=lambda sc: sc.gait is not None,
        run=lambda sc, steps, cycles, trajectory, on_step: run_ring_gait(sc, cycles=cycles or 5, steps=steps, trajectory=trajectory, on_step=on_step),
        metrics=lambda sc, traj: ring_metrics(np.asarray(traj.q), _samples_per_cycle(sc, len(traj.q))),
        total_steps=_total_steps,
        summary_extra=_summary_extra,
        plots=_plots,
        summary_lines=_summary_lines,
    )
)
