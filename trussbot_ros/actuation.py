"""The actuation stage: validate tendon commands, ramp setpoints at a maximum speed.

Pure logic (numpy + trussbot_core, no rclpy), shared by ``actuation_node`` and the in-process
stage of ``sim_node`` (``command_source: tendon_cmd``).

A command is a list of tendon names and maximum lengths l_k (m). It is rejected, as a whole and
with a reason naming every offending entry, when it is empty, its arrays differ in size, a name
is empty, repeated or unknown, a length is NaN/inf, negative, or outside the tendon's
``[min_length, max_length]`` (unless the stage clamps out-of-range values). An accepted command
sets the *targets* of the tendons it names; the *setpoints* move towards them at ``tendon_speed``
(m/s) as time advances. Tendons not named keep their targets.

:func:`load_tendon_config` reads what a node needs (tendon limits, the gait, dt) from a named
configuration or a YAML file through :func:`trussbot_core.config.parse_config`, without
building the truss geometry (the ring's geometry takes seconds to assemble); it builds the
scenario only when the file leaves a limit to be derived from the geometry.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from trussbot_core.config import (
    NAMED,
    Scenario,
    build_scenario,
    config_dir,
    load_scenario,
    load_yaml,
    parse_config,
)
from trussbot_core.gait import GaitPattern
from trussbot_core.topology import Tendon

from .text import MAX_REASON, short_list, shorten

#: Lengths within this distance (m) outside a limit count as within it (float round-off).
LIMIT_TOLERANCE = 1e-9


# ------------------------------------------------------------------------------------ limits
@dataclass(frozen=True)
class TendonLimits:
    """Names and allowed ranges (m) of a truss's tendons; ``initial`` NaN where not known."""

    names: tuple[str, ...]
    min_lengths: np.ndarray
    max_lengths: np.ndarray
    initial: np.ndarray

    @classmethod
    def from_tendons(cls, tendons: Sequence[Tendon], initial_known: bool = True) -> TendonLimits:
        initial = [t.length if initial_known else math.nan for t in tendons]
        return cls(
            names=tuple(t.name for t in tendons),
            min_lengths=np.array([t.min_length for t in tendons], dtype=float),
            max_lengths=np.array([t.max_length for t in tendons], dtype=float),
            initial=np.array(initial, dtype=float),
        )

    def index(self) -> dict[str, int]:
        return {n: k for k, n in enumerate(self.names)}

    def __len__(self) -> int:
        return len(self.names)


# -------------------------------------------------------------------------------- validation
@dataclass(frozen=True)
class CommandResult:
    """Outcome of validating one command: ``targets`` (name → m) are set only if accepted."""

    accepted: bool
    reason: str
    names: tuple[str, ...]
    targets: dict[str, float] = field(default_factory=dict)
    clamped: tuple[str, ...] = ()


def _fmt(values: Mapping[str, float], limit: int = 5) -> str:
    items = list(values.items())
    text = ", ".join(f"{n}={v:.6g}" for n, v in items[:limit])
    return text + (f", … +{len(items) - limit} more" if len(items) > limit else "")


def _reject(names: Sequence[str], reason: str) -> CommandResult:
    return CommandResult(False, shorten(reason, MAX_REASON), tuple(str(n) for n in names))


def _structure_error(names: Sequence[str], lengths: Sequence[float], known: Mapping[str, int]) -> str:
    """Reason the command's shape is invalid, or '' (sizes, empty/duplicate/unknown names)."""
    if len(names) == 0 and len(lengths) == 0:
        return "empty command: no tendon names and no lengths"
    if len(names) != len(lengths):
        return f"size mismatch: {len(names)} names but {len(lengths)} lengths"
    blank = [k for k, n in enumerate(names) if not str(n).strip()]
    if blank:
        return f"empty tendon name at index(es) {blank[:10]}{' …' if len(blank) > 10 else ''}"
    dupes = sorted(n for n, count in Counter(names).items() if count > 1)
    if dupes:
        return f"duplicate tendon name(s) {short_list(dupes)}"
    unknown = [n for n in names if n not in known]
    if unknown:
        return f"unknown tendon(s) {short_list(unknown, 3)}; known: {', '.join(sorted(known))}"
    return ""


