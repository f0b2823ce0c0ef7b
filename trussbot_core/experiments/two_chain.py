"""The 2-DoF truss (Section V-B, Fig. 7): first the right tendon, then the left one is
contracted; lengths of the two chains' central skeletons; half-actuated, C- and S-curve shapes.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Scenario, load_scenario
from ..integrator import SimulationDiverged, Simulator
from .common import (
    StepCallback,
    Trajectory,
    drive,
    module_centroids,
    plane_frame,
)
from .registry import Experiment, register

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
        completed, reason = drive(sim, 3 * phase_steps, two_chain_schedule(sim, phase_steps, ratio), traj, on_step)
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

    from ..topology import Tendon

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


def _plots(scenario: Scenario, traj: Trajectory, metrics: dict[str, Any], out: Path) -> list[Path]:
    from ..experiment_plots import plot_two_chain

    return [Path(plot_two_chain(np.asarray(traj.times), metrics, traj.phases, out / "two_chain_lengths.png"))]


def _summary_lines(s: dict[str, Any]) -> list[str]:
    if "right_contraction_pct" not in s:
        return []
    return [
        f"  {phase} tendon: right chain {s['right_contraction_pct'][phase]:.1f} %, left chain {s['left_contraction_pct'][phase]:.1f} %"
        for phase in s["right_contraction_pct"]
    ]


EXPERIMENT = register(
    Experiment(
        name="two-chain",
        recognises=lambda sc: sc.gait is None and {"left", "right"} <= set(sc.truss.tendon_names),
        run=lambda sc, steps, cycles, trajectory, on_step: run_two_chain(sc, steps=steps, cycles=cycles or 1, trajectory=trajectory, on_step=on_step),
        metrics=lambda sc, traj: two_chain_metrics(np.asarray(traj.q), traj.phases),
        # settling is adaptive (at most TWO_CHAIN_SETTLE_STEPS), then the three phases
        total_steps=lambda sc, steps, cycles: TWO_CHAIN_SETTLE_STEPS + 3 * two_chain_phase_steps(steps),
        summary_extra=lambda sc: {"paper": PAPER_TWO_CHAIN},
        plots=_plots,
        summary_lines=_summary_lines,
    )
)
