"""The gripper (Section V-A, Fig. 5-6): the 8-module gripper closes (inner tendon) and re-opens
(outer tendon); six tracked points A-F on the inside, seen by a camera perpendicular to the
gripper's plane, transformed so that the centre bar C-D stays still.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Scenario, load_scenario
from ..integrator import Simulator
from .common import (
    StepCallback,
    Trajectory,
    arc_angle,
    bar_frame_2d,
    drive,
    fit_circle,
    line_deviation,
    plane_frame,
)
from .registry import Experiment, register

#: Tracked points on the inside of the 8-module gripper, as (module, corner). The joint sequence
#: a[k] of the chain (docs/geometry.md) with the tendons at modules 1 and 6:
#: C = a[3] = (1, v3) = (3, v0) and D = a[9] = (4, v3) = (6, v0) are the ends of the centre bar
#: (the two joints by which the tendon modules hang on the centre); B = a[0] = (1, v1) and
#: E = a[12] = (6, v2) are the inner corners of the tendon modules (the closing tendon runs B-E),
#: so B turns about C and E about D; A = (0, v0), F = (7, v3) are the inner free corners of the
#: free end modules. The labelling is symmetric under the chain's end-for-end symmetry
#: (module i ↔ 7 − i, corners v0 ↔ v3, v1 ↔ v2).
GRIPPER_POINTS: dict[str, tuple[int, int]] = {
    "A": (0, 0),
    "B": (1, 1),
    "C": (1, 3),
    "D": (6, 0),
    "E": (6, 2),
    "F": (7, 3),
}

#: Gripper actuation: the closing tendon is wound from its rest length down to this (m) over the
#: first half of a cycle (the opening tendon slack), then released while the opening tendon is
#: wound down by ``GRIPPER_OPEN_TRAVEL`` (m) from its length at the closed state.
GRIPPER_CLOSE_LENGTH = 0.035
GRIPPER_OPEN_TRAVEL = 0.012
#: Paper: 2311 steps for the gripper run.
GRIPPER_STEPS = 2311


def gripper_image_paths(qs: np.ndarray, points: Mapping[str, tuple[int, int]] = GRIPPER_POINTS, frame: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """(S, 2) camera-plane paths of the tracked points over samples ``qs`` (S, V, 3).

    The camera looks along the normal of the gripper's plane at the first sample (``frame``
    from :func:`plane_frame` unless given)."""
    qs = np.asarray(qs)
    if frame is None:
        frame = plane_frame(qs[0])
    return {k: qs[:, 4 * m + c] @ frame[:2].T for k, (m, c) in points.items()}


def gripper_path_metrics(qs: np.ndarray, points: Mapping[str, tuple[int, int]] = GRIPPER_POINTS, frame: np.ndarray | None = None) -> dict[str, Any]:
    """Fig. 6 metrics of one stroke, samples ``qs`` (S, V, 3): paths in the C-D bar frame;
    circle fits of B and E (radius, RMS radial spread, swept angle, distance of the fitted
    centre to C resp. D); straightness of A and F (RMS deviation from their best-fit line over
    the path's extent) and their circle radii."""
    qs = np.asarray(qs)
    if len(qs) < 3:
        return {"samples": len(qs)}
    paths = bar_frame_2d(gripper_image_paths(qs, points, frame))
    c_pos = paths["C"].mean(axis=0)
    d_pos = paths["D"].mean(axis=0)
    out: dict[str, Any] = {"samples": len(qs), "bar_length_m": float(np.linalg.norm(d_pos - c_pos))}
    for key, pivot_name, pivot in (("B", "C", c_pos), ("E", "D", d_pos)):
        centre, radius, rms = fit_circle(paths[key])
        out[f"{key}_arc_radius_m"] = radius
        out[f"{key}_arc_spread_m"] = rms
        out[f"{key}_arc_angle_deg"] = float(np.degrees(arc_angle(paths[key], centre)))
        out[f"{key}_centre_to_{pivot_name}_m"] = float(np.linalg.norm(centre - pivot))
        dist = np.linalg.norm(paths[key] - pivot, axis=1)
        out[f"{key}_distance_to_{pivot_name}_m"] = {"min": float(dist.min()), "max": float(dist.max())}
    for key in ("A", "F"):
        dev, extent = line_deviation(paths[key])
        _, radius, _ = fit_circle(paths[key])
        out[f"{key}_line_rms_m"] = dev
        out[f"{key}_path_extent_m"] = extent
        out[f"{key}_straightness"] = dev / extent if extent > 0 else float("nan")
        out[f"{key}_circle_radius_m"] = radius
    return out


def gripper_metrics(qs: np.ndarray, phases: list[str] | None = None, points: Mapping[str, tuple[int, int]] = GRIPPER_POINTS) -> dict[str, Any]:
    """Fig. 6 metrics. The camera looks along the normal of the gripper's plane (least-variance
    direction of the start state). The main numbers are those of the closing stroke (start and
    'close' samples; the whole run if there are no phase labels); ``open_stroke`` holds the same
    metrics of the opening stroke ('open' samples, from the last closed state)."""
    qs = np.asarray(qs)
    if len(qs) == 0:
        return {"samples": 0}
    frame = plane_frame(qs[0])
    if phases is None:
        return gripper_path_metrics(qs, points, frame)
    labels = np.asarray(phases)
    close_idx = np.flatnonzero((labels == "start") | (labels == "close"))
    out = gripper_path_metrics(qs[close_idx], points, frame)
    out["stroke"] = "close"
    open_idx = np.flatnonzero(labels == "open")
    if len(open_idx):
        open_idx = np.concatenate([[max(open_idx[0] - 1, 0)], open_idx])
        out["open_stroke"] = gripper_path_metrics(qs[open_idx], points, frame)
    return out


@dataclass
class GripperResult:
    steps: int
    metrics: dict[str, Any]
    trajectory: Trajectory
    completed: bool = True
    reason: str = ""


def gripper_schedule(sim: Simulator, steps_per_cycle: int, close_length: float = GRIPPER_CLOSE_LENGTH, open_travel: float = GRIPPER_OPEN_TRAVEL) -> Callable[[int], tuple[dict[str, float], str]]:
    """Target maximum lengths per step (0-based) for close-then-open cycles of the gripper.

    First half of a cycle: the closing tendon is wound linearly from its rest length to
    ``close_length`` (opening tendon slack); second half: the closing tendon is paid out again
    while the opening tendon is wound from its length at the end of the closing half by
    ``open_travel``. Each half ends with a quarter of it held still."""
    t = sim.truss
    names = sim.tendon_names
    close, open_ = ("close", "open") if {"close", "open"} <= set(names) else (names[0], names[1])
    lim = {x.name: (x.min_length, x.max_length) for x in t.tendons}
    rest_close = float(sim.tendon_lengths()[names.index(close)])
    half = max(steps_per_cycle // 2, 1)
    ramp = max(round(0.75 * half), 1)
    state: dict[str, float] = {}

    def targets(step: int) -> tuple[dict[str, float], str]:
        k = step % steps_per_cycle
        if k < half:
            f = min((k + 1) / ramp, 1.0)
            state.pop("open_start", None)
            return {close: rest_close + f * (close_length - rest_close), open_: lim[open_][1]}, "close"
        if "open_start" not in state:
            state["open_start"] = float(sim.tendon_lengths()[names.index(open_)])
        f = min((k - half + 1) / ramp, 1.0)
        start = state["open_start"]
        return {close: close_length + f * (lim[close][1] - close_length), open_: start - f * open_travel}, "open"

    return targets


def run_gripper(
    scenario: Scenario | None = None,
    steps: int | None = None,
    cycles: int = 1,
    trajectory: Trajectory | None = None,
    on_step: StepCallback | None = None,
    close_length: float = GRIPPER_CLOSE_LENGTH,
    open_travel: float = GRIPPER_OPEN_TRAVEL,
) -> GripperResult:
    """Close and re-open the gripper ``cycles`` times; ``steps`` in total (default 2311 per
    cycle, the paper's run length). Stops early (``completed`` False) on divergence."""
    scenario = scenario or load_scenario("gripper")
    sim = Simulator(scenario)
    total = int(steps) if steps is not None else GRIPPER_STEPS * max(cycles, 1)
    per_cycle = max(total // max(cycles, 1), 2)
    schedule = gripper_schedule(sim, per_cycle, close_length, open_travel)
    traj = trajectory if trajectory is not None else Trajectory()
    completed, reason = drive(sim, total, schedule, traj, on_step)
    return GripperResult(steps=traj.steps, metrics=gripper_metrics(np.asarray(traj.q), traj.phases), trajectory=traj, completed=completed, reason=reason)


def _plots(scenario: Scenario, traj: Trajectory, metrics: dict[str, Any], out: Path) -> list[Path]:
    from ..experiment_plots import plot_gripper

    qs = np.asarray(traj.q)
    labels = np.asarray(traj.phases)
    idx = np.flatnonzero((labels == "start") | (labels == "close"))
    return [Path(plot_gripper(qs[idx] if len(idx) > 2 else qs, metrics, out / "gripper_paths.png"))]


def _summary_lines(s: dict[str, Any]) -> list[str]:
    if "B_arc_radius_m" not in s:
        return []
    return [
        f"  B arc r = {1e3 * s['B_arc_radius_m']:.1f} mm (spread {1e3 * s['B_arc_spread_m']:.2f} mm), "
        f"E arc r = {1e3 * s['E_arc_radius_m']:.1f} mm (spread {1e3 * s['E_arc_spread_m']:.2f} mm)"
    ]


EXPERIMENT = register(
    Experiment(
        name="gripper",
        recognises=lambda sc: sc.gait is None and {"close", "open"} <= set(sc.truss.tendon_names),
        run=lambda sc, steps, cycles, trajectory, on_step: run_gripper(sc, steps=steps, cycles=cycles or 1, trajectory=trajectory, on_step=on_step),
        metrics=lambda sc, traj: gripper_metrics(np.asarray(traj.q), traj.phases),
        total_steps=lambda sc, steps, cycles: int(steps) if steps is not None else GRIPPER_STEPS * (cycles or 1),
        summary_extra=lambda sc: {},
        plots=_plots,
        summary_lines=_summary_lines,
    )
)