def validate_command(names: Sequence[str], lengths: Sequence[float], limits: TendonLimits, *,
                     clamp: bool = False) -> CommandResult:
    """Check one command against ``limits`` (see the module docstring).

    ``clamp``: out-of-range (but finite, non-negative) lengths are clamped to the limits and the
    command accepted with a reason listing them, instead of rejected.
    """
    names = [str(n) for n in names]
    known = limits.index()
    error = _structure_error(names, lengths, known)
    if error:
        return _reject(names, error)
    values = dict(zip(names, (float(v) for v in lengths), strict=True))
    bad = {n: v for n, v in values.items() if not math.isfinite(v)}
    if bad:
        return _reject(names, f"non-finite length(s): {_fmt(bad)}")
    negative = {n: v for n, v in values.items() if v < 0.0}
    if negative:
        return _reject(names, f"negative length(s) (m): {_fmt(negative)}")
    lo = {n: float(limits.min_lengths[known[n]]) for n in names}
    hi = {n: float(limits.max_lengths[known[n]]) for n in names}
    outside = [n for n, v in values.items() if v < lo[n] - LIMIT_TOLERANCE or v > hi[n] + LIMIT_TOLERANCE]
    ranges = "; ".join(f"{n}={values[n]:.6g} m not in [{lo[n]:.6g}, {hi[n]:.6g}] m" for n in outside[:4])
    if len(outside) > 4:
        ranges += f"; … +{len(outside) - 4} more"
    if outside and not clamp:
        return _reject(names, f"length(s) out of range: {ranges}")
    targets = {n: min(max(v, lo[n]), hi[n]) for n, v in values.items()}
    reason = shorten(f"clamped: {ranges}", MAX_REASON) if outside else ""
    return CommandResult(True, reason, tuple(names), targets, tuple(outside))


# ------------------------------------------------------------------------------------- ramp
class SetpointRamp:
    """Setpoints (m) moving towards targets at most ``tendon_speed`` m/s (<= 0 or inf: jump).

    A setpoint may be unknown (NaN) until it is seeded or its first target is set (it then
    starts at that target).
    """

    def __init__(self, initial: np.ndarray, tendon_speed: float) -> None:
        self.tendon_speed = float(tendon_speed)
        self._initial = np.array(initial, dtype=float)
        self.current = self._initial.copy()
        self.target = self._initial.copy()

    def reset(self) -> None:
        self.current = self._initial.copy()
        self.target = self._initial.copy()

    def known(self) -> np.ndarray:
        """(T,) bool: setpoints that have a value."""
        return np.isfinite(self.current)

    def seed(self, index: int, value: float) -> bool:
        """Give an unknown setpoint (and its target) a start value; False if already known."""
        if math.isfinite(self.current[index]):
            return False
        self.current[index] = self.target[index] = float(value)
        return True

    def set_target(self, index: int, value: float) -> None:
        self.target[index] = float(value)
        if not math.isfinite(self.current[index]):
            self.current[index] = float(value)

    def advance(self, dt: float) -> None:
        """Move every known setpoint towards its target by at most tendon_speed * dt."""
        known = self.known()
        target, current = self.target[known], self.current[known]
        if self.tendon_speed > 0.0 and math.isfinite(self.tendon_speed):
            step = self.tendon_speed * max(float(dt), 0.0)
            delta = target - current
            # land exactly on the target once it is within reach (no round-off residue)
            target = np.where(np.abs(delta) <= step, target, current + np.clip(delta, -step, step))
        self.current[known] = target

    def settled(self, tolerance: float = 1e-12) -> bool:
        known = self.known()
        return bool(np.all(np.abs(self.target[known] - self.current[known]) <= tolerance))


