#!/usr/bin/env python3
"""Search a buildable tendon layout for the 31-module ring gait with the full simulator.

The paper (Section V-C) does not give the ring's tendon attachment points; a layout taken
earlier on a differently relaxed ring does not transfer
(docs/ring-gait.md). This tool finds one for *our* ring, scoring every candidate with the
simulator itself (gravity, ground, friction and self-collision on, unless --bare):

1. Candidates: every pair of distinct joints (a joint = the two coincident corners of a
   connection) with a start distance in [--min-length, --max-length].
2. Greedy, phase by phase (5 phases x 48 steps): from the state at the start of the phase (the
   previous pair released), every single candidate is contracted to --ratio of its current
   length for one phase; its score is the change of the mean edge angle of all modules
   (scenarios.all_edge_angle_series) in the chosen sense, minus a penalty for joint gaps above
   --gap-limit; runs that diverge are discarded.  The best --top singles are combined in pairs
   and every pair simulated; the best pair that keeps the layout buildable (one motor module
   per tendon: a tendon's spool end sits on one of the two modules sharing its joint, and the
   ten spool modules must be distinct, checked by bipartite matching) is kept, and the ring is
   advanced through the phase with it.  The sense of rotation is fixed by phase 1's best single.
3. Contracted lengths: the length each tendon reached at the end of its phase minus --extra;
   released lengths: the largest distance the tendon reaches over the verification run plus
   a margin (they must never pull while released).
4. Verification: the full gait for --cycles cycles with everything on; twist per cycle of the
   tracked edge and of the module mean, centroid drift, net rotation.

Writes the layout as YAML (``--out``, default stdout) plus a JSON report (``--report``).
Two worker processes (--workers) evaluate candidates in parallel.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections.abc import Sequence
from itertools import combinations
from multiprocessing import Pool
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from trussbot_core import scenarios
from trussbot_core.config import Scenario, load_scenario
from trussbot_core.gait import GaitPattern
from trussbot_core.integrator import SimulationDiverged, Simulator
from trussbot_core.params import ModelParams, setting_argument
from trussbot_core.topology import Tendon

Joint = tuple[tuple[int, int], tuple[int, int]]  # the two (module, corner) copies

_BASE: Scenario | None = None
_ARGS: dict[str, Any] = {}


def joints_of(scenario: Scenario) -> list[Joint]:
    """Every joint of the truss as its two (module, corner) copies."""
    return [((int(i), int(a)), (int(j), int(b))) for i, a, j, b in scenario.truss.connections]


def joint_position(q: np.ndarray, joint: Joint) -> np.ndarray:
    (i, a), (j, b) = joint
    return np.asarray(0.5 * (q[4 * i + a] + q[4 * j + b]))


def buildable(tendons: list[tuple[Joint, Joint]]) -> list[tuple[int, int]] | None:
    """Assign each tendon a spool (module, corner) on one of the modules at either of its two
    joints, all spool modules distinct (augmenting-path matching). None if impossible."""
    options: list[list[tuple[int, int]]] = [[c for joint in t for c in joint] for t in tendons]
    owner: dict[int, int] = {}

    def augment(k: int, seen: set[int]) -> bool:
        for module, _ in options[k]:
            if module in seen:
                continue
            seen.add(module)
            if module not in owner or augment(owner[module], seen):
                owner[module] = k
                return True
        return False

    for k in range(len(tendons)):
        if not augment(k, set()):
            return None
    spool: list[tuple[int, int] | None] = [None] * len(tendons)
    for module, k in owner.items():
        spool[k] = next(c for c in options[k] if c[0] == module)
    return [s for s in spool if s is not None]


def endpoints(tendon: tuple[Joint, Joint], spool: tuple[int, int]) -> tuple[tuple[int, int], tuple[int, int]]:
    """(spool corner, far corner) of a tendon between two joints: the far end is attached to the
    copy of the other joint on a different module than the spool."""
    j1, j2 = tendon
    _near, far = (j1, j2) if spool in j1 else (j2, j1)
    other = far[0] if far[0][0] != spool[0] else far[1]
    return spool, other


def _scenario_with(tendons: list[tuple[tuple[int, int], tuple[int, int]]], base: Scenario, bare: bool) -> Scenario:
    ts = tuple(Tendon(f"t{k}", a, b, 1.0, 0.0, 1.0) for k, (a, b) in enumerate(tendons))
    params = base.params
    if bare:
        params = params.with_overrides(gravity=0.0, ground=False, self_collision=False, friction=False)
    return dataclasses.replace(base, truss=base.truss.with_tendons(ts), gait=None, params=params)


def simulate_phase(base: Scenario, state: np.ndarray, tendons: list[tuple[tuple[int, int], tuple[int, int]]], targets: list[float], steps: int, bare: bool) -> dict[str, Any]:
    """Run one phase from ``state`` with ``tendons`` (corner pairs) commanded to ``targets``."""
    sim = Simulator(_scenario_with(tendons, base, bare))
    sim.q = state.copy()
    sim.set_tendon_lengths({f"t{k}": t for k, t in enumerate(targets)})
    qs = [sim.q.copy()]
    gap = 0.0
    try:
        for _ in range(steps):
            info = sim.step()
            gap = max(gap, info.max_joint_gap)
            qs.append(sim.q.copy())
    except SimulationDiverged as exc:
        return {"ok": False, "reason": str(exc)}
    ang = scenarios.all_edge_angle_series(np.asarray(qs))
    twist = float(np.mean(ang[-1] - ang[0]))
    cent = np.asarray(qs)[:, :, :2].mean(axis=1)
    return {"ok": True, "twist": twist, "gap": gap, "q": sim.q, "lengths": sim.tendon_lengths().tolist(), "drift": float(np.linalg.norm(cent[-1] - cent[0]))}


def _init(base: Scenario, args: dict[str, Any]) -> None:
    global _BASE, _ARGS
    _BASE, _ARGS = base, args


def _score_single(job: tuple[int, Joint, Joint, np.ndarray]) -> tuple[int, float, float, float]:
    k, j1, j2, state = job
    assert _BASE is not None
    a, b = j1[0], j2[0] if j2[0][0] != j1[0][0] else j2[1]
    length = float(np.linalg.norm(state[4 * a[0] + a[1]] - state[4 * b[0] + b[1]]))
    res = simulate_phase(_BASE, state, [(a, b)], [_ARGS["ratio"] * length], _ARGS["steps"], _ARGS["bare"])
    if not res["ok"]:
        return k, float("nan"), float("nan"), float("nan")
    return k, res["twist"], res["gap"], res["drift"]


def _score_pair(job: tuple[tuple[int, int], list[tuple[tuple[int, int], tuple[int, int]]], np.ndarray]) -> tuple[tuple[int, int], dict[str, Any]]:
    key, tendons, state = job
    assert _BASE is not None
    lengths = [float(np.linalg.norm(state[4 * a[0] + a[1]] - state[4 * b[0] + b[1]])) for a, b in tendons]
    res = simulate_phase(_BASE, state, tendons, [_ARGS["ratio"] * L for L in lengths], _ARGS["steps"], _ARGS["bare"])
    res.pop("q", None)
    return key, res


def penalised(twist: float, gap: float, sense: float, gap_limit: float) -> float:
    if not np.isfinite(twist):
        return -np.inf
    return sense * twist - 10.0 * max(gap - gap_limit, 0.0) / gap_limit


def search(base: Scenario, args: argparse.Namespace, log: Any) -> dict[str, Any]:
    joints = joints_of(base)
    q = base.q0.copy()
    pos = np.array([joint_position(q, j) for j in joints])
    cands = [(x, y) for x, y in combinations(range(len(joints)), 2) if args.min_length <= np.linalg.norm(pos[x] - pos[y]) <= args.max_length]
    log(f"{len(joints)} joints, {len(cands)} candidate joint pairs in [{args.min_length}, {args.max_length}] m")
    cfg = {"ratio": args.ratio, "steps": args.steps_per_phase, "bare": args.bare}
    chosen: list[tuple[Joint, Joint]] = []
    phases: list[dict[str, Any]] = []
    sense = 0.0
    state = base.q0.copy()
    with Pool(args.workers, initializer=_init, initargs=(base, cfg)) as pool:
        _init(base, cfg)
        for phase in range(args.phases):
            t0 = time.time()
            jobs = [(k, joints[x], joints[y], state) for k, (x, y) in enumerate(cands)]
            singles = pool.map(_score_single, jobs, chunksize=16)
            tw = np.array([s[1] for s in singles])
            gp = np.array([s[2] for s in singles])
            if sense == 0.0:
                finite = np.isfinite(tw)
                best = np.nanargmax(np.where(finite, np.abs(tw) - 10 * np.maximum(gp - args.gap_limit, 0) / args.gap_limit, -np.inf))
                sense = float(np.sign(tw[best])) or -1.0
                log(f"sense of rotation: {'+' if sense > 0 else '-'} (phase-1 best single {np.degrees(tw[best]):.1f} deg)")
            score = np.array([penalised(t, g, sense, args.gap_limit) for t, g in zip(tw, gp, strict=False)])
            order = [int(k) for k in np.argsort(-score) if np.isfinite(score[k])][: args.top]
            log(f"phase {phase + 1}: singles scored in {time.time() - t0:.0f} s; best {[round(float(np.degrees(sense * tw[k])), 1) for k in order[:6]]} deg")
            pair_jobs = []
            for u, v in combinations(order, 2):
                tset = [(joints[cands[u][0]], joints[cands[u][1]]), (joints[cands[v][0]], joints[cands[v][1]])]
                spools = buildable(chosen + tset)
                if spools is None:
                    continue
                corners = [endpoints(t, s) for t, s in zip(tset, spools[-2:], strict=False)]
                pair_jobs.append(((u, v), corners, state))
            pair_res = pool.map(_score_pair, pair_jobs, chunksize=4)
            ranked = sorted(((penalised(r["twist"], r["gap"], sense, args.gap_limit) if r["ok"] else -np.inf, key) for key, r in pair_res), reverse=True)
            if not ranked or not np.isfinite(ranked[0][0]):
                raise RuntimeError(f"phase {phase + 1}: no buildable pair works")
            u, v = ranked[0][1]
            tset = [(joints[cands[u][0]], joints[cands[u][1]]), (joints[cands[v][0]], joints[cands[v][1]])]
            chosen += tset
            spools = buildable(chosen)
            assert spools is not None
            corners = [endpoints(t, s) for t, s in zip(tset, spools[-2:], strict=False)]
            lengths = [float(np.linalg.norm(state[4 * a[0] + a[1]] - state[4 * b[0] + b[1]])) for a, b in corners]
            res = simulate_phase(base, state, corners, [args.ratio * L for L in lengths], args.steps_per_phase, args.bare)
            state = res["q"]
            phases.append({"tendons": corners, "start_lengths": lengths, "end_lengths": res["lengths"], "twist_deg": float(np.degrees(res["twist"])), "gap": res["gap"], "seconds": time.time() - t0})
            log(f"phase {phase + 1}: pair {corners} twist {np.degrees(res['twist']):.1f} deg, lengths {np.round(lengths, 4)} -> {np.round(res['lengths'], 4)}, gap {1e3 * res['gap']:.1f} mm ({time.time() - t0:.0f} s)")
    spools = buildable(chosen)
    assert spools is not None
    for k, ph in enumerate(phases):  # final spool assignment (matching may have re-routed)
        ph["tendons"] = [endpoints(t, s) for t, s in zip(chosen[2 * k : 2 * k + 2], spools[2 * k : 2 * k + 2], strict=False)]
    return {"phases": phases, "sense": sense, "spools": spools}


def layout_scenario(base: Scenario, phases: list[dict[str, Any]], extra: float, released: dict[str, float] | None, steps_per_phase: int) -> Scenario:
    tendons = []
    contracted: dict[str, float] = {}
    for k, ph in enumerate(phases):
        for m, ((a, b), end) in enumerate(zip(ph["tendons"], ph["end_lengths"], strict=False)):
            name = f"pair{k + 1}_{'ab'[m]}"
            tendons.append(Tendon(name, _corner(a), _corner(b), 0.3, 0.005, 0.3))
            contracted[name] = max(end - extra, 0.006)
    names = [t.name for t in tendons]
    rel = released or {n: 0.3 for n in names}
    gait = GaitPattern(phases=tuple((f"pair{k + 1}_a", f"pair{k + 1}_b") for k in range(len(phases))), contracted=contracted, released=rel, steps_per_phase=steps_per_phase)
    return dataclasses.replace(base, truss=base.truss.with_tendons(tuple(tendons)), gait=gait)


def to_yaml(sc: Scenario, comment: str) -> str:
    assert sc.gait is not None
    lines = [f"# {line}" if line else "#" for line in comment.splitlines()]
    lines += ["name: ring31", "description: 31-module prestressed ring with five tendon pairs (layout from tools/ring_layout_search.py)", "experiment: ring", "truss:", "  builder: ring", "  modules: 31", f"  side: {sc.truss.side}", "mass:", "  module: 0.025"]
    defaults = ModelParams().as_dict()
    changed = {k: v for k, v in sc.params.as_dict().items() if v != defaults[k]}
    if changed:
        lines.append("params: {" + ", ".join(f"{k}: {str(v).lower() if isinstance(v, bool) else v}" for k, v in changed.items()) + "}")
    lines.append("tendons:")
    for t in sc.truss.tendons:
        lines.append(f"  - {{name: {t.name}, a: [{t.a[0]}, {t.a[1]}], b: [{t.b[0]}, {t.b[1]}], min_length: {t.min_length}, max_length: {t.max_length}}}")
    g = sc.gait
    lines += ["gait:", f"  steps_per_phase: {g.steps_per_phase}", "  phases:"]
    lines += [f"    - [{', '.join(p)}]" for p in g.phases]
    lines.append("  contracted: {" + ", ".join(f"{n}: {v:.4f}" for n, v in g.contracted.items()) + "}")
    lines.append("  released: {" + ", ".join(f"{n}: {v:.4f}" for n, v in g.released.items()) + "}")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------
# stage 2: refine the layout for a periodic gait (steady-state twist per cycle)


@dataclasses.dataclass
class Layout:
    """Ten tendons as (spool corner, far corner) with their contracted lengths (m)."""

    tendons: list[tuple[tuple[int, int], tuple[int, int]]]
    contracted: list[float]

    def key(self) -> tuple[Any, ...]:
        return tuple((tuple(a), tuple(b), round(c, 4)) for (a, b), c in zip(self.tendons, self.contracted, strict=False))


def layout_to_scenario(base: Scenario, lay: Layout, steps_per_phase: int, released: list[float] | None = None) -> Scenario:
    tendons = []
    contracted: dict[str, float] = {}
    rel: dict[str, float] = {}
    for k, ((a, b), c) in enumerate(zip(lay.tendons, lay.contracted, strict=False)):
        name = f"pair{k // 2 + 1}_{'ab'[k % 2]}"
        tendons.append(Tendon(name, _corner(a), _corner(b), 0.3, 0.005, 0.3))
        contracted[name] = float(c)
        rel[name] = float(released[k]) if released is not None else 0.3
    n_phases = len(lay.tendons) // 2
    gait = GaitPattern(phases=tuple((f"pair{k + 1}_a", f"pair{k + 1}_b") for k in range(n_phases)), contracted=contracted, released=rel, steps_per_phase=steps_per_phase)
    return dataclasses.replace(base, truss=base.truss.with_tendons(tuple(tendons)), gait=gait)


def evaluate(job: tuple[Scenario, Layout, int, int, float]) -> dict[str, Any]:
    """Run ``cycles`` cycles; score = sense x mean module twist per cycle over cycles 2.. (the
    steady state), minus penalties for joint gaps above the limit and centroid drift."""
    base, lay, steps_per_phase, cycles, sense = job
    sc = layout_to_scenario(base, lay, steps_per_phase)
    sim = Simulator(sc)
    gait = sc.gait
    assert gait is not None
    per_cycle = steps_per_phase * len(gait.phases)
    qs = [sim.q.copy()]
    starts: list[np.ndarray] = []
    gap = 0.0
    lengths_max = np.zeros(len(lay.tendons))
    try:
        for step in range(cycles * per_cycle):
            if step % steps_per_phase == 0:
                sim.set_tendon_lengths(gait.targets(step // steps_per_phase))
                if step >= (cycles - 1) * per_cycle:
                    starts.append(sim.q.copy())
            info = sim.step()
            gap = max(gap, info.max_joint_gap)
            lengths_max = np.maximum(lengths_max, sim.tendon_lengths())
            qs.append(sim.q.copy())
    except SimulationDiverged as exc:
        return {"ok": False, "score": -np.inf, "reason": str(exc)}
    arr = np.asarray(qs)
    mean_ang = scenarios.all_edge_angle_series(arr).mean(axis=1)
    tracked = scenarios.edge_angle_series(arr, 0, (0, 1))
    per = scenarios.per_cycle(mean_ang, per_cycle)
    steady = float(np.mean(per[1:])) if len(per) > 1 else float(per[0])
    cent = arr[:, :, :2].mean(axis=1)
    drift = float(np.linalg.norm(cent[-1] - cent[per_cycle]))
    gap_limit = 0.015
    score = float(np.degrees(sense * steady)) - 200.0 * max(gap - gap_limit, 0.0) / gap_limit - 100.0 * drift
    return {
        "ok": True,
        "score": score,
        "per_cycle_deg": [float(np.degrees(x)) for x in per],
        "tracked_per_cycle_deg": [float(np.degrees(x)) for x in scenarios.per_cycle(tracked, per_cycle)],
        "gap": gap,
        "drift": drift,
        "starts": starts,
        "lengths_max": lengths_max.tolist(),
    }


def refine(base: Scenario, start: Layout, joints: list[Joint], cands: list[tuple[int, int]], sense: float, args: argparse.Namespace, log: Any) -> tuple[Layout, dict[str, Any]]:
    """Hill-climb on the steady-state score: each round evaluates ``workers`` proposals in
    parallel (rescale one contracted length, or move one tendon to another buildable joint
    pair contracted to a fraction of its phase-start distance) and keeps the best if better."""
    rng = np.random.default_rng(args.seed)
    cur = start
    cur_res = evaluate((base, cur, args.steps_per_phase, args.refine_cycles, sense))
    log(f"refine: start score {cur_res['score']:.1f}, per cycle {np.round(cur_res.get('per_cycle_deg', []), 1)}")
    t_end = time.time() + args.refine_seconds
    rounds = 0
    with Pool(args.workers) as pool:
        while time.time() < t_end:
            rounds += 1
            props = []
            for _ in range(args.workers * 2):
                lay = Layout(list(cur.tendons), list(cur.contracted))
                k = int(rng.integers(len(lay.tendons)))
                if rng.random() < 0.5 or not cur_res.get("starts"):
                    lay.contracted[k] = float(np.clip(lay.contracted[k] * rng.choice([0.8, 0.9, 1.1, 1.25]), 0.006, 0.25))
                else:
                    phase = k // 2
                    state = cur_res["starts"][phase]
                    for _attempt in range(50):
                        x, y = cands[int(rng.integers(len(cands)))]
                        pairs = [(_corner(a), _corner(b)) for a, b in lay.tendons]
                        trial_joints = [_joint_pair_of(joints, t) for t in pairs]
                        trial_joints[k] = (joints[x], joints[y])
                        spools = buildable(trial_joints)
                        if spools is None:
                            continue
                        new = [endpoints(t, s) for t, s in zip(trial_joints, spools, strict=False)]
                        a, b = new[k]
                        dist = float(np.linalg.norm(state[4 * a[0] + a[1]] - state[4 * b[0] + b[1]]))
                        lay.tendons = new
                        lay.contracted[k] = float(np.clip(rng.choice([0.4, 0.5, 0.6]) * dist, 0.006, 0.25))
                        break
                props.append(lay)
            results = pool.map(evaluate, [(base, p, args.steps_per_phase, args.refine_cycles, sense) for p in props])
            best = int(np.argmax([r["score"] for r in results]))
            if results[best]["score"] > cur_res["score"]:
                cur, cur_res = props[best], results[best]
                log(f"refine round {rounds}: score {cur_res['score']:.1f}, per cycle {np.round(cur_res['per_cycle_deg'], 1)}, gap {1e3 * cur_res['gap']:.1f} mm, drift {1e3 * cur_res['drift']:.1f} mm")
    log(f"refine: {rounds} rounds")
    return cur, cur_res


def retarget(base: Scenario, lay: Layout, ratio: float, iters: int, steps_per_phase: int, cycles: int, sense: float, log: Any) -> tuple[Layout, dict[str, Any]]:
    """Stage 3: make the gait periodic. Lengths found in stage 1 are absolute and belong to the
    states of the first cycle; from the second cycle on the ring is elsewhere and many tendons
    arrive already shorter than their contracted length (slack: they do nothing). Fixed-point
    iteration: run ``cycles`` cycles, set every tendon's contracted length to ``ratio`` x its
    distance at the start of its phase in the last cycle, repeat ``iters`` times."""
    res = evaluate((base, lay, steps_per_phase, cycles, sense))
    for it in range(iters):
        new = []
        for k, (a, b) in enumerate(lay.tendons):
            st = res["starts"][k // 2]
            new.append(float(np.clip(ratio * np.linalg.norm(st[4 * a[0] + a[1]] - st[4 * b[0] + b[1]]), 0.006, 0.25)))
        lay = Layout(lay.tendons, new)
        res = evaluate((base, lay, steps_per_phase, cycles, sense))
        if not res["ok"]:
            raise RuntimeError(f"retarget iteration {it + 1}: {res['reason']}")
        log(f"retarget {it + 1}: mean twist per cycle {np.round(res['per_cycle_deg'], 1)}, tracked {np.round(res['tracked_per_cycle_deg'], 1)}, gap {1e3 * res['gap']:.1f} mm")
    return lay, res


def _corner(corner: Sequence[int]) -> tuple[int, int]:
    """A (module, corner) pair as ints (a layout read back from JSON holds lists)."""
    return int(corner[0]), int(corner[1])


def _joint_pair_of(joints: list[Joint], tendon: tuple[tuple[int, int], tuple[int, int]]) -> tuple[Joint, Joint]:
    a, b = tendon
    ja = next(j for j in joints if a in j)
    jb = next(j for j in joints if b in j)
    return ja, jb


def verify(sc: Scenario, cycles: int) -> dict[str, Any]:
    t0 = time.time()
    res = scenarios.run_ring_gait(sc, cycles=cycles)
    m = dict(res.metrics)
    m.pop("tracked_angle_deg", None)
    m["completed"] = res.completed
    m["reason"] = res.reason
    m["wall_time_s"] = time.time() - t0
    lengths = np.asarray(res.trajectory.tendon_lengths)
    m["max_lengths_reached"] = dict(zip(res.trajectory.tendon_names, lengths.max(axis=0).tolist(), strict=False))
    return m


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default="ring", help="ring scenario (name or YAML) whose truss/params are used")
    p.add_argument("--phases", type=int, default=5)
    p.add_argument("--steps-per-phase", type=int, default=48)
    p.add_argument("--ratio", type=float, default=0.7, help="candidate target = ratio x current length")
    p.add_argument("--extra", type=float, default=0.002, help="contracted = length reached in the search - extra (m)")
    p.add_argument("--min-length", type=float, default=0.04)
    p.add_argument("--max-length", type=float, default=0.20)
    p.add_argument("--gap-limit", type=float, default=0.008, help="joint gap (m) above which a candidate is penalised")
    p.add_argument("--top", type=int, default=14, help="best singles combined into pairs")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--bare", action="store_true", help="search without gravity/ground/friction/collision (verification is always full)")
    p.add_argument("--cycles", type=int, default=5, help="verification cycles")
    p.add_argument("--param", action="append", default=[], type=setting_argument, metavar="NAME=VALUE", help="ModelParams override for search and verification (repeatable)")
    p.add_argument("--refine-seconds", type=float, default=0.0, help="time budget of stage 2 (hill-climbing on the steady-state twist), s")
    p.add_argument("--retarget", type=float, default=0.65, help="stage 3: contracted = this x phase-start distance in the last evaluated cycle")
    p.add_argument("--retarget-iters", type=int, default=8, help="stage 3 fixed-point iterations (0: skip)")
    p.add_argument("--refine-cycles", type=int, default=3, help="cycles per stage-2 evaluation (score: cycles 2..)")
    p.add_argument("--start", help="skip stage 1: refine the layout of this ring YAML")
    p.add_argument("--sense", type=float, default=-1.0, help="sense of rotation with --start (+1 / -1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", help="write the layout YAML here")
    p.add_argument("--report", help="write a JSON report here")
    args = p.parse_args(argv)

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    base = load_scenario(args.config)
    if args.param:
        base = dataclasses.replace(base, params=base.params.with_overrides(**dict(args.param)))
    t0 = time.time()
    if args.start:
        prev = load_scenario(args.start)
        assert prev.gait is not None
        names = [n for p in prev.gait.phases for n in p]
        by = {t.name: t for t in prev.truss.tendons}
        lay = Layout([(by[n].a, by[n].b) for n in names], [prev.gait.contracted[n] for n in names])
        found: dict[str, Any] = {"phases": [], "sense": args.sense, "start": args.start}
        sense = args.sense
    else:
        found = search(base, args, log)
        sense = found["sense"]
        lay = Layout([t for ph in found["phases"] for t in ph["tendons"]], [max(e - args.extra, 0.006) for ph in found["phases"] for e in ph["end_lengths"]])
    if args.refine_seconds > 0:
        joints = joints_of(base)
        pos = np.array([joint_position(base.q0, j) for j in joints])
        cands = [(x, y) for x, y in combinations(range(len(joints)), 2) if args.min_length <= np.linalg.norm(pos[x] - pos[y]) <= args.max_length]
        lay, res = refine(base, lay, joints, cands, sense, args, log)
        found["refined"] = {k: v for k, v in res.items() if k != "starts"}
    if args.retarget_iters > 0:
        lay, res = retarget(base, lay, args.retarget, args.retarget_iters, args.steps_per_phase, args.refine_cycles, sense, log)
        found["retargeted"] = {k: v for k, v in res.items() if k != "starts"}
    sc = layout_to_scenario(base, lay, args.steps_per_phase)
    first = verify(sc, args.cycles)
    released = [float(min(max(v * 1.1 + 0.005, c + 0.01), 0.3)) for v, c in zip(first["max_lengths_reached"].values(), lay.contracted, strict=False)]
    sc = layout_to_scenario(base, lay, args.steps_per_phase, released)
    final = verify(sc, args.cycles)
    log(f"verification: twist per cycle {np.round(final.get('twist_per_cycle_deg', []), 1)} deg, mean {np.round(final.get('mean_twist_per_cycle_deg', []), 1)}, drift {final.get('centroid_drift_m', float('nan')):.4f} m")
    report = {"args": vars(args), "search": {k: v for k, v in found.items()}, "verification": final, "search_seconds": time.time() - t0}
    comment = "\n".join(
        [
            "The paper's 31-module ring (Section V-C, Fig. 4, 8-9): five tendon pairs actuated in sequence,",
            "each pair releasing as the next contracts. Layout found by tools/ring_layout_search.py",
            f"(stage 1 greedy per phase in the full simulator, stage 3 contracted = {args.retarget} x phase-start distance, fixed point); see docs/ring-gait.md.",
            "Each tendon's spool end (a) is on its own module: ten distinct motor modules.",
            f"Verified ({args.cycles} cycles; gravity {sc.params.gravity}, ground {sc.params.ground}, friction {sc.params.friction}, self-collision {sc.params.self_collision}): twist per cycle (deg)",
            "  " + ", ".join(f"{v:.1f}" for v in final.get("twist_per_cycle_deg", [])) + f"; centroid drift {final.get('centroid_drift_m', float('nan')):.4f} m.",
        ]
    )
    text = to_yaml(sc, comment)
    if args.out:
        Path(args.out).write_text(text)
    else:
        print(text)
    if args.report:
        Path(args.report).write_text(json.dumps(report, indent=1, default=lambda o: o.tolist() if isinstance(o, np.ndarray) else str(o)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
