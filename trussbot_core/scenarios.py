"""The paper's three experiments (Section V) as runnable functions, and their metrics.

- :func:`run_gripper` — Fig. 5-6: the 8-module gripper closes (inner tendon) and re-opens (outer
  tendon); six tracked points A-F on the inside, seen by a camera perpendicular to the
  gripper's plane, transformed so that the centre bar C-D stays still.
- :func:`run_two_chain` — Fig. 7: the 2-DoF truss; first the right tendon, then the left one is
  contracted; lengths of the two chains' central skeletons; half-actuated, C- and S-curve shapes.
- :func:`run_ring_gait` — Fig. 8-9: the 31-module ring, five tendon pairs in sequence; one
  tracked edge's angle to the ground plane, twist per cycle, centroid drift, net rotation.

Every run records a :class:`Trajectory` (vertices, times, tendon lengths after every step) that
the caller may pass in, so that an interrupted or diverged run still leaves the record of what
ran; the metrics are small pure functions of arrays and are computed from any (partial)
trajectory by :func:`metrics_for`. Units SI (m, s, rad); angles in results are degrees where the
field name says ``_deg``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .config import Scenario, load_scenario
from .integrator import SimulationDiverged, Simulator, StepInfo

#: on_step(sim, step_index (1-based), total_steps, phase label) — progress / incremental output.
StepCallback = Callable[[Simulator, int, int, str], None]

# ---------------------------------------------------------------------------------------------
# recording


@dataclass
class Trajectory:
    """What a run did, one sample per step (sample 0 = the start state).

    ``q`` list of (V, 3) m; ``times`` s; ``tendon_lengths`` / ``tendon_max_lengths`` (T,) m;
    ``phases`` the actuation phase label active during the step that produced the sample.
    """

    tendon_names: list[str] = field(default_factory=list)
    q: list[np.ndarray] = field(default_factory=list)
    times: list[float] = field(default_factory=list)
    tendon_lengths: list[np.ndarray] = field(default_factory=list)
    tendon_max_lengths: list[np.ndarray] = field(default_factory=list)
    phases: list[str] = field(default_factory=list)
    stride: int = 1

    def record(self, sim: Simulator, phase: str) -> None:
        self.q.append(sim.q.copy())
        self.times.append(float(sim.time))
        self.tendon_lengths.append(sim.tendon_lengths())
        self.tendon_max_lengths.append(sim.tendon_max_lengths())
        self.phases.append(phase)

    def __len__(self) -> int:
        return len(self.q)

    @property
    def steps(self) -> int:
        """Simulation steps covered (samples − 1, times the stride)."""
        return max(len(self.q) - 1, 0) * self.stride

    def arrays(self) -> dict[str, np.ndarray]:
        """Stacked arrays for ``np.savez``: q (S, V, 3), times (S,), tendon_* (S, T), phases (S,)."""
        n_t = len(self.tendon_names)
        return {
            "q": np.asarray(self.q, dtype=float).reshape(len(self.q), -1, 3) if self.q else np.zeros((0, 0, 3)),
            "times": np.asarray(self.times, dtype=float),
            "tendon_lengths": np.asarray(self.tendon_lengths, dtype=float).reshape(len(self.q), n_t),
            "tendon_max_lengths": np.asarray(self.tendon_max_lengths, dtype=float).reshape(len(self.q), n_t),
            "phases": np.asarray(self.phases, dtype=str),
            "tendon_names": np.asarray(self.tendon_names, dtype=str),
        }


# ---------------------------------------------------------------------------------------------
# small geometric helpers (pure)


def module_centroids(q: np.ndarray) -> np.ndarray:
    """(N, 3) centroids of the modules of ``q`` (4N, 3)."""
    return np.asarray(np.asarray(q).reshape(-1, 4, 3).mean(axis=1))


def fit_circle(points: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Least-squares circle through (P, 2) points (Kåsa fit refined by Gauss-Newton on the
    geometric distances). Returns (centre (2,), radius, RMS radial residual)."""
    p = np.asarray(points, dtype=float)
    a = np.column_stack([2.0 * p, np.ones(len(p))])
    b = np.sum(p * p, axis=1)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    c = sol[:2]
    r = float(np.sqrt(max(sol[2] + c @ c, 0.0)))
    for _ in range(20):  # geometric refinement: residual |p − c| − r
        d = p - c
        dist = np.maximum(np.linalg.norm(d, axis=1), 1e-300)
        res = dist - r
        jac = np.column_stack([-d / dist[:, None], -np.ones(len(p))])
        step, *_ = np.linalg.lstsq(jac, -res, rcond=None)
        c = c + step[:2]
        r = r + float(step[2])
        if np.max(np.abs(step)) < 1e-15 * max(r, 1e-300):
            break
    dist = np.linalg.norm(p - c, axis=1)
    return c, float(abs(r)), float(np.sqrt(np.mean((dist - abs(r)) ** 2)))


