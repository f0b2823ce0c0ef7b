"""Parameter vectors of a search, their bounds and where they go in a configuration, and the
buildable moves of tendon attachment points.

A candidate is a point ``u`` of the unit cube (what CMA-ES sees: every coordinate in [0, 1],
log-scaled where a parameter spans decades) plus a tendon layout. :func:`apply_candidate` writes
it into a copy of the parsed YAML configuration, so the scenario a worker simulates and the
``best.yaml`` the search writes are the same file.

Parameter names say where the value goes:

- ``params.<name>`` — a ``ModelParams`` field (``params.k_joint``, ``params.mu``, …);
- ``truss.<key>`` — a truss field (``truss.modules_per_turn``);
- ``tendons.<tendon>.<field>`` — one tendon's field (``min_length``, ``max_length``), m;
- ``gait.contracted_scale.<tendon>`` / ``gait.released_scale.<tendon>`` — the tendon's gait
  length as a factor of its reference (the configuration's value, rescaled by the change of the
  tendon's rest length when an attachment moves); clipped to [min_length, max_length];
- ``gait.steps_per_phase`` (integer) and ``gait.ramp_fraction`` (ramp_steps / steps_per_phase).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..params import INT_PARAMS
from ..topology import Truss

Corner = tuple[int, int]
#: A tendon layout: per tendon, in configuration order, (name, spool end a, far end b).
Layout = tuple[tuple[str, Corner, Corner], ...]


@dataclass(frozen=True)
class Parameter:
    """One searched value: bounds, start, log scale (for stiffnesses spanning decades), integer."""

    name: str
    lower: float
    upper: float
    start: float
    log: bool = False
    integer: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lower) and math.isfinite(self.upper) and self.lower < self.upper):
            raise ValueError(f"parameter {self.name}: bounds must be finite with lower < upper, got [{self.lower}, {self.upper}]")
        if self.log and self.lower <= 0:
            raise ValueError(f"parameter {self.name}: a log-scaled parameter needs lower > 0, got {self.lower}")
        if not self.lower <= self.start <= self.upper:
            raise ValueError(f"parameter {self.name}: start {self.start} outside [{self.lower}, {self.upper}]")


@dataclass(frozen=True)
class ParameterSpace:
    """The searched parameters; maps unit-cube points to values and back (vectorised)."""

    parameters: tuple[Parameter, ...]

    def __post_init__(self) -> None:
        names = self.names
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate parameter names in {names}")
        if len(names) < 2:
            raise ValueError("CMA-ES needs at least 2 parameters")

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.parameters]

    def __len__(self) -> int:
        return len(self.parameters)

    def _arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        lo = np.array([p.lower for p in self.parameters], dtype=float)
        hi = np.array([p.upper for p in self.parameters], dtype=float)
        log = np.array([p.log for p in self.parameters])
        integer = np.array([p.integer for p in self.parameters])
        return np.where(log, np.log(np.where(log, lo, 1.0)), lo), np.where(log, np.log(np.where(log, hi, 1.0)), hi), log, integer

    def to_unit(self, values: dict[str, float] | np.ndarray) -> np.ndarray:
        """(n,) unit-cube coordinates of ``values`` (name → value or an (n,) array)."""
        v = np.array([values[n] for n in self.names], dtype=float) if isinstance(values, dict) else np.asarray(values, dtype=float)
        lo, hi, log, _ = self._arrays()
        t = np.where(log, np.log(np.maximum(v, 1e-300)), v)
        return np.asarray(np.clip((t - lo) / (hi - lo), 0.0, 1.0))

    def from_unit(self, u: np.ndarray) -> dict[str, float]:
        """Values (name → value) of unit-cube point ``u`` (clipped to the cube; integers rounded)."""
        lo, hi, log, integer = self._arrays()
        t = lo + np.clip(np.asarray(u, dtype=float), 0.0, 1.0) * (hi - lo)
        v = np.where(log, np.exp(t), t)
        v = np.where(integer, np.round(v), v)
        return {n: float(x) for n, x in zip(self.names, v, strict=True)}

    def start(self) -> np.ndarray:
        return self.to_unit({p.name: p.start for p in self.parameters})


# ---------------------------------------------------------------------------------------------
# tendon layouts


def layout_of(data: dict[str, Any]) -> Layout:
    """The layout of a parsed configuration's ``tendons`` list."""
    return tuple((str(t["name"]), (int(t["a"][0]), int(t["a"][1])), (int(t["b"][0]), int(t["b"][1]))) for t in data.get("tendons") or [])


def _joint_of(truss: Truss) -> dict[int, int]:
    """Vertex → joint index (only corners that are joined)."""
    pairs = truss.connection_pairs()
    out = {int(v): k for k, row in enumerate(pairs) for v in row}
    return out


