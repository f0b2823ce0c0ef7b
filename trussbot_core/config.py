"""Configurations: named trusses and YAML files, validated, turned into a ``Scenario``.

A YAML configuration (see ``config/*.yaml``)::

    name: gripper
    truss:
      builder: chain          # chain | ring | two-chain
      modules: 8
      side: 0.0575            # m
      remove_connections: []  # [[i, a, j, b], ...] taken out of the builder's pattern
      add_connections: []     # [[i, a, j, b], ...] added to it
      modules_per_turn: 14    # rigid helix member (chains); or psi_odd_deg
    mass:
      module: 0.025           # kg, every module
      overrides: {3: 0.040}   # module index -> kg (motor, battery modules)
    tendons:
      - {name: close, a: [1, 2], b: [6, 1], length: 0.2, min_length: 0.01, max_length: 0.4}
    params: {mu: 0.15}        # ModelParams overrides, SI
    placement: {ground: true} # rest the truss on the ground plane
    gait: {...}               # ring gait (see GaitPattern)
    experiment: gripper       # which metrics scenarios.py computes

Every error raises ``ConfigError`` naming the file, the field and what is allowed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from . import geometry, springs
from .params import BOOL_PARAMS, CHOICE_PARAMS, INT_PARAMS, PARAM_NAMES, PARAM_RANGES, ModelParams
from .topology import HARDWARE_SIDE, Tendon, Truss, chain, ring, two_chain

#: Mass of a passive module, kg: six 1/8" x 1-3/8" spring-steel bars (π·1.5875²·34.925 mm³ ·
#: 7.85 g/cm³ = 2.17 g each, 13.0 g) plus four printed corners (~3 g each): ≈ 25 g.
PASSIVE_MODULE_MASS = 0.025
#: Estimated extra mass of an actuated module (micro servo ≈ 9 g + printed mount ≈ 3 g), kg.
MOTOR_EXTRA_MASS = 0.012
#: Estimated extra mass of the battery module (small LiPo + mount), kg.
BATTERY_EXTRA_MASS = 0.020

#: Densities, kg/m³: the bars' steel and the printed corners' PLA.
STEEL_DENSITY = 7850.0
PLA_DENSITY = 1240.0
#: The TGY-1370A's mass, kg: 3.5 g as its vendor's listing gives it (not in the paper; an
#: unverified datasheet value: docs/ring-weight.md).
TGY_1370A_MASS = 0.0035
#: A printed motor mount with its snap-on cap and spool, kg (estimate, ~2.4 cm³ of PLA).
MOTOR_MOUNT_MASS = 0.003
#: A Teensy 3.2 board and its printed mount, kg (estimate).
TEENSY_EXTRA_MASS = 0.005


def as_built_masses(side: float = HARDWARE_SIDE, bar_length: float = 1.375 * 25.4e-3, bar_radius: float = 0.0625 * 25.4e-3,
                    socket_radius: float = 3.5e-3) -> dict[str, float]:  # fmt: skip
    """Module masses of the hardware estimated from its parts (paper, Section IV), kg.

    Passive: six steel bars (radius ``bar_radius``, length ``bar_length``: 1/8" × 1-3/8") and
    four PLA corners, each three sockets (tubes of outer radius ``socket_radius`` around the
    bar, as long as the corner's share of the edge, (side − bar length)/2) and a solid tip (a
    ball of that radius). Motor: passive + servo + mount; battery: passive +
    ``BATTERY_EXTRA_MASS``; controller: passive + ``TEENSY_EXTRA_MASS``."""
    bars = 6 * math.pi * bar_radius**2 * bar_length * STEEL_DENSITY
    socket = math.pi * (socket_radius**2 - bar_radius**2) * 0.5 * (side - bar_length)
    corner = (3 * socket + 4.0 / 3.0 * math.pi * socket_radius**3) * PLA_DENSITY
    passive = bars + 4 * corner
    return {
        "bars": bars,
        "corner": corner,
        "passive": passive,
        "motor": passive + TGY_1370A_MASS + MOTOR_MOUNT_MASS,
        "battery": passive + BATTERY_EXTRA_MASS,
        "controller": passive + TEENSY_EXTRA_MASS,
    }



def config_dir() -> Path:
    """The shipped ``config/`` folder: the source tree's, else ``<prefix>/share/trussbot_ros/config``
    of an installed package (found through AMENT_PREFIX_PATH or sys.prefix)."""
    import os
    import sys

    candidates = [Path(__file__).resolve().parent.parent / "config"]
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p] + [sys.prefix]
    candidates += [Path(p) / "share" / "trussbot_ros" / "config" for p in prefixes]
    for c in candidates:
        if (c / "gripper.yaml").is_file():
            return c
    return candidates[0]


CONFIG_DIR = config_dir()
NAMED = {
    "gripper": "gripper.yaml",
    "two-chain": "two_chain.yaml",
    "ring": "ring31.yaml",
    "ring31": "ring31.yaml",
    "ring-mm-gravity": "ring31_mm_gravity.yaml",
    "ring-hardware": "ring31_hardware.yaml",
}
BUILDERS = ("chain", "ring", "two-chain")
TOP_LEVEL_KEYS = {"name", "truss", "mass", "tendons", "params", "placement", "gait", "experiment", "description"}


class ConfigError(ValueError):
    """A configuration is invalid: the message names the file, the field and what is allowed."""

    def __init__(self, source: str, field_name: str, message: str) -> None:
        super().__init__(f"{source}: field '{field_name}': {message}")
        self.source = source
        self.field = field_name


@dataclass(frozen=True)
class GaitPattern:
    """Ring gait: phases of tendons contracted together, each releasing as the next contracts.

    ``phases``: tendon names per phase; ``contracted``/``released``: maximum lengths (m) per
    tendon name; ``steps_per_phase``: simulation steps each phase lasts.
    """

    phases: tuple[tuple[str, ...], ...]
    contracted: dict[str, float]
    released: dict[str, float]
    steps_per_phase: int
    ramp_steps: int = 40

    def targets(self, phase: int) -> dict[str, float]:
        """Maximum length (m) of every gait tendon at the end of ``phase`` (wraps around)."""
        active = set(self.phases[phase % len(self.phases)])
        names = sorted({n for p in self.phases for n in p})
        return {n: (self.contracted[n] if n in active else self.released[n]) for n in names}

    def ramped(self, step: int, start: dict[str, float] | None = None) -> dict[str, float]:
        """Commanded lengths (m) during ``step`` (0-based): each phase moves every tendon
        linearly from the previous phase's target to its own over its first ``ramp_steps``
        steps, then holds it (a servo winds and pays out at a finite rate; a step change would
        let one quasi-static step jump to an unrelated equilibrium). Phase 0 starts from
        ``start`` (name → m; default: its own targets, i.e. no ramp)."""
        phase, into = divmod(step, self.steps_per_phase)
        new = self.targets(phase)
        old = self.targets(phase - 1) if phase > 0 else {n: (start or new).get(n, v) for n, v in new.items()}
        f = min((into + 1) / self.ramp_steps, 1.0)
        return {n: old[n] + f * (new[n] - old[n]) for n in new}


@dataclass
class Scenario:
    """Everything one run needs: topology, parameters, initial vertices (4N, 3) m, gait."""

    name: str
    truss: Truss
    params: ModelParams
    q0: np.ndarray
    gait: GaitPattern | None = None
    experiment: str | None = None
    source: str = "<builtin>"
    extra: dict[str, Any] = field(default_factory=dict)


# ---------------------------------------------------------------------------------------------
# geometry of the builders


@dataclass(frozen=True)
class RingStart:
    """A closed start for the ring: a helix (``modules_per_turn``; None = the equal four-bar,
    the most modules per turn a rigid helix has, 22.25) with its axis on a circle
    (``lobes`` = 0) or on a (1, ``lobes``) torus curve of relative ``tube_radius``, its twist
    corrected to ``turns`` full turns."""

    modules_per_turn: float | None
    turns: int
    lobes: int = 0
    tube_radius: float = 0.0

    def __str__(self) -> str:
        helix = "equal four-bar" if self.modules_per_turn is None else f"{self.modules_per_turn:g}/turn"
        axis = f"{self.lobes}-lobed torus curve r={self.tube_radius:g}" if self.lobes else "circle"
        return f"{helix} on a {axis}, {self.turns} turn(s)"


#: Closed starts for the ring, tried in order until one relaxes without overlapping modules.
#: The first is the ring of docs/geometry.md: the equal four-bar helix on a
#: 3-lobed torus curve, twist corrected to 2 turns. For N = 31 it relaxes to spring energy
#: 3.69e-4 (s = 1), mean centroid radius 1.96 s, largest joint gap 0.014 s, no overlap, and its
#: full spring Hessian has a 7th eigenvalue ≈ 0 (next 7.0e-5): an exact mechanism, the eversion
#: (docs/ring-gait.md). The others are the helix bent onto a plain circle (14…22.25 modules per
#: turn, 0…3 corrective turns); for N = 31, (18, 1) relaxes without overlap (energy 4.9e-4, a
#: soft mode but no mechanism). Other sizes take the first start that relaxes without overlap.
RING_STARTS: tuple[RingStart, ...] = (
    RingStart(None, 2, lobes=3, tube_radius=0.15),
    RingStart(18.0, 1),
    RingStart(18.0, 2),
    RingStart(14.0, 2),
    RingStart(18.0, 0),
    RingStart(14.0, 1),
    RingStart(18.0, 3),
    RingStart(None, 1),
    RingStart(None, 2),
)


#: Relaxation tolerance of the ring (largest vertex force / (k_edge·side), side-1 units).
RING_GTOL = 1e-11


class RingAssemblyError(ValueError):
    """No closed start relaxed into a ring without overlapping modules."""


def _relax_ring(n_modules: int, start: RingStart) -> np.ndarray:
    psi = geometry.equal_four_bar_psi() if start.modules_per_turn is None else geometry.psi_odd_for_modules_per_turn(start.modules_per_turn)
    if start.lobes:
        q0 = geometry.lobed_helix(n_modules, 1.0, psi, start.lobes, start.tube_radius, start.turns)
    else:
        q0 = geometry.bent_helix(n_modules, 1.0, psi, twist_turns=start.turns)
    # tight: largest vertex force 1e-9 (k_joint·gap ~ 2e-3) resolves the mechanism's
    # eigenvalue down to ~3e-11 (at 1.4e-7 it reads 2e-8)
    q, _, _ = springs.relax(ring(n_modules, 1.0), q0, 100.0, 0.14, gtol=RING_GTOL, max_iter=20000)
    return q


def _overlap(n_modules: int, q: np.ndarray) -> float:
    """Deepest overlap (side units, ≥ 0) between modules that share no joint."""
    from .collision import SelfCollision

    truss = ring(n_modules, 1.0)
    res = SelfCollision(n_modules, truss.connected_module_pairs(), d_min=0.0, d_max=0.05, backend="numpy").detect(q)
    return float(max(0.0, -res.min_distance)) if len(res.pairs) else 0.0


@lru_cache(maxsize=8)
def _relaxed_ring_unit(n_modules: int, allow_overlap: bool) -> np.ndarray:
    """Prestressed ring of side 1 (relaxed spring energy, edge/joint stiffness ratio 100/0.14)."""
    tried = []
    for start in RING_STARTS:
        q = _relax_ring(n_modules, start)
        depth = _overlap(n_modules, q)
        if depth == 0.0 or allow_overlap:
            return q
        tried.append(f"{start}: overlap {depth:.3g} s")
    raise RingAssemblyError(f"no non-overlapping prestressed ring of {n_modules} modules from the starts tried ({'; '.join(tried)})")


def ring_vertices(n_modules: int, side: float, allow_overlap: bool = False) -> np.ndarray:
    """(4N, 3) prestressed ring (m): a closed helix, relaxed (see RING_STARTS).

    Geometry is scale-free (all springs are quadratic), so it is relaxed at side 1 and scaled.
    Raises RingAssemblyError if every start relaxes into overlapping modules, unless
    ``allow_overlap`` (then the first start's ring is returned: for K and R analysis only).
    """
    return _relaxed_ring_unit(n_modules, allow_overlap) * side


def place_on_ground(q: np.ndarray, height: float = 0.0, clearance: float = 1e-3) -> np.ndarray:
    """Rotate ``q`` so its flattest direction is vertical, centre it in x/y, lowest point at
    ``height + clearance`` (m)."""
    centred = q - q.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    frame = vt if np.linalg.det(vt) > 0 else vt * np.array([[1.0], [1.0], [-1.0]])
    out = centred @ frame.T
    out[:, 2] += height + clearance - out[:, 2].min()
    return np.asarray(out)


# ---------------------------------------------------------------------------------------------
# validation helpers


def _require(cond: bool, source: str, field_name: str, message: str) -> None:
    if not cond:
        raise ConfigError(source, field_name, message)


def _number(value: Any, source: str, field_name: str, lo: float | None = None, hi: float | None = None, lo_inclusive: bool = True) -> float:
    _require(isinstance(value, (int, float)) and not isinstance(value, bool), source, field_name, f"must be a number, got {value!r}")
    v = float(value)
    _require(math.isfinite(v), source, field_name, f"must be finite, got {value!r}")
    if lo is not None:
        ok = v >= lo if lo_inclusive else v > lo
        _require(ok, source, field_name, f"must be {'>=' if lo_inclusive else '>'} {lo}, got {v}")
    if hi is not None:
        _require(v <= hi, source, field_name, f"must be <= {hi}, got {v}")
    return v


def _integer(value: Any, source: str, field_name: str, lo: int, hi: int) -> int:
    _require(isinstance(value, int) and not isinstance(value, bool), source, field_name, f"must be an integer, got {value!r}")
    _require(lo <= value <= hi, source, field_name, f"must be in [{lo}, {hi}], got {value}")
    return int(value)


def _mapping(value: Any, source: str, field_name: str, allowed: set[str]) -> dict[str, Any]:
    if value is None:
        return {}
    _require(isinstance(value, dict), source, field_name, f"must be a mapping, got {type(value).__name__}")
    unknown = sorted(set(map(str, value)) - allowed)
    _require(not unknown, source, field_name, f"unknown key(s) {unknown}; allowed: {sorted(allowed)}")
    return dict(value)


def _corner(value: Any, n_modules: int, source: str, field_name: str) -> tuple[int, int]:
    _require(isinstance(value, (list, tuple)) and len(value) == 2, source, field_name, f"must be [module, corner], got {value!r}")
    module = _integer(value[0], source, f"{field_name}[0] (module)", 0, n_modules - 1)
    corner = _integer(value[1], source, f"{field_name}[1] (corner)", 0, 3)
    return module, corner


def _connection_list(value: Any, n_modules: int, source: str, field_name: str) -> list[tuple[int, int, int, int]]:
    if value is None:
        return []
    _require(isinstance(value, list), source, field_name, "must be a list of [i, a, j, b]")
    rows = []
    for k, row in enumerate(value):
        f = f"{field_name}[{k}]"
        _require(isinstance(row, (list, tuple)) and len(row) == 4, source, f, f"must be [i, a, j, b], got {row!r}")
        i = _integer(row[0], source, f"{f}[0] (module i)", 0, n_modules - 1)
        a = _integer(row[1], source, f"{f}[1] (corner a)", 0, 3)
        j = _integer(row[2], source, f"{f}[2] (module j)", 0, n_modules - 1)
        b = _integer(row[3], source, f"{f}[3] (corner b)", 0, 3)
        _require(i != j, source, f, f"joins module {i} to itself")
        rows.append((i, a, j, b))
    return rows


def validate_connections(connections: np.ndarray, n_modules: int, source: str, field_name: str = "truss.connections") -> None:
    """Each corner may join at most one other corner; indices in range; no self-joins."""
    c = np.asarray(connections, dtype=np.int64).reshape(-1, 4)
    _require(bool(np.all((c[:, [0, 2]] >= 0) & (c[:, [0, 2]] < n_modules))), source, field_name, f"module index outside [0, {n_modules - 1}]")
    _require(bool(np.all((c[:, [1, 3]] >= 0) & (c[:, [1, 3]] <= 3))), source, field_name, "corner outside [0, 3]")
    corners = np.concatenate([4 * c[:, 0] + c[:, 1], 4 * c[:, 2] + c[:, 3]])
    values, counts = np.unique(corners, return_counts=True)
    if np.any(counts > 1):
        v = int(values[counts > 1][0])
        raise ConfigError(source, field_name, f"corner {v % 4} of module {v // 4} is used by more than one connection (allowed: one)")


# ---------------------------------------------------------------------------------------------
# building


def _build_truss(spec: dict[str, Any], source: str, allow_overlap: bool = False) -> tuple[Truss, np.ndarray]:
    spec = _mapping(spec, source, "truss", {"builder", "modules", "side", "remove_connections", "add_connections", "modules_per_turn", "psi_odd_deg"})
    builder = spec.get("builder", "chain")
    _require(builder in BUILDERS, source, "truss.builder", f"must be one of {list(BUILDERS)}, got {builder!r}")
    side = _number(spec.get("side", HARDWARE_SIDE), source, "truss.side", 0.0, 10.0, lo_inclusive=False)
    default_modules = {"chain": 8, "ring": 31, "two-chain": 10}[builder]
    lo = {"chain": 2, "ring": 5, "two-chain": 10}[builder]
    n = _integer(spec.get("modules", default_modules), source, "truss.modules", lo, 100_000)
    _require(builder != "two-chain" or n == 10, source, "truss.modules", "the two-chain builder has exactly 10 modules")
    if builder == "chain":
        truss = chain(n, side)
    elif builder == "ring":
        truss = ring(n, side)
    else:
        truss = two_chain(side)
    if "psi_odd_deg" in spec:
        psi = math.radians(_number(spec["psi_odd_deg"], source, "truss.psi_odd_deg", 22.3, 55.3))
    else:
        turns = _number(spec.get("modules_per_turn", 14.0), source, "truss.modules_per_turn", 11.5, 22.2)
        psi = geometry.psi_odd_for_modules_per_turn(turns)
    if builder == "ring":
        try:
            q = ring_vertices(n, side, allow_overlap=allow_overlap)
        except RingAssemblyError as exc:
            raise ConfigError(source, "truss.modules", str(exc)) from exc
    else:
        q = geometry.helix_chain_vertices(n, side, psi_odd=psi)

    removed = _connection_list(spec.get("remove_connections"), n, source, "truss.remove_connections")
    added = _connection_list(spec.get("add_connections"), n, source, "truss.add_connections")
    conn = truss.connections
    if removed:
        keep = np.ones(len(conn), dtype=bool)
        for k, r in enumerate(removed):
            match = np.all(conn == np.array(r), axis=1) | np.all(conn == np.array([r[2], r[3], r[0], r[1]]), axis=1)
            _require(bool(match.any()), source, f"truss.remove_connections[{k}]", f"{list(r)} is not a connection of the {builder} pattern")
            keep &= ~match
        conn = conn[keep]
    if added:
        conn = np.concatenate([conn, np.array(added, dtype=np.int64)])
    validate_connections(conn, n, source, "truss.add_connections" if added else "truss.connections")
    truss = replace(truss, connections=conn)
    if added:  # close the new joints: relax the springs from the builder's geometry
        q, _, _ = springs.relax(truss, q, 100.0, 0.14, gtol=1e-6 * 0.14 / 100.0, max_iter=3000)
    return truss, q


def _masses(spec: Any, n: int, source: str) -> np.ndarray:
    spec = _mapping(spec, source, "mass", {"module", "overrides"})
    m = _number(spec.get("module", PASSIVE_MODULE_MASS), source, "mass.module", 0.0, 100.0)
    masses = np.full(n, m)
    overrides = spec.get("overrides") or {}
    _require(isinstance(overrides, dict), source, "mass.overrides", "must map module index to kg")
    for key, value in overrides.items():
        idx = _integer(key, source, f"mass.overrides[{key!r}] (module)", 0, n - 1)
        masses[idx] = _number(value, source, f"mass.overrides[{key}]", 0.0, 100.0)
    return masses


def _tendons(spec: Any, truss: Truss, q: np.ndarray, source: str) -> tuple[Tendon, ...]:
    if spec is None:
        return ()
    _require(isinstance(spec, list), source, "tendons", "must be a list of tendon mappings")
    out: list[Tendon] = []
    names: set[str] = set()
    for k, item in enumerate(spec):
        f = f"tendons[{k}]"
        item = _mapping(item, source, f, {"name", "a", "b", "length", "min_length", "max_length"})
        name = str(item.get("name") or "")
        _require(isinstance(item.get("name"), str) and name.strip() != "", source, f"{f}.name", "must be a non-empty string")
        _require(name not in names, source, f"{f}.name", f"duplicate tendon name {name!r}")
        names.add(name)
        a = _corner(item.get("a"), truss.n_modules, source, f"{f}.a")
        b = _corner(item.get("b"), truss.n_modules, source, f"{f}.b")
        _require(a != b, source, f"{f}.b", "a tendon needs two different corners")
        rest = float(np.linalg.norm(q[truss.vertex(*a)] - q[truss.vertex(*b)]))
        lo = _number(item.get("min_length", 0.0), source, f"{f}.min_length", 0.0, 100.0)
        hi = _number(item.get("max_length", max(2.0 * rest, lo)), source, f"{f}.max_length", 0.0, 100.0, lo_inclusive=False)
        _require(hi > lo, source, f"{f}.max_length", f"must be > min_length ({lo})")
        length = _number(item.get("length", min(max(rest, lo), hi)), source, f"{f}.length", lo, hi)
        out.append(Tendon(name=name, a=a, b=b, length=length, min_length=lo, max_length=hi))
    return tuple(out)


def _params(spec: Any, source: str) -> ModelParams:
    spec = _mapping(spec, source, "params", set(PARAM_NAMES))
    values: dict[str, Any] = {}
    for key, value in spec.items():
        if key in BOOL_PARAMS:
            _require(isinstance(value, bool), source, f"params.{key}", f"must be true or false, got {value!r}")
            values[key] = value
        elif key in CHOICE_PARAMS:
            _require(value in CHOICE_PARAMS[key], source, f"params.{key}", f"must be one of {list(CHOICE_PARAMS[key])}, got {value!r}")
            values[key] = value
        elif key in INT_PARAMS:
            lo, hi, _ = PARAM_RANGES[key]
            values[key] = _integer(value, source, f"params.{key}", int(lo or 0), int(hi or 10**9))
        else:
            lo, hi, inclusive = PARAM_RANGES[key]
            values[key] = _number(value, source, f"params.{key}", lo, hi, inclusive)
    p = ModelParams().with_overrides(**values)
    _require(p.collision_d_max > p.collision_d_min, source, "params.collision_d_max", "must exceed collision_d_min")
    _require(p.ground_d_max > p.ground_d_min, source, "params.ground_d_max", "must exceed ground_d_min")
    return p


def _gait(spec: Any, tendons: tuple[Tendon, ...], source: str) -> GaitPattern | None:
    if spec is None:
        return None
    spec = _mapping(spec, source, "gait", {"phases", "contracted", "released", "steps_per_phase", "ramp_steps"})
    by_name = {t.name: t for t in tendons}
    phases = spec.get("phases")
    _require(isinstance(phases, list) and len(phases) > 0, source, "gait.phases", "must be a non-empty list of lists of tendon names")
    parsed: list[tuple[str, ...]] = []
    for k, phase in enumerate(phases):
        _require(isinstance(phase, list) and len(phase) > 0, source, f"gait.phases[{k}]", "must be a non-empty list of tendon names")
        for name in phase:
            _require(isinstance(name, str), source, f"gait.phases[{k}]", f"tendon names must be strings, got {name!r}")
            _require(name in by_name, source, f"gait.phases[{k}]", f"unknown tendon {name!r}; known: {sorted(by_name)}")
        parsed.append(tuple(phase))
    used = sorted({n for p in parsed for n in p})

    def lengths(key: str) -> dict[str, float]:
        value = spec.get(key)
        _require(isinstance(value, dict), source, f"gait.{key}", "must map tendon name to length (m)")
        out = {}
        for name in used:
            _require(name in value, source, f"gait.{key}", f"missing tendon {name!r}")
            t = by_name[name]
            out[name] = _number(value[name], source, f"gait.{key}.{name}", t.min_length, t.max_length)
        return out

    steps = _integer(spec.get("steps_per_phase", 48), source, "gait.steps_per_phase", 1, 10**7)
    ramp = _integer(spec.get("ramp_steps", min(40, steps)), source, "gait.ramp_steps", 1, steps)
    return GaitPattern(phases=tuple(parsed), contracted=lengths("contracted"), released=lengths("released"), steps_per_phase=steps, ramp_steps=ramp)


def scenario_from_dict(data: Any, source: str = "<dict>", modules: int | None = None, allow_overlap: bool = False) -> Scenario:
    """Validate a parsed YAML mapping and build its ``Scenario``.

    ``allow_overlap``: accept a ring whose modules overlap when no start relaxes without (for
    the rigidity/stiffness analysis, which does not care; the simulator rejects it)."""
    _require(isinstance(data, dict), source, "<top level>", "must be a mapping")
    unknown = sorted(set(map(str, data)) - TOP_LEVEL_KEYS)
    _require(not unknown, source, "<top level>", f"unknown key(s) {unknown}; allowed: {sorted(TOP_LEVEL_KEYS)}")
    raw_truss = data.get("truss")
    _require(raw_truss is None or isinstance(raw_truss, dict), source, "truss", f"must be a mapping, got {type(raw_truss).__name__}")
    truss_spec = dict(raw_truss or {})
    if modules is not None:
        truss_spec["modules"] = modules
    truss, q = _build_truss(truss_spec, source, allow_overlap)
    params = _params(data.get("params"), source)
    truss = replace(truss, name=str(data.get("name", truss.name)), module_mass=_masses(data.get("mass"), truss.n_modules, source))
    placement = _mapping(data.get("placement"), source, "placement", {"ground"})
    on_ground = placement.get("ground", params.ground)
    _require(isinstance(on_ground, bool), source, "placement.ground", f"must be true or false, got {on_ground!r}")
    if on_ground:
        q = place_on_ground(q, params.ground_height, clearance=0.5 * params.ground_d_max)
    truss = truss.with_tendons(_tendons(data.get("tendons"), truss, q, source))
    gait = _gait(data.get("gait"), truss.tendons, source)
    experiment = data.get("experiment")
    _require(experiment in (None, "gripper", "two-chain", "ring"), source, "experiment", f"must be gripper, two-chain or ring, got {experiment!r}")
    return Scenario(name=truss.name, truss=truss, params=params, q0=q, gait=gait, experiment=experiment, source=source)


def load_yaml(path: str | Path) -> Any:
    p = Path(path)
    if not p.is_file():
        raise ConfigError(str(p), "<file>", "no such file")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(str(p), "<file>", f"cannot be read as UTF-8 text: {exc}") from exc
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        detail = " ".join(str(exc).split())  # one line: yaml's message spans several
        raise ConfigError(str(p), "<file>", f"not valid YAML: {detail}") from exc


def load_scenario(name_or_path: str, modules: int | None = None, allow_overlap: bool = False) -> Scenario:
    """A named configuration (``chain``, ``ring``, ``gripper``, ``two-chain``, ``ring31``) or a
    YAML file. ``modules`` overrides the module count (chain / ring)."""
    if name_or_path in ("chain", "ring") and (modules is not None or name_or_path == "chain"):
        data = {"name": f"{name_or_path}{modules or 8}", "truss": {"builder": name_or_path, "modules": modules or 8}, "placement": {"ground": False}}
        return scenario_from_dict(data, f"<{name_or_path}>", allow_overlap=allow_overlap)
    path = CONFIG_DIR / NAMED[name_or_path] if name_or_path in NAMED else Path(name_or_path)
    if name_or_path not in NAMED and not path.is_file():
        raise ConfigError(name_or_path, "<file>", f"no such file; a configuration is one of "
                          f"{', '.join(config_names())} or the path to a YAML file")
    return scenario_from_dict(load_yaml(path), str(path), modules, allow_overlap)


def config_names() -> list[str]:
    """The named configurations (what ``load_scenario`` accepts besides a YAML path)."""
    return ["chain", "ring", *sorted(n for n in NAMED if n != "ring")]
