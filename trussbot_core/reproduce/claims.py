"""The paper's claims, one entry each: where the paper makes it, its value, which computation
gives ours, and the verdict criterion, stated in the entry and applied by its ``judge``.

Verdicts: ``reproduced`` (the criterion holds), ``differs`` (the qualitative claim holds, the
paper's number does not, or the other way round — the note says which), ``not reproduced``
(the claim fails in the model, or its computation failed). A judge receives the results of
the computations it names and returns an :class:`Outcome`; it never raises on a partial or
failed computation (a missing number is itself a verdict).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .computations import PAPER_GRIPPER_STEPS, PAPER_RING_STEPS, RING_CYCLE_STEPS

REPRODUCED, DIFFERS, NOT_REPRODUCED = "reproduced", "differs", "not reproduced"
VERDICTS = (REPRODUCED, DIFFERS, NOT_REPRODUCED)

#: The paper's MATLAB run times (Section V, Intel i7-6700): gripper 2311 steps, ring 1200 steps.
PAPER_GRIPPER_S = 25.0
PAPER_RING_S = 196.7


@dataclass(frozen=True)
class Outcome:
    """``ours``: one line in the table; ``numbers``: the values behind it; ``note``: why."""

    verdict: str
    ours: str
    numbers: dict[str, Any] = field(default_factory=dict)
    note: str = ""


Judge = Callable[[Mapping[str, dict[str, Any]]], Outcome]


@dataclass(frozen=True)
class Claim:
    id: str
    title: str
    section: str
    figure: str
    paper: str
    criterion: str
    needs: tuple[str, ...]
    judge: Judge
    #: which figures of the computations belong to this claim (file names, without directory)
    figures: tuple[str, ...] = ()


def _failed(results: Mapping[str, dict[str, Any]], needs: tuple[str, ...]) -> Outcome | None:
    for name in needs:
        r = results.get(name)
        if r is None:
            return Outcome(NOT_REPRODUCED, "not run", note=f"computation {name!r} did not run")
        if "error" in r:
            return Outcome(NOT_REPRODUCED, "computation failed", note=f"{name}: {r['error']}")
    return None


def _guard(needs: tuple[str, ...]) -> Callable[[Judge], Judge]:
    def wrap(judge: Judge) -> Judge:
        def run(results: Mapping[str, dict[str, Any]]) -> Outcome:
            failed = _failed(results, needs)
            if failed is not None:
                return failed
            try:
                return judge(results)
            except (KeyError, IndexError, TypeError, ValueError) as exc:  # a partial run's metrics
                return Outcome(NOT_REPRODUCED, "no value", note=f"metric missing: {type(exc).__name__}: {exc}")

        return run

    return wrap


# ---------------------------------------------------------------------------------------------
# analysis


@_guard(("analysis",))
def _chain_dof(r: Mapping[str, dict[str, Any]]) -> Outcome:
    null = r["analysis"]["chain_nullity"]
    internal = {n: v - 6 for n, v in null.items()}
    ok = all(v == 3 for v in internal.values())
    sizes = ", ".join(f"N={n}: {v}" for n, v in internal.items())
    return Outcome(REPRODUCED if ok else NOT_REPRODUCED, f"internal DoF {sizes} (rigidity nullity − 6)", {"internal_dof": internal})


@_guard(("analysis",))
def _chain_zero_modes(r: Mapping[str, dict[str, Any]]) -> Outcome:
    c = r["analysis"]["chain14"]
    ok = c["zero_modes"] == 9 and c["rigid_modes"] == 6
    first = c["first_nonzero_eigenvalue"]
    return Outcome(
        REPRODUCED if ok else NOT_REPRODUCED,
        f"{c['zero_modes']} zero eigenvalues of K ({c['rigid_modes']} rigid + {c['internal_modes']} internal); first non-zero {first:.3g} N/m",
        {k: c[k] for k in ("zero_modes", "rigid_modes", "internal_modes", "first_nonzero_eigenvalue")},
    )


@_guard(("analysis",))
def _ring_locked(r: Mapping[str, dict[str, Any]]) -> Outcome:
    c = r["analysis"]["ring"]
    ok = c["rigidity_nullity"] == 6
    return Outcome(
        REPRODUCED if ok else NOT_REPRODUCED,
        f"rigidity nullity {c['rigidity_nullity']} (rigid motions only); softest elastic mode of K {c['first_nonzero_eigenvalue']:.3g} N/m",
        {k: c[k] for k in ("rigidity_nullity", "internal_dof", "first_nonzero_eigenvalue")},
    )


@_guard(("analysis",))
def _two_dof(r: Mapping[str, dict[str, Any]]) -> Outcome:
    c = r["analysis"]["two_chain"]
    internal = c["internal_dof"]
    verdict = REPRODUCED if internal == 2 else (DIFFERS if internal > 2 else NOT_REPRODUCED)
    return Outcome(
        verdict,
        f"internal DoF {internal}: the two chains' four-bars, two end hinges and two junction modes the paper does not mention",
        {"internal_dof": internal, "rigidity_nullity": c["rigidity_nullity"]},
        note="the two independent four-bar DoF are there (one per chain, docs/analysis.md); the truss has more zero modes than two",
    )


@_guard(("analysis",))
def _helix(r: Mapping[str, dict[str, Any]]) -> Outcome:
    h = r["analysis"]["helix"]
    ok = abs(h["modules_per_turn"] - 14.0) <= 0.5
    return Outcome(
        REPRODUCED if ok else DIFFERS,
        f"{h['modules_per_turn']:.2f} modules per turn ({h['twist_per_module_deg']:.2f}° per module, rise {1e3 * h['rise_per_module_m']:.1f} mm)",
        h,
    )


# ---------------------------------------------------------------------------------------------
# gripper


def _arc_line(m: Mapping[str, Any], key: str, pivot: str) -> str:
    return f"{key}: r = {1e3 * m[f'{key}_arc_radius_m']:.1f} mm, spread {1e3 * m[f'{key}_arc_spread_m']:.2f} mm, centre {1e3 * m[f'{key}_centre_to_{pivot}_m']:.1f} mm from {pivot}"


@_guard(("gripper",))
def _gripper_be(r: Mapping[str, dict[str, Any]]) -> Outcome:
    m = r["gripper"]["metrics"]
    ok = all(m[f"{k}_arc_spread_m"] < 1e-3 and m[f"{k}_centre_to_{p}_m"] < 0.3 * m[f"{k}_arc_radius_m"] for k, p in (("B", "C"), ("E", "D")))
    numbers = {k: m[k] for k in m if k[:2] in ("B_", "E_")}
    return Outcome(REPRODUCED if ok else NOT_REPRODUCED, f"{_arc_line(m, 'B', 'C')}; {_arc_line(m, 'E', 'D')}", numbers)


@_guard(("gripper",))
def _gripper_af_lines(r: Mapping[str, dict[str, Any]]) -> Outcome:
    a, f = r["gripper"]["arcs"]["A"], r["gripper"]["arcs"]["F"]
    straight = all(p["straightness"] < 0.05 for p in (a, f))
    lines = all(p["angle_deg"] < 15.0 for p in (a, f))
    verdict = REPRODUCED if straight and lines else (DIFFERS if straight else NOT_REPRODUCED)
    ours = (
        f"k_torsion = 0: A {100 * a['straightness']:.1f} % off a line over {1e3 * a['extent_m']:.1f} mm (an arc of {a['angle_deg']:.0f}°, r = {1e3 * a['radius_m']:.0f} mm); "
        f"F {100 * f['straightness']:.1f} % over {1e3 * f['extent_m']:.1f} mm ({f['angle_deg']:.0f}°, r = {1e3 * f['radius_m']:.0f} mm)"
    )
    note = "" if verdict == REPRODUCED else "A and F stay within 5 % of a line but their short paths are tight arcs: the end modules turn with the hinge axis their two joints form"
    return Outcome(verdict, ours, {"A": a, "F": f}, note)


@_guard(("gripper-torsion-sweep",))
def _gripper_af_arcs(r: Mapping[str, dict[str, Any]]) -> Outcome:
    rows = r["gripper-torsion-sweep"]["rows"]

    def large_arc(p: Mapping[str, float]) -> bool:
        return p["radius_m"] >= 0.05 and p["angle_deg"] >= 15.0 and p["spread_m"] < 1e-3

    hits = [row["k_torsion"] for row in rows if row["k_torsion"] > 0 and large_arc(row["A"]) and large_arc(row["F"])]
    def describe(row: Mapping[str, Any]) -> str:
        a, f = row["A"], row["F"]
        return (f"A r={1e3 * a['radius_m']:.0f} mm, {a['angle_deg']:.0f}° over {1e3 * a['extent_m']:.0f} mm; "
                f"F r={1e3 * f['radius_m']:.0f} mm, {f['angle_deg']:.0f}° over {1e3 * f['extent_m']:.0f} mm")

    zero = next((row for row in rows if row["k_torsion"] == 0.0), None)
    base = f" (k=0: {describe(zero)})" if zero is not None else ""
    if hits:
        first = next(row for row in rows if row["k_torsion"] == min(hits))
        ours = f"large arcs from k_torsion = {min(hits):g} N·m/rad: {describe(first)}{base}"
    else:
        values = ", ".join(f"{row['k_torsion']:g}" for row in rows)
        ours = f"no k_torsion of the sweep ({values}) gives large arcs{base}"
    return Outcome(REPRODUCED if hits else NOT_REPRODUCED, ours, {"rows": rows, "large_arc_k": hits})


def _run_time(run: dict[str, Any], paper_steps: int, paper_s: float, note: str) -> Outcome:
    """A run's wall time scaled to the paper's step count, against the paper's MATLAB seconds."""
    per_step = run["wall_time_s"] / max(run["steps"], 1)
    total = per_step * paper_steps
    ours = f"{total:.1f} s for {paper_steps} steps" + ("" if run["steps"] == paper_steps else f" (from {run['steps']} steps: {1e3 * per_step:.1f} ms/step)")
    ours += f"; Newton {run['newton']['iterations_mean']:.1f} iterations/step"
    if run["newton"].get("chord_moves_mean"):
        ours += f" after {run['newton']['chord_moves_mean']:.1f} chord moves"
    return Outcome(REPRODUCED if total <= paper_s else DIFFERS, ours, {"seconds_for_paper_steps": total, "ms_per_step": 1e3 * per_step, "newton": run["newton"]}, note=note)


