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
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from . import geometry, springs
from .gait import GaitError, GaitPattern
from .params import BOOL_PARAMS, CHOICE_PARAMS, INT_PARAMS, N_PER_MM, PARAM_NAMES, PARAM_RANGES, ModelParams, ParamError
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


@dataclass(frozen=True)
class TrussShape:
    """How a truss's start geometry is built (``_truss_vertices``): the ``builder``'s helix
    (angle ``psi_odd`` rad if stated, else the one with ``modules_per_turn``) or prestressed
    ring, relaxed again when joints were ``added``."""

    builder: str
    psi_odd: float | None
    modules_per_turn: float
    added: bool


def _parse_truss(spec: dict[str, Any], source: str) -> tuple[Truss, TrussShape]:
    """The truss's topology (modules, joints, side), validated; no geometry."""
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
    psi = math.radians(_number(spec["psi_odd_deg"], source, "truss.psi_odd_deg", 22.3, 55.3)) if "psi_odd_deg" in spec else None
    turns = 14.0 if psi is not None else _number(spec.get("modules_per_turn", 14.0), source, "truss.modules_per_turn", 11.5, 22.2)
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
    return replace(truss, connections=conn), TrussShape(builder, psi, turns, bool(added))


def _truss_vertices(truss: Truss, shape: TrussShape, params: ModelParams, source: str, allow_overlap: bool) -> np.ndarray:
    """(4N, 3) start vertices, m: the builder's geometry, relaxed with the config's springs."""
    n, side = truss.n_modules, truss.side
    if shape.builder == "ring":
        try:
            q = geometry.ring_vertices(n, side, allow_overlap=allow_overlap, k_edge=params.k_edge, k_joint=params.k_joint)
        except geometry.RingAssemblyError as exc:
            raise ConfigError(source, "truss.modules", str(exc)) from exc
    else:
        psi = shape.psi_odd if shape.psi_odd is not None else geometry.psi_odd_for_modules_per_turn(shape.modules_per_turn)
        q = geometry.helix_chain_vertices(n, side, psi_odd=psi)
    if shape.added:  # close the new joints: relax the springs from the builder's geometry
        k_edge, k_joint = params.k_edge / N_PER_MM, params.k_joint / N_PER_MM  # N/mm: the paper's numbers
        q, _, _ = springs.relax(truss, q, k_edge, k_joint, gtol=1e-6 * k_joint / k_edge, max_iter=3000)
    return q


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


@dataclass(frozen=True)
class TendonSpec:
    """A tendon as its configuration states it: ``max_length`` and ``length`` (m) None where
    they default to the built geometry (2 × and 1 × the corners' rest distance, in range)."""

    name: str
    a: tuple[int, int]
    b: tuple[int, int]
    min_length: float
    max_length: float | None
    length: float | None

    def tendon(self, rest: float | None = None) -> Tendon:
        """The ``Tendon``, its defaults from the corners' ``rest`` distance (m); without it, a
        defaulted initial length is NaN (unknown) and a defaulted limit a ValueError."""
        if self.max_length is None and rest is None:
            raise ValueError(f"tendon {self.name!r}: max_length defaults to the geometry, which is not built")
        hi = self.max_length if self.max_length is not None else max(2.0 * float(rest), self.min_length)  # type: ignore[arg-type]
        length = self.length if self.length is not None else (math.nan if rest is None else min(max(rest, self.min_length), hi))
        return Tendon(name=self.name, a=self.a, b=self.b, length=length, min_length=self.min_length, max_length=hi)


def _parse_tendons(spec: Any, truss: Truss, source: str) -> tuple[TendonSpec, ...]:
    if spec is None:
        return ()
    _require(isinstance(spec, list), source, "tendons", "must be a list of tendon mappings")
    out: list[TendonSpec] = []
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
        lo = _number(item.get("min_length", 0.0), source, f"{f}.min_length", 0.0, 100.0)
        hi = None
        if "max_length" in item:
            hi = _number(item["max_length"], source, f"{f}.max_length", 0.0, 100.0, lo_inclusive=False)
            _require(hi > lo, source, f"{f}.max_length", f"must be > min_length ({lo})")
        length = _number(item["length"], source, f"{f}.length", lo, 100.0 if hi is None else hi) if "length" in item else None
        out.append(TendonSpec(name, a, b, lo, hi, length))
    return tuple(out)


def _build_tendons(specs: tuple[TendonSpec, ...], truss: Truss, q: np.ndarray, source: str) -> tuple[Tendon, ...]:
    """The tendons with their geometric defaults (rest distances at ``q`` (4N, 3), m)."""
    out = []
    for k, t in enumerate(specs):
        rest = float(np.linalg.norm(q[truss.vertex(*t.a)] - q[truss.vertex(*t.b)]))
        tendon = t.tendon(rest)
        f = f"tendons[{k}]"
        _require(tendon.max_length > tendon.min_length, source, f"{f}.max_length", f"must be > min_length ({tendon.min_length})")
        if t.length is not None:
            _number(t.length, source, f"{f}.length", tendon.min_length, tendon.max_length)
        out.append(tendon)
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
    try:
        return ModelParams().with_overrides(**values)  # the cross-field rules: ModelParams' own
    except ParamError as exc:
        raise ConfigError(source, f"params.{exc.name}", exc.problem) from None


