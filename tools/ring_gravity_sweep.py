"""Ring gait against the weight: twist per cycle, drift and joint gaps against the gravity scale
and the joint stiffness, with the hardware options of issue 16 (docs/ring-weight.md).

    .venv/bin/python tools/ring_gravity_sweep.py [--config ring] [--cycles 2] [--max-iter 100]
        [--scales 0 0.001 0.01 0.02 0.05 0.1 1] [--joint-factors 1 10 100] [--json OUT.json]
        [--set NAME=VALUE ...] [--masses as-built]

Each run is the configuration's gait with gravity = scale × 9.81 m/s² (and, for the joint
sweep, k_joint × factor at 1 g), everything else as configured; the Newton loop may take up to
``--max-iter`` iterations per step, and the table says how many steps still hit that cap.
``--set`` overrides model parameters of every run (e.g. ``--set joint_preload=2``
``--set collision_shape=frame``); ``--masses as-built`` gives every module its estimated
hardware mass (``config.as_built_masses``: the motor modules of the gait's spools, a battery on
module 24 and the controller on 28, as ``config/ring31_hardware.yaml``).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from typing import Any

import numpy as np

from trussbot_core.collision import SelfCollision
from trussbot_core.config import Scenario, as_built_masses, load_scenario
from trussbot_core.integrator import Simulator
from trussbot_core.params import setting_argument
from trussbot_core.scenarios import run_ring_gait

G = 9.81
#: The as-built placement of the battery and the controller (not in the paper).
BATTERY_MODULE, CONTROLLER_MODULE = 24, 28


def with_as_built_masses(scenario: Scenario) -> Scenario:
    """The scenario with the hardware's estimated module masses: spool modules carry a servo."""
    m = as_built_masses()
    masses = np.full(scenario.truss.n_modules, m["passive"])
    spools = [t.a[0] for t in scenario.truss.tendons]
    masses[spools] = m["motor"]
    masses[BATTERY_MODULE] = m["battery"]
    masses[CONTROLLER_MODULE] = m["controller"]
    return replace(scenario, truss=replace(scenario.truss, module_mass=masses))


def run(config: str, cycles: int, max_iter: int, settings: dict[str, Any] | None = None, masses: str | None = None, **overrides: float) -> dict[str, Any]:
    """One gait run with ``settings`` and ``overrides`` of the model parameters; its summary row."""
    scenario = load_scenario(config)
    scenario = replace(scenario, params=scenario.params.with_overrides(newton_max_iter=max_iter, **(settings or {}), **overrides))
    if masses == "as-built":
        scenario = with_as_built_masses(scenario)
    infos: list[Any] = []
    tensions: list[float] = []
    solid_gaps: list[float] = []
    # with open frames: how close the solid tetrahedra come (< 0: a frame passed through a face)
    solid = None
    if scenario.params.collision_shape == "frame":
        solid = SelfCollision(scenario.truss.n_modules, Simulator(scenario).collision_exclusions(), d_max=1e-9)

    def record(sim: Any, *_: Any) -> None:
        infos.append(sim.last_info)
        tensions.append(float(sim.tendon_tensions().max(initial=0.0)))
        if solid is not None:
            solid_gaps.append(solid.detect(sim.q).min_distance)

    started = time.perf_counter()
    result = run_ring_gait(scenario, cycles=cycles, on_step=record)
    m = result.metrics
    return {
        **(settings or {}),
        **overrides,
        "ring_mass_g": round(1e3 * float(scenario.truss.module_mass.sum()), 1),
        "mean_twist_per_cycle_deg": [round(x, 1) for x in m["mean_twist_per_cycle_deg"]],
        "tracked_twist_per_cycle_deg": [round(x, 1) for x in m["twist_per_cycle_deg"]],
        "centroid_drift_mm": round(1e3 * m["centroid_drift_m"], 1),
        "largest_joint_gap_mm": round(1e3 * max(i.max_joint_gap for i in infos), 2) if infos else None,
        "largest_tension_N": round(max(tensions), 2) if tensions else None,
        "steps_at_iteration_cap": sum(i.iterations >= max_iter and not i.converged for i in infos),
        "iterations_mean": round(float(np.mean([i.iterations for i in infos])), 1) if infos else None,
        "chord_moves_mean": round(float(np.mean([i.chord_moves for i in infos])), 1) if infos else None,
        **({"solid_min_distance_mm": round(1e3 * min(solid_gaps), 2), "steps_solids_overlap": sum(g < 0 for g in solid_gaps)} if solid_gaps else {}),
        "completed": result.completed,
        "wall_s": round(time.perf_counter() - started, 1),
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="ring")
    ap.add_argument("--cycles", type=int, default=2)
    ap.add_argument("--max-iter", type=int, default=100)
    ap.add_argument("--scales", type=float, nargs="*", default=[0, 0.001, 0.01, 0.02, 0.05, 0.1, 1])
    ap.add_argument("--joint-factors", type=float, nargs="*", default=[1, 10, 100])
    ap.add_argument("--set", action="append", default=[], type=setting_argument, metavar="NAME=VALUE", help="model parameter of every run")
    ap.add_argument("--masses", choices=["config", "as-built"], default="config")
    ap.add_argument("--json", default=None, help="write the rows to this file")
    a = ap.parse_args(argv)
    settings = dict(a.set)
    k_joint = load_scenario(a.config).params.k_joint
    rows = []
    for scale in a.scales:
        rows.append({"sweep": "gravity", "scale_g": scale, **run(a.config, a.cycles, a.max_iter, settings, a.masses, gravity=scale * G)})
        print(json.dumps(rows[-1]), flush=True)
    for factor in a.joint_factors:
        rows.append({"sweep": "k_joint at 1 g", "k_joint_factor": factor, **run(a.config, a.cycles, a.max_iter, settings, a.masses, gravity=G, k_joint=factor * k_joint)})
        print(json.dumps(rows[-1]), flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