@_guard(("gripper",))
def _gripper_time(r: Mapping[str, dict[str, Any]]) -> Outcome:
    return _run_time(r["gripper"], PAPER_GRIPPER_STEPS, PAPER_GRIPPER_S,
                     "a converged Newton step per time step instead of the paper's one forward-Euler step; this machine is shared (load in results.json)")


# ---------------------------------------------------------------------------------------------
# 2-DoF truss


def _two_chain_phase(phase: str, actuated: str, other: str, paper_act: float, paper_other: float) -> Judge:
    @_guard(("two-chain",))
    def judge(r: Mapping[str, dict[str, Any]]) -> Outcome:
        m = r["two-chain"]["metrics"]
        act = m[f"{actuated}_contraction_pct"][phase]
        oth = m[f"{other}_contraction_pct"][phase]
        decoupled = act > 0 and abs(oth) <= act / 3.0
        close = abs(act - paper_act) <= 10.0 and abs(oth - paper_other) <= 10.0
        verdict = REPRODUCED if decoupled and close else (DIFFERS if decoupled else NOT_REPRODUCED)
        ours = f"{actuated} chain {-act:+.1f} %, {other} chain {-oth:+.1f} % (length change)"
        note = {REPRODUCED: "", DIFFERS: "decoupled, but the contractions differ from the hardware's by more than 10 points",
                NOT_REPRODUCED: f"not decoupled: the {other} chain follows (its zero-stiffness four-bar mode moves at equilibrium)"}[verdict]
        return Outcome(verdict, ours, {f"{actuated}_contraction_pct": act, f"{other}_contraction_pct": oth}, note)

    return judge