# ------------------------------------------------------------------------------------ stage
class ActuationStage:
    """Validation + ramp for one truss: what actuation_node and sim_node's stage run."""

    def __init__(self, limits: TendonLimits, tendon_speed: float, *, clamp: bool = False) -> None:
        self.limits = limits
        self.clamp = clamp
        self.ramp = SetpointRamp(limits.initial, tendon_speed)
        self._index = limits.index()
        self.accepted = 0
        self.rejected = 0

    def command(self, names: Sequence[str], lengths: Sequence[float]) -> CommandResult:
        """Validate a command; if accepted, its lengths become the named tendons' targets."""
        result = validate_command(names, lengths, self.limits, clamp=self.clamp)
        if not result.accepted:
            self.rejected += 1
            return result
        self.accepted += 1
        for name, value in result.targets.items():
            self.ramp.set_target(self._index[name], value)
        return result

    def seed(self, names: Sequence[str], values: Sequence[float]) -> list[str]:
        """Start values for unknown setpoints (e.g. the simulator's current maximum lengths).

        Unknown names, non-finite values and already known setpoints are ignored; returns the
        names seeded."""
        seeded = []
        for name, value in zip(names, values, strict=False):
            k = self._index.get(str(name))
            v = float(value)
            if k is None or not math.isfinite(v):
                continue
            v = min(max(v, float(self.limits.min_lengths[k])), float(self.limits.max_lengths[k]))
            if self.ramp.seed(k, v):
                seeded.append(str(name))
        return seeded

    def advance(self, dt: float) -> None:
        self.ramp.advance(dt)

    def setpoints(self) -> tuple[list[str], list[float]]:
        """Names and current setpoints (m) of every tendon whose setpoint is known."""
        known = self.ramp.known()
        names = [n for n, k in zip(self.limits.names, known, strict=True) if k]
        return names, [float(v) for v in self.ramp.current[known]]

    def unknown(self) -> list[str]:
        return [n for n, k in zip(self.limits.names, self.ramp.known(), strict=True) if not k]

    def reset(self) -> None:
        self.ramp.reset()


# ------------------------------------------------------------------------ configuration
@dataclass(frozen=True)
class TendonConfig:
    """What the actuation and gait nodes need from a configuration."""

    source: str
    limits: TendonLimits
    gait: GaitPattern | None
    dt: float


def tendon_config_from_scenario(scenario: Scenario) -> TendonConfig:
    return TendonConfig(scenario.source, TendonLimits.from_tendons(scenario.truss.tendons),
                        scenario.gait, scenario.params.dt)


def resolve_config_path(name_or_path: str) -> Path | None:
    """The YAML file behind a configuration name or path; None for a builtin without file."""
    if name_or_path in NAMED:
        return config_dir() / NAMED[name_or_path]
    if name_or_path in ("chain", "ring"):
        return None
    return Path(name_or_path).expanduser()


def load_tendon_config(name_or_path: str) -> TendonConfig:
    """Tendon limits, gait and dt of a configuration (see the module docstring): parsed and
    validated by ``trussbot_core.config.parse_config`` (ConfigError on a bad file), built only
    when a limit defaults to the geometry. Where the YAML gives no ``length`` for a tendon its
    initial setpoint is unknown (NaN in ``limits.initial``)."""
    path = resolve_config_path(name_or_path)
    if path is not None and path.is_file():
        spec = parse_config(load_yaml(path), str(path))
        tendons = spec.stated_tendons()
        if tendons is not None:
            initial_known = all(math.isfinite(t.length) for t in tendons)
            limits = TendonLimits.from_tendons(tendons, initial_known=initial_known)
            return TendonConfig(spec.source, limits, spec.gait, spec.params.dt)
        return tendon_config_from_scenario(build_scenario(spec))
    return tendon_config_from_scenario(load_scenario(name_or_path))
