"""The runs behind the claims: each computation is one picklable function of a :class:`Budget`
and a figure directory, run once however many claims read it (in a worker process).

A computation returns plain data (metrics, wall time, the command that redoes it, figure and
animation files it wrote); claims.py turns that into verdicts. Everything physical comes from
the existing functions: ``cli.analysis_report`` and ``analysis`` (DoF, modes),
``geometry.screw_of`` (helix), ``scenarios.run_*`` and their metrics (experiments),
``experiment_plots`` / ``plotting`` (figures), ``animate`` (GIFs).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

#: Steps of one ring gait cycle (5 phases × 48 steps) and the paper's run lengths.
RING_CYCLE_STEPS = 240
PAPER_RING_STEPS = 1200
PAPER_GRIPPER_STEPS = 2311


@dataclass(frozen=True)
class Budget:
    """Run lengths of one ``reproduce`` (full: the paper's; quick: shorter, same claims)."""

    quick: bool
    gripper_steps: int
    sweep_steps: int
    sweep_k: tuple[float, ...]
    two_chain_phase_steps: int
    two_chain_settle_steps: int
    shapes_phase_steps: int
    ring_mm_steps: int
    ring_1g_steps: int
    chain_sizes: tuple[int, ...]
    animation_frames: int

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


#: k_torsion values (N·m/rad) of the gripper sweep: 0 (the paper's model) up to where A and F
#: follow large arcs and beyond, where the torsion starts to stiffen the four-bar (docs/torsion.md).
SWEEP_K = (0.0, 0.003, 0.01, 0.03, 0.1)

#: The sweep's value at which A and F follow large arcs (like the hardware), drawn in full.
HARDWARE_LIKE_K = 0.03

FULL = Budget(
    quick=False,
    gripper_steps=PAPER_GRIPPER_STEPS,
    sweep_steps=500,
    sweep_k=SWEEP_K,
    two_chain_phase_steps=300,
    two_chain_settle_steps=1500,
    shapes_phase_steps=200,
    ring_mm_steps=PAPER_RING_STEPS,
    ring_1g_steps=RING_CYCLE_STEPS,
    chain_sizes=(4, 8, 14, 40),
    animation_frames=36,
)
QUICK = Budget(
    quick=True,
    gripper_steps=300,
    sweep_steps=160,
    sweep_k=(0.0, 0.01, 0.03),
    two_chain_phase_steps=40,
    two_chain_settle_steps=150,
    shapes_phase_steps=30,
    ring_mm_steps=48,
    ring_1g_steps=48,
    chain_sizes=(8, 14),
    animation_frames=16,
)


def _wall(t0: float) -> float:
    return round(time.perf_counter() - t0, 3)


def _steps_flag(budget: Budget, steps: int, paper: int) -> str:
    return "" if steps == paper and not budget.quick else f" --steps {steps}"


class _Newton:
    """on_step callback collecting Newton iterations and chord moves per step."""

    def __init__(self) -> None:
        self.iterations: list[int] = []
        self.chord_moves: list[int] = []
        self.cap = 0  # the run's newton_max_iter, read from its simulator

    def __call__(self, sim: Any, k: int, total: int, phase: str) -> None:
        self.cap = int(sim.params.newton_max_iter)
        if sim.last_info is not None:
            self.iterations.append(int(sim.last_info.iterations))
            self.chord_moves.append(int(sim.last_info.chord_moves))

    def summary(self) -> dict[str, Any]:
        its = np.asarray(self.iterations)
        return {
            "iterations_mean": float(its.mean()) if its.size else None,
            "chord_moves_mean": float(np.mean(self.chord_moves)) if its.size else None,
            "at_cap": int((its >= self.cap).sum()) if its.size else 0,
        }


def _strip(metrics: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in metrics.items() if k not in ("tracked_angle_deg", "chain_lengths_m")}


def _run_record(res: Any, wall: float) -> dict[str, Any]:
    """What every simulated computation records of its run ``res`` (an experiment's result):
    wall time s, steps, whether it completed (and why not), its metrics."""
    return {"wall_time_s": wall, "steps": res.steps, "completed": res.completed, "reason": res.reason, "metrics": _strip(res.metrics)}


# ---------------------------------------------------------------------------------------------


def analysis_facts(budget: Budget, figdir: Path) -> dict[str, Any]:
    """DoF of chains of several lengths, the ring and the 2-DoF truss; the helix; Fig. 2-3 mode figures."""
    from .. import analysis, geometry, plotting
    from ..cli import analysis_report, load

    t0 = time.perf_counter()
    nullity = {}
    for n in budget.chain_sizes:
        sc = load("chain", n)
        nullity[n] = analysis.rigidity_nullity(sc.truss, sc.q0)
    chain14 = analysis_report(load("chain", 14))
    ring = analysis_report(load("ring", None))
    two = analysis_report(load("two-chain", None))
    screw = geometry.screw_of(load("chain", 14).q0)
    figures = []
    for name, modules in (("chain", 14), ("ring", None)):
        sc = load(name, modules)
        null = analysis.rigidity_null_space(sc.truss, sc.q0)
        modes = analysis.stiffness_modes(sc.truss, sc.q0, sc.params.k_edge, sc.params.k_joint, k=null.shape[1] + 4, null_basis=null)
        path = figdir / f"{name}_modes.png"
        shapes = plotting.plot_modes(sc.truss, sc.q0, modes, path, count=4)
        figures.append({"path": str(path), "caption": f"{name}: lowest non-rigid modes ({', '.join(s.label for s in shapes)})"})
    keep = ("modules", "connections", "rigidity_nullity", "internal_dof", "zero_modes", "rigid_modes", "internal_modes", "first_nonzero_eigenvalue", "stiffness_eigenvalues")
    return {
        "wall_time_s": _wall(t0),
        "chain_nullity": {str(k): int(v) for k, v in nullity.items()},
        "chain14": {k: chain14[k] for k in keep},
        "ring": {k: ring[k] for k in keep},
        "two_chain": {k: two[k] for k in keep},
        "helix": {
            "twist_per_module_deg": float(np.degrees(screw.twist_per_module)),
            "modules_per_turn": float(screw.modules_per_turn),
            "rise_per_module_m": float(screw.rise_per_module),
        },
        "figures": figures,
        "command": "trussbot analyze chain --modules 14 --json; trussbot analyze ring --json; trussbot analyze two-chain --json; "
        "trussbot modes chain --modules 14 -o chain_modes.png; trussbot modes ring -o ring_modes.png",
    }


def gripper(budget: Budget, figdir: Path) -> dict[str, Any]:
    """Fig. 6: the gripper closes and re-opens (k_torsion 0); paths figure and animation."""
    from .. import experiment_plots, scenarios
    from ..animate import write_animations
    from ..config import load_scenario

    sc = load_scenario("gripper")
    newton = _Newton()
    t0 = time.perf_counter()
    res = scenarios.run_gripper(sc, steps=budget.gripper_steps, on_step=newton)
    wall = _wall(t0)
    qs = np.asarray(res.trajectory.q)
    labels = np.asarray(res.trajectory.phases)
    close = np.flatnonzero((labels == "start") | (labels == "close"))
    paths = experiment_plots.plot_gripper(qs[close], res.metrics, figdir / "gripper_paths.png")
    image = scenarios.bar_frame_2d(scenarios.gripper_image_paths(qs[close]))
    arcs = {key: _arc_of(image[key]) for key in ("A", "B", "E", "F")}
    times = [f"gripper, t = {t:.1f} s ({p})" for t, p in zip(res.trajectory.times, res.trajectory.phases, strict=True)]
    anim = write_animations(qs, sc.truss.edges(), figdir / "gripper", frames=budget.animation_frames, titles=times, view=(90.0, -90.0))
    return {
        **_run_record(res, wall),
        "arcs": arcs,
        "newton": newton.summary(),
        "figures": [{"path": str(paths), "caption": "gripper: tracked points A-F in the C-D bar frame, closing stroke (k_torsion = 0)"}],
        "animations": anim,
        "command": f"trussbot simulate gripper{_steps_flag(budget, budget.gripper_steps, PAPER_GRIPPER_STEPS)} --out DIR --animate gripper.gif",
    }


def _arc_of(points: np.ndarray) -> dict[str, float]:
    """Circle fit of a (P, 2) path: radius, RMS spread, swept angle; and its straightness."""
    from .. import scenarios

    centre, radius, spread = scenarios.fit_circle(points)
    dev, extent = scenarios.line_deviation(points)
    return {
        "radius_m": radius,
        "spread_m": spread,
        "angle_deg": float(np.degrees(scenarios.arc_angle(points, centre))),
        "straightness": dev / extent if extent > 0 else float("nan"),
        "extent_m": extent,
    }


def gripper_torsion_sweep(budget: Budget, figdir: Path) -> dict[str, Any]:
    """A and F against k_torsion: arc radius, swept angle, straightness of the closing stroke."""
    from .. import experiment_plots, scenarios
    from ..config import load_scenario

    base = load_scenario("gripper")
    t0 = time.perf_counter()
    rows = []
    strokes = {}
    for k in budget.sweep_k:
        sc = replace(base, params=base.params.with_overrides(k_torsion=k))
        t1 = time.perf_counter()
        res = scenarios.run_gripper(sc, steps=budget.sweep_steps)
        qs = np.asarray(res.trajectory.q)
        labels = np.asarray(res.trajectory.phases)
        close = qs[np.flatnonzero((labels == "start") | (labels == "close"))]
        paths = scenarios.bar_frame_2d(scenarios.gripper_image_paths(close))
        strokes[k] = paths
        row: dict[str, Any] = {"k_torsion": k, "completed": res.completed, "wall_time_s": _wall(t1)}
        for key in ("A", "F", "B", "E"):
            row[key] = _arc_of(paths[key])
        rows.append(row)
        if k == HARDWARE_LIKE_K:
            experiment_plots.plot_gripper(close, res.metrics, figdir / "gripper_paths_torsion.png")
    fig_path = figdir / "gripper_torsion_sweep.png"
    _plot_sweep(rows, strokes, fig_path)
    return {
        "wall_time_s": _wall(t0),
        "steps": budget.sweep_steps,
        "rows": rows,
        "figures": [
            {"path": str(fig_path), "caption": "gripper: A and F paths (C-D bar frame) and their arc radius / straightness against k_torsion"},
            {"path": str(figdir / "gripper_paths_torsion.png"), "caption": f"gripper paths at k_torsion = {HARDWARE_LIKE_K:g} N·m/rad"},
        ],
        "command": "trussbot reproduce --out DIR --only gripper-af-arcs-torsion",
    }


def _plot_sweep(rows: list[dict[str, Any]], strokes: dict[float, dict[str, np.ndarray]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10.0, 4.2))
    colours = plt.cm.viridis(np.linspace(0, 0.9, len(rows)))
    for colour, row in zip(colours, rows, strict=True):
        paths = strokes[row["k_torsion"]]
        for key, style in (("A", "-"), ("F", "--"), ("B", ":"), ("E", ":")):
            p = 1e3 * paths[key]
            ax0.plot(p[:, 0], p[:, 1], style, color=colour, lw=1.2, label=f"k = {row['k_torsion']:g}" if key == "A" else None)
    c, d = 1e3 * strokes[rows[0]["k_torsion"]]["C"].mean(axis=0), 1e3 * strokes[rows[0]["k_torsion"]]["D"].mean(axis=0)
    ax0.plot([c[0], d[0]], [c[1], d[1]], "k-", lw=3)
    ax0.set_aspect("equal")
    ax0.set_title("A (solid), F (dashed), B/E (dotted); bar C-D held", fontsize=9)
    ax0.set_xlabel("x (mm)")
    ax0.set_ylabel("y (mm)")
    ax0.legend(fontsize=7, title="k_torsion (N·m/rad)", title_fontsize=7)
    ks = np.array([max(r["k_torsion"], 1e-4) for r in rows])
    for key, marker in (("A", "o"), ("F", "s")):
        ax1.semilogx(ks, [r[key]["straightness"] for r in rows], marker + "-", label=f"{key}: straightness (RMS off line / extent)")
        ax1.semilogx(ks, [r[key]["angle_deg"] / 360.0 for r in rows], marker + ":", label=f"{key}: arc angle / 360°")
    ax1.set_xlabel("k_torsion (N·m/rad; 0 drawn at 1e-4)")
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=7)
    ax1.set_title("A/F: from lines to arcs", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def two_chain(budget: Budget, figdir: Path) -> dict[str, Any]:
    """Fig. 7 (bottom): right tendon, then left; chain contractions; lengths figure."""
    from .. import experiment_plots, scenarios
    from ..config import load_scenario

    sc = load_scenario("two-chain")
    t0 = time.perf_counter()
    res = scenarios.run_two_chain(sc, steps=3 * budget.two_chain_phase_steps, settle_steps=budget.two_chain_settle_steps)
    wall = _wall(t0)
    fig = experiment_plots.plot_two_chain(np.asarray(res.trajectory.times), res.metrics, res.trajectory.phases, figdir / "two_chain_lengths.png")
    flag = "" if not budget.quick else f" --steps {3 * budget.two_chain_phase_steps}"
    return {
        **_run_record(res, wall),
        "figures": [{"path": str(fig), "caption": "2-DoF truss: chain skeleton lengths, right tendon then left"}],
        "command": f"trussbot simulate two-chain{flag} --out DIR",
    }


def two_chain_shapes(budget: Budget, figdir: Path) -> dict[str, Any]:
    """Fig. 7 (middle): half-actuated, C-curve, S-curve from the settled truss; snapshots."""
    from .. import experiment_plots, scenarios
    from ..config import load_scenario

    sc = load_scenario("two-chain")
    t0 = time.perf_counter()
    shapes = scenarios.run_two_chain_shapes(sc, phase_steps=budget.shapes_phase_steps, settle_steps=budget.two_chain_settle_steps)
    wall = _wall(t0)
    names = ["rest", "half-actuated", "C-curve", "S-curve"]
    qs = np.asarray([shapes[n]["q"] for n in names])
    fig = experiment_plots.plot_snapshots(qs, sc.truss.edges(), list(range(len(names))), figdir / "two_chain_shapes.png", names)
    return {
        "wall_time_s": wall,
        "shapes": {n: {k: v for k, v in shapes[n].items() if k != "q"} for n in names},
        "figures": [{"path": str(fig), "caption": "2-DoF truss: settled, half-actuated, C-curve, S-curve"}],
        "command": "trussbot reproduce --out DIR --only two-chain-shapes",
    }


def _ring(config: str, steps: int, budget: Budget, figdir: Path, stem: str, animate: bool) -> dict[str, Any]:
    from .. import experiment_plots, scenarios
    from ..animate import write_animations
    from ..config import load_scenario

    sc = load_scenario(config)
    newton = _Newton()
    t0 = time.perf_counter()
    res = scenarios.run_ring_gait(sc, steps=steps, on_step=newton)
    wall = _wall(t0)
    qs = np.asarray(res.trajectory.q)
    gait = sc.gait
    assert gait is not None
    spp = gait.steps_per_phase
    figures = [{"path": str(experiment_plots.plot_ring_twist(res.metrics, spp, figdir / f"{stem}_twist.png")), "caption": f"{config}: tracked edge angle against actuation steps"}]
    edges = sc.truss.edges()
    cycle = [i for i in range(0, RING_CYCLE_STEPS + 1, spp) if i < len(qs)]
    figures.append({
        "path": str(experiment_plots.plot_snapshots(qs, edges, cycle, figdir / f"{stem}_cycle.png", [f"actuation step {i // spp}" for i in cycle])),
        "caption": f"{config}: snapshots over the first gait cycle, at the start of every tendon pair's phase (Fig. 8 top)",
    })
    ends = [i for i in range(0, 5 * RING_CYCLE_STEPS, RING_CYCLE_STEPS) if i < len(qs)]
    if len(ends) > 1:
        figures.append({
            "path": str(experiment_plots.plot_snapshots(qs, edges, ends, figdir / f"{stem}_cycles.png", [f"end of cycle {i // RING_CYCLE_STEPS}" for i in ends])),
            "caption": f"{config}: snapshots at the end of every cycle (Fig. 8 bottom)",
        })
    anim: dict[str, str] = {}
    if animate:
        first = qs[: RING_CYCLE_STEPS + 1]
        titles = [f"ring, step {i} (pair {min(i // spp, 4) + 1})" for i in range(len(first))]
        anim = write_animations(first, edges, figdir / f"{stem}_cycle", frames=budget.animation_frames, titles=titles, view=(35.0, -60.0))
    cycles = "" if steps == PAPER_RING_STEPS and not budget.quick else f" --steps {steps}"
    return {
        **_run_record(res, wall),
        "steps_per_phase": spp,
        "mean_angle_deg": np.degrees(scenarios.all_edge_angle_series(qs).mean(axis=1)).tolist()[:: max(spp // 8, 1)],
        "newton": newton.summary(),
        "figures": figures,
        "animations": anim,
        "command": f"trussbot simulate {config}{cycles if config != 'ring' or budget.quick else ' --cycles 1'} --out DIR" + (" --animate ring.gif" if animate else ""),
    }


def ring_mm(budget: Budget, figdir: Path) -> dict[str, Any]:
    """Fig. 8-9 with the paper's gravity in mm units (ring-mm-gravity): the everting gait."""
    return _ring("ring-mm-gravity", budget.ring_mm_steps, budget, figdir, "ring_mm", animate=True)


def ring_1g(budget: Budget, figdir: Path) -> dict[str, Any]:
    """The same gait at real gravity (config ring31: the hardware's preloaded band joints, servo
    torque limit and masses as built; docs/ring-weight.md)."""
    return _ring("ring", budget.ring_1g_steps, budget, figdir, "ring_1g", animate=False)


#: name → (function, relative cost for scheduling: the most expensive start first)
COMPUTATIONS: dict[str, tuple[Callable[[Budget, Path], dict[str, Any]], float]] = {
    "ring-mm": (ring_mm, 10.0),
    "ring-1g": (ring_1g, 4.0),
    "gripper": (gripper, 4.0),
    "gripper-torsion-sweep": (gripper_torsion_sweep, 5.0),
    "two-chain": (two_chain, 3.0),
    "two-chain-shapes": (two_chain_shapes, 3.0),
    "analysis": (analysis_facts, 0.5),
}


def run_computation(name: str, budget: Budget, figdir: str) -> dict[str, Any]:
    """Run one computation (in a worker: BLAS single-threaded). Never raises: an exception is
    returned as ``{"error": ...}`` so the claims that read it are shown as not reproduced."""
    from threadpoolctl import threadpool_limits

    t0 = time.perf_counter()
    try:
        with threadpool_limits(limits=1, user_api="blas"):
            return COMPUTATIONS[name][0](budget, Path(figdir))
    except Exception as exc:  # reported in the results, never lost
        return {"error": f"{type(exc).__name__}: {exc}", "wall_time_s": _wall(t0)}