@_guard(("two-chain-shapes",))
def _two_chain_shapes(r: Mapping[str, dict[str, Any]]) -> Outcome:
    s = r["two-chain-shapes"]["shapes"]
    got = {name: s[name]["curve"] for name in ("half-actuated", "C-curve", "S-curve")}
    ok = got["half-actuated"] in ("one-bent", "C-curve", "S-curve") and got["C-curve"] == "C-curve" and got["S-curve"] == "S-curve"
    ours = "; ".join(f"{n}: {s[n]['curve']} (bends L {s[n]['left_bend_deg']:+.0f}°, R {s[n]['right_bend_deg']:+.0f}°)" for n in got)
    return Outcome(REPRODUCED if ok else NOT_REPRODUCED, ours, {n: dict(s[n]) for n in got})


# ---------------------------------------------------------------------------------------------
# ring


def _ring_rates(g: Mapping[str, Any]) -> tuple[list[float], float, str]:
    """(twist per complete cycle, deg; twist per cycle from the run's rate, deg; how)."""
    m = g["metrics"]
    per = list(m.get("mean_twist_per_cycle_deg", []))
    if per:
        return per, float(np.mean(per)), f"{len(per)} complete cycles"
    rate = m["module_twist_total_deg"]
    mean_total = float(np.mean([rate["min"], rate["max"]]))
    steps = max(int(g["steps"]), 1)
    return [], mean_total * RING_CYCLE_STEPS / steps, f"projected from {steps} of {RING_CYCLE_STEPS} steps of a cycle"