def buildability_problems(truss: Truss, layout: Layout) -> list[str]:
    """Why ``layout`` cannot be built (empty if it can): both ends on joints, on two different
    joints that share no module (their distance would be fixed), one motor module per tendon (the
    spool end's module, distinct across tendons)."""
    joint = _joint_of(truss)
    pairs = truss.connection_pairs()
    problems = []
    motors: dict[int, str] = {}
    for name, a, b in layout:
        va, vb = truss.vertex(*a), truss.vertex(*b)
        if va not in joint or vb not in joint:
            problems.append(f"{name}: an end is not on a joint")
            continue
        ja, jb = joint[va], joint[vb]
        if ja == jb or set((pairs[ja] // 4).tolist()) & set((pairs[jb] // 4).tolist()):
            problems.append(f"{name}: its ends are on one joint or on joints of one module")
        if a[0] in motors:
            problems.append(f"{name}: motor module {a[0]} already drives {motors[a[0]]}")
        motors[a[0]] = name
    return problems


def random_move(truss: Truss, layout: Layout, rng: np.random.Generator, tries: int = 50) -> tuple[Layout, str]:
    """One buildable change of ``layout``: a random tendon's far end moves to a joint adjacent
    to its current one (sharing a module), or its spool end moves to another joint of the same
    motor module. Returns (new layout, description); (layout, "") if no try was buildable."""
    pairs = truss.connection_pairs()
    joint = _joint_of(truss)
    for _ in range(tries):
        k = int(rng.integers(len(layout)))
        name, a, b = layout[k]
        if rng.random() < 0.5:  # far end to a neighbouring joint
            modules = pairs[joint.get(truss.vertex(*b), 0)] // 4
            options = [int(v) for j, row in enumerate(pairs) if j != joint.get(truss.vertex(*b)) and np.isin(row // 4, modules).any() for v in row[:1]]
            if not options:
                continue
            v = options[int(rng.integers(len(options)))]
            new = (name, a, (v // 4, v % 4))
            what = f"{name}.b {list(b)}->{[v // 4, v % 4]}"
        else:  # spool end to another joined corner of its motor module
            options = [c for c in range(4) if c != a[1] and truss.vertex(a[0], c) in joint]
            if not options:
                continue
            c = options[int(rng.integers(len(options)))]
            new = (name, (a[0], c), b)
            what = f"{name}.a {list(a)}->{[a[0], c]}"
        candidate = (*layout[:k], new, *layout[k + 1 :])
        if not buildability_problems(truss, candidate):
            return candidate, what
    return layout, ""


def layout_changes(base: Layout, layout: Layout) -> str:
    """Short text of what differs between two layouts ("" if nothing)."""
    out = []
    for (name, a0, b0), (_, a1, b1) in zip(base, layout, strict=True):
        if a0 != a1:
            out.append(f"{name}.a={list(a1)}")
        if b0 != b1:
            out.append(f"{name}.b={list(b1)}")
    return " ".join(out)


# ---------------------------------------------------------------------------------------------
# writing a candidate into a configuration


def _rest_lengths(q0: np.ndarray, layout: Layout) -> dict[str, float]:
    return {n: float(np.linalg.norm(q0[4 * a[0] + a[1]] - q0[4 * b[0] + b[1]])) for n, a, b in layout}


def apply_candidate(data: dict[str, Any], values: dict[str, float], layout: Layout | None = None, q0: np.ndarray | None = None) -> dict[str, Any]:
    """A copy of the parsed configuration ``data`` with ``values`` (see the module docstring)
    and tendon ``layout`` written in. ``q0`` (the base scenario's vertices, m) rescales the
    reference gait lengths of tendons whose attachments moved."""
    out = copy.deepcopy(data)
    base_layout = layout_of(data)
    scale = {n: 1.0 for n, _, _ in base_layout}
    if layout is not None and layout != base_layout:
        by_name = {t["name"]: t for t in out.get("tendons") or []}
        for name, a, b in layout:
            by_name[name]["a"], by_name[name]["b"] = list(a), list(b)
        if q0 is not None:
            old, new = _rest_lengths(q0, base_layout), _rest_lengths(q0, layout)
            scale = {n: new[n] / old[n] if old[n] > 0 else 1.0 for n in old}
    tendons = {t["name"]: t for t in out.get("tendons") or []}
    gait = out.get("gait")
    for name, value in values.items():
        section, _, rest = name.partition(".")
        if section == "params":
            out.setdefault("params", {})
            out["params"] = dict(out["params"] or {})
            out["params"][rest] = round(value) if rest in INT_PARAMS else float(value)
        elif section == "truss":
            out["truss"] = {**(out.get("truss") or {}), rest: float(value)}
        elif section == "tendons":
            tendon, _, field = rest.rpartition(".")
            tendons[tendon][field] = float(value)
        elif section == "gait" and gait is not None:
            if rest == "steps_per_phase":
                gait["steps_per_phase"] = round(value)
            elif rest == "ramp_fraction":
                pass  # after steps_per_phase is known (below)
            else:
                kind, _, tendon = rest.partition(".")
                key = {"contracted_scale": "contracted", "released_scale": "released"}[kind]
                t = tendons[tendon]
                ref = float(data["gait"][key][tendon]) * scale.get(tendon, 1.0)
                lo, hi = float(t.get("min_length", 0.0)), float(t.get("max_length", math.inf))
                gait[key][tendon] = round(float(np.clip(value * ref, lo, hi)), 6)
        else:
            raise ValueError(f"parameter {name!r}: unknown section (params, truss, tendons, gait)")
    if gait is not None and "gait.ramp_fraction" in values:
        gait["ramp_steps"] = max(1, min(round(values["gait.ramp_fraction"] * gait["steps_per_phase"]), gait["steps_per_phase"]))
    elif gait is not None and "gait.steps_per_phase" in values:
        gait["ramp_steps"] = min(int(gait.get("ramp_steps", 40)), gait["steps_per_phase"])
    return out