def _parse_gait(spec: Any, tendons: tuple[TendonSpec, ...], source: str) -> GaitPattern | None:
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
            out[name] = _number(value[name], source, f"gait.{key}.{name}", t.min_length, 100.0 if t.max_length is None else t.max_length)
        return out

    steps = _integer(spec.get("steps_per_phase", 48), source, "gait.steps_per_phase", 1, 10**7)
    ramp = _integer(spec.get("ramp_steps", min(40, steps)), source, "gait.ramp_steps", 1, steps)
    try:
        return GaitPattern(phases=tuple(parsed), contracted=lengths("contracted"), released=lengths("released"), steps_per_phase=steps, ramp_steps=ramp)
    except GaitError as exc:
        raise ConfigError(source, "gait", str(exc)) from None


@dataclass(frozen=True)
class ConfigSpec:
    """A configuration parsed and validated, nothing built (:func:`parse_config`): the truss's
    topology with its masses, how its geometry is built, the parameters, the tendons as stated,
    the gait, the experiment. :func:`build_scenario` turns it into a ``Scenario``."""

    name: str
    source: str
    truss: Truss
    shape: TrussShape
    params: ModelParams
    on_ground: bool
    tendons: tuple[TendonSpec, ...]
    gait: GaitPattern | None
    experiment: str | None

    def stated_tendons(self) -> tuple[Tendon, ...] | None:
        """The tendons when every limit is stated (initial lengths NaN where they default to
        the geometry), else None: what a node needs without building the geometry."""
        if any(t.max_length is None for t in self.tendons):
            return None
        return tuple(t.tendon() for t in self.tendons)


def parse_config(data: Any, source: str = "<dict>", modules: int | None = None) -> ConfigSpec:
    """Validate a parsed YAML mapping (cheap: no geometry, no relaxation); ConfigError names the
    file, the field and what is allowed. ``modules`` overrides the module count."""
    _require(isinstance(data, dict), source, "<top level>", "must be a mapping")
    unknown = sorted(set(map(str, data)) - TOP_LEVEL_KEYS)
    _require(not unknown, source, "<top level>", f"unknown key(s) {unknown}; allowed: {sorted(TOP_LEVEL_KEYS)}")
    raw_truss = data.get("truss")
    _require(raw_truss is None or isinstance(raw_truss, dict), source, "truss", f"must be a mapping, got {type(raw_truss).__name__}")
    truss_spec = dict(raw_truss or {})
    if modules is not None:
        truss_spec["modules"] = modules
    params = _params(data.get("params"), source)
    truss, shape = _parse_truss(truss_spec, source)
    truss = replace(truss, name=str(data.get("name", truss.name)), module_mass=_masses(data.get("mass"), truss.n_modules, source))
    placement = _mapping(data.get("placement"), source, "placement", {"ground"})
    on_ground = placement.get("ground", params.ground)
    _require(isinstance(on_ground, bool), source, "placement.ground", f"must be true or false, got {on_ground!r}")
    tendons = _parse_tendons(data.get("tendons"), truss, source)
    gait = _parse_gait(data.get("gait"), tendons, source)
    experiment = data.get("experiment")
    _require(experiment in (None, "gripper", "two-chain", "ring"), source, "experiment", f"must be gripper, two-chain or ring, got {experiment!r}")
    return ConfigSpec(truss.name, source, truss, shape, params, on_ground, tendons, gait, experiment)


def build_scenario(spec: ConfigSpec, allow_overlap: bool = False) -> Scenario:
    """The ``Scenario`` of a parsed configuration: geometry (the ring's relaxation), placement,
    the tendons' geometric defaults.

    ``allow_overlap``: accept a ring whose modules overlap when no start relaxes without (for
    the rigidity/stiffness analysis, which does not care; the simulator rejects it)."""
    q = _truss_vertices(spec.truss, spec.shape, spec.params, spec.source, allow_overlap)
    if spec.on_ground:
        q = geometry.place_on_ground(q, spec.params.ground_height, clearance=0.5 * spec.params.ground_d_max)
    truss = spec.truss.with_tendons(_build_tendons(spec.tendons, spec.truss, q, spec.source))
    _check_gait_limits(spec.gait, truss.tendons, spec.source)
    return Scenario(name=truss.name, truss=truss, params=spec.params, q0=q, gait=spec.gait, experiment=spec.experiment, source=spec.source)


def scenario_from_dict(data: Any, source: str = "<dict>", modules: int | None = None, allow_overlap: bool = False) -> Scenario:
    """``build_scenario(parse_config(data, source, modules), allow_overlap)``."""
    return build_scenario(parse_config(data, source, modules), allow_overlap)


def _check_gait_limits(gait: GaitPattern | None, tendons: tuple[Tendon, ...], source: str) -> None:
    """The gait's lengths within the built tendons' limits (those that defaulted to geometry)."""
    if gait is None:
        return
    by_name = {t.name: t for t in tendons}
    for key, lengths in (("contracted", gait.contracted), ("released", gait.released)):
        for name, value in lengths.items():
            _number(value, source, f"gait.{key}.{name}", by_name[name].min_length, by_name[name].max_length)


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