def _ring_everts(name: str, label: str) -> Judge:
    @_guard((name,))
    def judge(r: Mapping[str, dict[str, Any]]) -> Outcome:
        g = r[name]
        m = g["metrics"]
        per, rate, how = _ring_rates(g)
        values = per if per else [rate]
        ok = all(abs(abs(v) - 360.0) <= 18.0 for v in values) and g["completed"]
        tracked = ", ".join(f"{v:.1f}" for v in m.get("twist_per_cycle_deg", [])) or "-"
        ours = f"{label}: mean module turn per cycle {', '.join(f'{v:.1f}' for v in values)}° ({how}); tracked edge per cycle {tracked}°"
        note = "" if ok else "the ring does not evert: at 1 g it sags onto the ground and the gait stalls (docs/ring-weight.md)"
        return Outcome(REPRODUCED if ok else NOT_REPRODUCED, ours, {"per_cycle_deg": per, "rate_per_cycle_deg": rate, "tracked_per_cycle_deg": m.get("twist_per_cycle_deg", []), "completed": g["completed"]}, note)

    return judge


@_guard(("ring-mm",))
def _ring_drift(r: Mapping[str, dict[str, Any]]) -> Outcome:
    g = r["ring-mm"]
    m = g["metrics"]
    cycles = max(g["steps"] / RING_CYCLE_STEPS, 1e-9)
    drift = m["centroid_drift_m"]
    rot = m["net_rotation_deg"]
    ok = drift <= 0.0575 and abs(rot) / cycles <= 10.0
    ours = f"centroid drift {1e3 * drift:.1f} mm, net rotation {rot:.1f}° over {cycles:.2g} cycles ({rot / cycles:.1f}° per cycle)"
    return Outcome(REPRODUCED if ok else DIFFERS, ours, {"centroid_drift_m": drift, "net_rotation_deg": rot, "cycles": cycles},
                   note="" if ok else "the ring creeps: more than a module side of drift or 10° of rotation per cycle")


@_guard(("ring-mm",))
def _ring_time(r: Mapping[str, dict[str, Any]]) -> Outcome:
    return _run_time(r["ring-mm"], PAPER_RING_STEPS, PAPER_RING_S, "everything on (gravity, ground, friction, self-collision); this machine is shared (load in results.json)")