def line_deviation(points: np.ndarray) -> tuple[float, float]:
    """Straightness of a (P, 2) path: (RMS distance from its best-fit line, extent along it), m."""
    p = np.asarray(points, dtype=float)
    c = p - p.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    along = c @ vt[0]
    across = c @ vt[1] if vt.shape[0] > 1 else np.zeros(len(p))
    return float(np.sqrt(np.mean(across**2))), float(along.max() - along.min())


def arc_angle(points: np.ndarray, centre: np.ndarray) -> float:
    """Angle (rad) swept by a (P, 2) path around ``centre`` (unwrapped, max − min)."""
    d = np.asarray(points) - centre
    ang = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    return float(ang.max() - ang.min())


def plane_frame(points: np.ndarray) -> np.ndarray:
    """(3, 3) right-handed orthonormal rows: the two in-plane principal directions and the
    normal (least variance) of a (P, 3) point cloud — a camera looking along the normal."""
    c = np.asarray(points) - np.mean(points, axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    if np.linalg.det(vt) < 0:
        vt = vt.copy()
        vt[2] *= -1.0
    return np.asarray(vt)


def bar_frame_2d(paths: Mapping[str, np.ndarray], c_key: str = "C", d_key: str = "D") -> dict[str, np.ndarray]:
    """Transform (S, 2) image paths so that bar C-D stays still: C at the origin, D on the +x
    axis at its mean distance (a 2-D rigid motion per sample, no scaling)."""
    c = paths[c_key]
    d = paths[d_key]
    v = d - c
    ang = np.arctan2(v[:, 1], v[:, 0])
    cos, sin = np.cos(-ang), np.sin(-ang)
    out = {}
    for key, p in paths.items():
        r = p - c
        out[key] = np.stack([cos * r[:, 0] - sin * r[:, 1], sin * r[:, 0] + cos * r[:, 1]], axis=1)
    return out


# ---------------------------------------------------------------------------------------------
# gripper (Section V-A, Fig. 5-6)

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
    completed, reason = _drive(sim, total, schedule, traj, on_step)
    return GripperResult(steps=traj.steps, metrics=gripper_metrics(np.asarray(traj.q), traj.phases), trajectory=traj, completed=completed, reason=reason)


# ---------------------------------------------------------------------------------------------
# 2-DoF truss (Section V-B, Fig. 7)

#: The two 5-module chains of the 2-DoF truss: the left tendon acts on modules 0-4, the right
#: tendon on modules 5-9 (config/two_chain.yaml).
TWO_CHAIN_CHAINS: dict[str, tuple[int, ...]] = {"left": (0, 1, 2, 3, 4), "right": (5, 6, 7, 8, 9)}
#: Paper, hardware (Fig. 7 bottom): % length reduction of (right, left) chain when the right
#: tendon is pulled, and of (left, right) when the left one is pulled afterwards (right: −1.8 %,
#: an expansion).
PAPER_TWO_CHAIN = {"right_phase": {"right": 34.6, "left": 4.6}, "left_phase": {"left": 14.5, "right": -1.8}}
#: Each tendon is wound to this fraction of its length at the start of its phase, linearly over
#: the first 3/4 of the phase, then held.
TWO_CHAIN_RATIO = 0.5
#: Settling on the ground before actuation: until the largest vertex displacement per step stays
#: below SETTLE_TOL (m) for SETTLE_QUIET steps, at most TWO_CHAIN_SETTLE_STEPS steps. The truss's
#: four-bar modes have no stiffness, so gravity folds the chains until friction and the ground
#: hold them; measuring before that has stopped would mix creep into the tendon's effect.
TWO_CHAIN_SETTLE_STEPS = 1500
SETTLE_TOL = 2e-6
SETTLE_QUIET = 20
TWO_CHAIN_PHASE_STEPS = 300


def skeleton_points(q: np.ndarray, modules: tuple[int, ...]) -> np.ndarray:
    """Central skeleton of a chain: the midpoints of consecutive module centroids, (n−1, 3) m.

    Averaging neighbours (the helix is a period-2 screw) takes out the module-to-module zigzag;
    the points still wind around the helix axis (Fig. 7, top)."""
    c = module_centroids(q)[list(modules)]
    return np.asarray(0.5 * (c[1:] + c[:-1]))


def chain_length(q: np.ndarray, modules: tuple[int, ...]) -> float:
    """Length (m) of a chain: the distance between the two ends of its central skeleton.

    Along the rigid chain's four-bar mode it grows monotonically with the four-bar angle ψ_odd
    (5 modules: 62.8 mm at 23°, 68.6 mm at the 14-per-turn helix, 76.4 mm at 48°), so it reads
    the contraction the tendon produces; a camera tracking the chain's two ends measures the same."""
    p = skeleton_points(q, modules)
    return float(np.linalg.norm(p[-1] - p[0]))


def contraction_pct(before: float, after: float) -> float:
    """Length reduction in % of ``before`` (negative = expansion)."""
    return float(100.0 * (before - after) / before)


def chain_bend(q: np.ndarray, modules: tuple[int, ...], normal: np.ndarray) -> float:
    """Signed bend (rad) of a chain's skeleton about ``normal``: angle from its first to its
    last skeleton segment, projected on the plane ⊥ ``normal``."""
    p = skeleton_points(q, modules)
    n = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    a = p[1] - p[0]
    b = p[-1] - p[-2]
    a = a - (a @ n) * n
    b = b - (b @ n) * n
    return float(np.arctan2(np.cross(a, b) @ n, a @ b))


def curve_of(bend_left: float, bend_right: float, threshold: float = np.radians(5.0)) -> str:
    """'straight' if neither chain bends more than ``threshold`` (rad), 'C-curve' if both bend in
    the same sense about the truss normal, 'S-curve' if in opposite senses, else 'one-bent'."""
    bl, br = abs(bend_left) > threshold, abs(bend_right) > threshold
    if not bl and not br:
        return "straight"
    if bl != br:
        return "one-bent"
    return "C-curve" if np.sign(bend_left) == np.sign(bend_right) else "S-curve"


#: Tendons contracted at the end of each actuation phase of run_two_chain.
TWO_CHAIN_ACTUATED = {"right": ("right",), "left": ("right", "left"), "release": ()}


def two_chain_metrics(qs: np.ndarray, phases: list[str], chains: Mapping[str, tuple[int, ...]] = TWO_CHAIN_CHAINS) -> dict[str, Any]:
    """Fig. 7 metrics from samples ``qs`` (S, V, 3) labelled by ``phases`` (per sample).

    For every actuation phase ('right', then 'left', then 'release'; settling excluded) the %
    contraction of each chain's skeleton from the state before the phase to its last sample:
    ``right_contraction_pct`` and ``left_contraction_pct`` map phase name → %. Also the chain
    lengths over time and, at the end of each phase, the bends of the two chains relative to the
    settled state (deg, about the truss normal) and the shape name."""
    qs = np.asarray(qs)
    out: dict[str, Any] = {"samples": len(qs)}
    if len(qs) == 0:
        return out
    lengths = {name: np.array([chain_length(q, mods) for q in qs]) for name, mods in chains.items()}
    normal = plane_frame(qs[0])[2]
    out["chain_lengths_m"] = {k: v.tolist() for k, v in lengths.items()}
    right_pct: dict[str, float] = {}
    left_pct: dict[str, float] = {}
    shapes: dict[str, Any] = {}
    labels = np.asarray(phases)
    settled = np.flatnonzero(labels == "settle")
    rest = qs[settled[-1]] if len(settled) else qs[0]
    rest_bends = (chain_bend(rest, chains["left"], normal), chain_bend(rest, chains["right"], normal))
    order: list[str] = []
    for lab in labels:
        if lab not in order:
            order.append(str(lab))
    for phase in order:
        idx = np.flatnonzero(labels == phase)
        if phase in ("start", "settle") or len(idx) == 0:
            continue
        start = max(idx[0] - 1, 0)  # the state before the phase's first step
        end = idx[-1]
        right_pct[phase] = contraction_pct(lengths["right"][start], lengths["right"][end])
        left_pct[phase] = contraction_pct(lengths["left"][start], lengths["left"][end])
        bl = chain_bend(qs[end], chains["left"], normal) - rest_bends[0]
        br = chain_bend(qs[end], chains["right"], normal) - rest_bends[1]
        actuated = TWO_CHAIN_ACTUATED.get(phase, ())
        curve = curve_of(bl, br)
        shapes[phase] = {
            "actuated": list(actuated),
            "left_bend_deg": float(np.degrees(bl)),
            "right_bend_deg": float(np.degrees(br)),
            "curve": curve,
            "shape": "half-actuated" if len(actuated) == 1 else curve,
        }
    out["right_contraction_pct"] = right_pct
    out["left_contraction_pct"] = left_pct
    out["shapes"] = shapes
    return out


@dataclass
class TwoChainResult:
    steps: int
    metrics: dict[str, Any]
    trajectory: Trajectory
    completed: bool = True
    reason: str = ""


def two_chain_schedule(sim: Simulator, phase_steps: int, ratio: float = TWO_CHAIN_RATIO) -> Callable[[int], tuple[dict[str, float], str]]:
    """Targets per actuation step (0-based, after settling): the right tendon wound to ``ratio``
    of its length over 3/4 of ``phase_steps`` and held ('right'), then the left tendon likewise
    with the right one held ('left'), then both released ('release')."""
    names = sim.tendon_names
    lim = {t.name: (t.min_length, t.max_length) for t in sim.truss.tendons}
    ramp = max(round(0.75 * phase_steps), 1)
    state: dict[str, float] = {}
    order = ["right", "left", "release"]

    def current(name: str) -> float:
        return float(sim.tendon_lengths()[names.index(name)])

    def targets(step: int) -> tuple[dict[str, float], str]:
        phase = order[min(step // phase_steps, len(order) - 1)]
        f = min((step % phase_steps + 1) / ramp, 1.0)
        if phase == "right":
            state.setdefault("right0", current("right"))
            r0 = state["right0"]
            return {"right": r0 - f * (1.0 - ratio) * r0, "left": lim["left"][1]}, phase
        if phase == "left":
            state.setdefault("left0", current("left"))
            l0 = state["left0"]
            return {"right": ratio * state["right0"], "left": l0 - f * (1.0 - ratio) * l0}, phase
        return {"right": lim["right"][1], "left": lim["left"][1]}, phase

    return targets


def settle(sim: Simulator, traj: Trajectory, max_steps: int, on_step: StepCallback | None = None, tol: float = SETTLE_TOL, quiet: int = SETTLE_QUIET) -> tuple[bool, str]:
    """Step with every tendon slack (at its maximum length) until the truss is at rest
    (``quiet`` consecutive steps moving less than ``tol`` m) or ``max_steps``; recorded as
    phase 'settle'. Returns (ok, reason) like the driver."""
    sim.set_tendon_lengths({t.name: t.max_length for t in sim.truss.tendons})
    calm = 0
    traj.tendon_names = list(sim.tendon_names)
    if len(traj) == 0:
        traj.record(sim, "start")
    for k in range(max_steps):
        try:
            info = sim.step()
        except SimulationDiverged as exc:
            return False, f"SimulationDiverged: {exc}"
        traj.record(sim, "settle")
        if on_step is not None:
            on_step(sim, k + 1, max_steps, "settle")
        calm = calm + 1 if info.max_displacement < tol else 0
        if calm >= quiet:
            break
    return True, ""


def two_chain_phase_steps(steps: int | None) -> int:
    """Steps of each of the 2-DoF truss's three actuation phases for ``steps`` actuation steps."""
    return max(int(steps) // 3, 2) if steps is not None else TWO_CHAIN_PHASE_STEPS


def run_two_chain(
    scenario: Scenario | None = None,
    steps: int | None = None,
    cycles: int = 1,
    trajectory: Trajectory | None = None,
    on_step: StepCallback | None = None,
    ratio: float = TWO_CHAIN_RATIO,
    settle_steps: int = TWO_CHAIN_SETTLE_STEPS,
) -> TwoChainResult:
    """Settle (adaptive, at most ``settle_steps``), then contract right, then left (right held),
    then release. ``steps`` sets the actuation steps (3 phases; default 3 x 300); ``cycles``
    is accepted for CLI symmetry (one sequence)."""
    del cycles
    scenario = scenario or load_scenario("two-chain")
    sim = Simulator(scenario)
    phase_steps = two_chain_phase_steps(steps)
    traj = trajectory if trajectory is not None else Trajectory()
    completed, reason = settle(sim, traj, settle_steps, on_step)
    if completed:
        completed, reason = _drive(sim, 3 * phase_steps, two_chain_schedule(sim, phase_steps, ratio), traj, on_step)
    return TwoChainResult(steps=traj.steps, metrics=two_chain_metrics(np.asarray(traj.q), traj.phases), trajectory=traj, completed=completed, reason=reason)


#: A second left-chain tendon that contracts the left chain while bending it the other way
#: (joint (0,v3)=(2,v0) to joint (2,v3)=(4,v0)): with the right tendon it gives the S-curve,
#: where the decoupled left tendon gives the C-curve (docs/experiments.md).
TWO_CHAIN_S_CURVE_LEFT = ((0, 3), (2, 3))


def run_two_chain_shapes(
    scenario: Scenario | None = None, phase_steps: int = 200, ratio: float = TWO_CHAIN_RATIO, settle_steps: int = TWO_CHAIN_SETTLE_STEPS
) -> dict[str, Any]:
    """Fig. 7 (middle): the three shapes of the 2-DoF truss, each from the settled state with
    the decoupled layout: 'half-actuated' (right tendon only), 'C-curve' (then the decoupled
    left tendon), 'S-curve' (then the left tendon TWO_CHAIN_S_CURVE_LEFT instead). Each entry:
    bends of the two chains (deg, about the truss normal at rest), the curve class, contraction
    of both chains (%) from the settled state, and the final vertices ``q``."""
    from dataclasses import replace

    from .topology import Tendon

    base = scenario or load_scenario("two-chain")  # its tendons are the decoupled layout
    extra = Tendon("left_s", TWO_CHAIN_S_CURVE_LEFT[0], TWO_CHAIN_S_CURVE_LEFT[1], 1.0, 0.0, 1.0)
    base = replace(base, truss=base.truss.with_tendons((*base.truss.tendons, extra)))
    sim = Simulator(base)
    traj = Trajectory()
    ok, reason = settle(sim, traj, settle_steps)
    if not ok:
        raise SimulationDiverged(reason)
    rest = sim.q.copy()
    normal = plane_frame(np.asarray(traj.q[0]))[2]
    names = sim.tendon_names
    lim = {t.name: t.max_length for t in base.truss.tendons}

    def contract(sim: Simulator, name: str, hold: dict[str, float]) -> dict[str, float]:
        # wound linearly over 3/4 of the phase, as in run_two_chain (a step command can jam
        # modules against each other: the collision barrier then holds a kN tendon still)
        start = float(sim.tendon_lengths()[names.index(name)])
        ramp = max(round(0.75 * phase_steps), 1)
        for k in range(phase_steps):
            f = min((k + 1) / ramp, 1.0)
            sim.set_tendon_lengths({**lim, **hold, name: start - f * (1.0 - ratio) * start})
            sim.step()
        return {**hold, name: ratio * start}

    rest_bends = (chain_bend(rest, TWO_CHAIN_CHAINS["left"], normal), chain_bend(rest, TWO_CHAIN_CHAINS["right"], normal))

    def describe(q: np.ndarray) -> dict[str, Any]:
        # bends relative to the settled state (gravity alone already bends the chains a little)
        bl = chain_bend(q, TWO_CHAIN_CHAINS["left"], normal) - rest_bends[0]
        br = chain_bend(q, TWO_CHAIN_CHAINS["right"], normal) - rest_bends[1]
        return {
            "left_bend_deg": float(np.degrees(bl)),
            "right_bend_deg": float(np.degrees(br)),
            "curve": curve_of(bl, br),
            "left_contraction_pct": contraction_pct(chain_length(rest, TWO_CHAIN_CHAINS["left"]), chain_length(q, TWO_CHAIN_CHAINS["left"])),
            "right_contraction_pct": contraction_pct(chain_length(rest, TWO_CHAIN_CHAINS["right"]), chain_length(q, TWO_CHAIN_CHAINS["right"])),
            "q": q.copy(),
        }

    out: dict[str, Any] = {"rest": describe(rest)}
    hold = contract(sim, "right", {})
    out["half-actuated"] = describe(sim.q)
    half = sim.q.copy()
    contract(sim, "left", hold)
    out["C-curve"] = describe(sim.q)
    sim.q = half.copy()
    contract(sim, "left_s", hold)
    out["S-curve"] = describe(sim.q)
    return out


# ---------------------------------------------------------------------------------------------
# ring gait (Section V-C, Fig. 8-9)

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
    completed, reason = _drive(sim, total, ring_schedule(scenario, start), traj, on_step)
    return RingResult(steps=traj.steps, metrics=ring_metrics(np.asarray(traj.q), per_cycle_steps, tracked), trajectory=traj, completed=completed, reason=reason)


# ---------------------------------------------------------------------------------------------
# common driver


def _drive(
    sim: Simulator,
    total: int,
    schedule: Callable[[int], tuple[dict[str, float], str]],
    traj: Trajectory,
    on_step: StepCallback | None,
) -> tuple[bool, str]:
    """Step ``sim`` ``total`` times with the scheduled tendon targets, recording every step.

    A ``SimulationDiverged`` ends the run (returns (False, message)); KeyboardInterrupt and
    other exceptions propagate, leaving ``traj`` holding everything recorded so far."""
    traj.tendon_names = list(sim.tendon_names)
    if len(traj) == 0:
        traj.record(sim, "start")
    for k in range(total):
        targets, phase = schedule(k)
        sim.set_tendon_lengths(targets)
        try:
            sim.step()
        except SimulationDiverged as exc:
            return False, f"SimulationDiverged: {exc}"
        traj.record(sim, phase)
        if on_step is not None:
            on_step(sim, k + 1, total, phase)
    return True, ""


EXPERIMENTS = ("gripper", "two-chain", "ring")


def experiment_of(scenario: Scenario) -> str:
    """Which experiment a scenario runs: its ``experiment`` field, else guessed from its gait /
    tendon names."""
    if scenario.experiment:
        return scenario.experiment
    if scenario.gait is not None:
        return "ring"
    names = set(scenario.truss.tendon_names)
    if {"close", "open"} <= names:
        return "gripper"
    if {"left", "right"} <= names:
        return "two-chain"
    raise ValueError(f"{scenario.source}: cannot tell which experiment to run; set 'experiment: gripper|two-chain|ring'")


def metrics_for(experiment: str, scenario: Scenario, traj: Trajectory) -> dict[str, Any]:
    """Metrics of a (possibly partial) trajectory of ``experiment``."""
    qs = np.asarray(traj.q)
    if experiment == "gripper":
        return gripper_metrics(qs, traj.phases)
    if experiment == "two-chain":
        return two_chain_metrics(qs, traj.phases)
    if experiment == "ring":
        gait = scenario.gait
        spc = gait.steps_per_phase * len(gait.phases) if gait is not None else max(len(qs) - 1, 1)
        return ring_metrics(qs, spc)
    raise ValueError(f"unknown experiment {experiment!r}; known: {EXPERIMENTS}")


def run_experiment(
    experiment: str,
    scenario: Scenario,
    steps: int | None = None,
    cycles: int | None = None,
    trajectory: Trajectory | None = None,
    on_step: StepCallback | None = None,
) -> GripperResult | TwoChainResult | RingResult:
    """Dispatch to :func:`run_gripper`, :func:`run_two_chain` or :func:`run_ring_gait`."""
    if experiment == "gripper":
        return run_gripper(scenario, steps=steps, cycles=cycles or 1, trajectory=trajectory, on_step=on_step)
    if experiment == "two-chain":
        return run_two_chain(scenario, steps=steps, cycles=cycles or 1, trajectory=trajectory, on_step=on_step)
    if experiment == "ring":
        return run_ring_gait(scenario, cycles=cycles or 5, steps=steps, trajectory=trajectory, on_step=on_step)
    raise ValueError(f"unknown experiment {experiment!r}; known: {EXPERIMENTS}")


def total_steps(experiment: str, scenario: Scenario, steps: int | None, cycles: int | None) -> int:
    """Number of steps :func:`run_experiment` will take at most (for progress bars); the 2-DoF
    truss's ``steps`` are its actuation steps, after an adaptive settling phase."""
    if experiment == "two-chain":
        return TWO_CHAIN_SETTLE_STEPS + 3 * two_chain_phase_steps(steps)
    if steps is not None:
        return int(steps)
    if experiment == "gripper":
        return GRIPPER_STEPS * (cycles or 1)
    gait = scenario.gait
    assert gait is not None
    return (cycles or 5) * gait.steps_per_phase * len(gait.phases)
