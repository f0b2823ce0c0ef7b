"""What every experiment shares: the recorded :class:`Trajectory`, the driver that steps a
simulator through a schedule, and small pure geometric helpers of the metrics. Units SI (m, s,
rad).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from ..integrator import SimulationDiverged, Simulator

#: on_step(sim, step_index (1-based), total_steps, phase label) — progress / incremental output.
StepCallback = Callable[[Simulator, int, int, str], None]
#: schedule(step (0-based)) -> (tendon targets name -> m, phase label)
Schedule = Callable[[int], tuple[dict[str, float], str]]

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
# common driver


def drive(
    sim: Simulator,
    total: int,
    schedule: Schedule,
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