CLAIMS: tuple[Claim, ...] = (
    Claim("chain-dof", "A chain has 3 internal DoF, whatever its length", "II-B", "Fig. 2",
          "3 DoF regardless of the number of modules (2 end rotations + 1 four-bar)",
          "rigidity nullity − 6 = 3 for every chain length tried", ("analysis",), _chain_dof, ("chain_modes.png",)),
    Claim("chain-zero-modes", "K of a chain has nine zero eigenvalues", "III-A", "Fig. 2",
          "9 zero eigenvectors: 3 translations, 3 rotations, the two end hinges, the four-bar",
          "K (14 modules) has exactly 9 eigenvalues below its zero tolerance, 6 of them rigid motions", ("analysis",), _chain_zero_modes, ("chain_modes.png",)),
    Claim("ring-locked", "The ring is rigidly locked", "II-B", "Fig. 3",
          "the 3 extra connections fully constrain the ring", "rigidity nullity of the 31-module ring = 6", ("analysis",), _ring_locked, ("ring_modes.png",)),
    Claim("two-dof-truss", "The 2-DoF truss: two decoupled chains", "V-B", "Fig. 7",
          "2 DoF (one per chain)", "reproduced if the internal DoF are exactly 2; differs if there are more (the two four-bars plus others)",
          ("analysis",), _two_dof),
    Claim("helix-turn", "The chain is a helix of one turn per 14 modules", "II-A", "Fig. 1",
          "one full rotation every ~14 modules", "modules per turn of the assembled chain within 14 ± 0.5", ("analysis",), _helix),
    Claim("gripper-be-arcs", "Gripper: B and E move on arcs about C and D", "V-A", "Fig. 6",
          "B, E follow arcs centred about C, D (hardware and simulation)",
          "closing stroke, C-D held: circle fits of B and E with RMS spread < 1 mm and centres within 0.3 r of C and D",
          ("gripper",), _gripper_be, ("gripper_paths.png", "gripper.gif", "gripper.mp4")),
    Claim("gripper-af-lines", "Gripper (simulation): A and F move on near-straight lines", "V-A", "Fig. 6",
          "in simulation the free end modules keep their orientation: A, F follow lines",
          "k_torsion = 0, closing stroke: A and F within 5 % (RMS) of a line over their extent, and swept < 15° about their fitted centre",
          ("gripper",), _gripper_af_lines, ("gripper_paths.png",)),
    Claim("gripper-af-arcs-torsion", "Gripper (hardware): A and F follow large arcs — with torsional joint stiffness", "V-A", "Fig. 6",
          "on the hardware A, F follow large arcs; a torsional stiffness at the connections should predict it",
          "some k_torsion > 0 of the sweep gives A and F arcs of radius ≥ 50 mm, swept ≥ 15°, RMS spread < 1 mm",
          ("gripper-torsion-sweep",), _gripper_af_arcs, ("gripper_torsion_sweep.png", "gripper_paths_torsion.png")),
    Claim("gripper-time", "Gripper run time", "V-A", "-", f"{PAPER_GRIPPER_STEPS} steps in {PAPER_GRIPPER_S:g} s (MATLAB, i7-6700)",
          "reproduced if ours is no slower; differs otherwise (the number is shown)", ("gripper",), _gripper_time),
    Claim("two-chain-right", "2-DoF truss: the right tendon contracts the right chain only", "V-B", "Fig. 7",
          "right −34.6 %, left −4.6 %",
          "decoupled: |other| ≤ actuated / 3; and both within 10 points of the hardware", ("two-chain",),
          _two_chain_phase("right", "right", "left", 34.6, 4.6), ("two_chain_lengths.png",)),
    Claim("two-chain-left", "2-DoF truss: then the left tendon contracts the left chain only", "V-B", "Fig. 7",
          "left −14.5 %, right +1.8 %",
          "decoupled: |other| ≤ actuated / 3; and both within 10 points of the hardware", ("two-chain",),
          _two_chain_phase("left", "left", "right", 14.5, -1.8), ("two_chain_lengths.png",)),
    Claim("two-chain-shapes", "2-DoF truss: half-actuated, S-curve and C-curve shapes", "V-B", "Fig. 7",
          "three configurations: half-actuated, S-curve (chains bend opposite ways), C-curve (same way)",
          "from the settled truss: one tendon bends the truss; the decoupled left tendon then gives a C-curve, the S-curve layout an S-curve (bends > 5°)",
          ("two-chain-shapes",), _two_chain_shapes, ("two_chain_shapes.png",)),
    Claim("ring-everts", "The ring turns inside out, 360° per cycle (paper's gravity in mm units)", "V-C", "Fig. 8-9",
          "the tracked edge turns a full 360° per cycle, consistently over 5 cycles (1200 steps)",
          "ring-mm-gravity: every complete cycle's mean module turn within 360 ± 18° (5 %); a partial run is projected from its rate",
          ("ring-mm",), _ring_everts("ring-mm", "ring-mm-gravity"), ("ring_mm_twist.png", "ring_mm_cycle.png", "ring_mm_cycles.png", "ring_mm_cycle.gif", "ring_mm_cycle.mp4")),
    Claim("ring-no-drift", "The ring stays in place while it everts", "V-C", "Fig. 8",
          "no translation or net rotation of the centroid on the ground",
          "ring-mm-gravity: centroid drift ≤ one module side (57.5 mm) and net rotation ≤ 10° per cycle", ("ring-mm",), _ring_drift),
    Claim("ring-everts-1g", "The ring everts at real gravity (the hardware does)", "V-C", "Fig. 8",
          "the hardware replicates the twisting motion (at real gravity)",
          "config ring (9.81 m/s², the hardware's band preload, servo torque limit and masses): mean module turn within 360 ± 18° per cycle", ("ring-1g",), _ring_everts("ring-1g", "ring (1 g, hardware model)"), ("ring_1g_twist.png", "ring_1g_cycle.png")),
    Claim("ring-time", "Ring run time", "V-C", "-", f"{PAPER_RING_STEPS} steps in {PAPER_RING_S:g} s (MATLAB, i7-6700)",
          "reproduced if ours is no slower; differs otherwise (the number is shown)", ("ring-mm",), _ring_time),
)


def claim_ids() -> list[str]:
    return [c.id for c in CLAIMS]
