"""Model parameters in SI units, with the paper's values as defaults.

The paper (Section V) gives edge stiffness 100, joint stiffness 0.14, tendon stiffness 50,
γ_β 1.0, γ_n 0.7, μ 0.15 and dt 0.05 s without units. The reading that makes them mutually
sensible (docs/geometry.md, "Units") is kg, N, mm: stiffnesses in N/mm, forces in N.
Converted to SI: k_edge = 1e5 N/m, k_joint = 140 N/m, γ_t = 5e4 N/m (a tendon is a stiff
one-sided spring, i.e. the gain of the servo's length control), γ_β = 1 N, γ_n = 0.7 N.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import asdict, dataclass, fields, replace
from numbers import Integral, Real
from typing import Any

#: Factor from the paper's stiffness unit (N/mm) to SI (N/m).
N_PER_MM = 1000.0

#: Radius of the hardware's tendon spools (Section IV: 6.3 mm diameter), m.
SPOOL_RADIUS = 0.5 * 6.3e-3
#: The Turnigy TGY-1370A's no-load speed as its vendor lists it: 60° in 0.08 s (4.8 V), rad/s.
TGY_1370A_SPEED = math.radians(60.0) / 0.08
#: Fastest tendon winding of the hardware: servo speed × spool radius ≈ 0.041 m/s (m/s).
TGY_1370A_TENDON_SPEED = TGY_1370A_SPEED * SPOOL_RADIUS
#: The TGY-1370A's stall torque as its vendor lists it (0.8 kg·cm at 4.8 V; the paper gives none), N·m.
TGY_1370A_STALL_TORQUE = 0.8 * 9.80665 * 1e-2
#: Largest tendon tension the servo holds: stall torque / spool radius ≈ 24.9 N.
TGY_1370A_MAX_TENSION = TGY_1370A_STALL_TORQUE / SPOOL_RADIUS
#: Radius of the hardware's 1/8" steel bars, m.
BAR_RADIUS = 0.5 * 0.125 * 25.4e-3


@dataclass(frozen=True)
class ModelParams:
    """Every physical and numerical constant of the model, SI.

    Attributes (unit): k_edge, k_joint, gamma_t (N/m); gamma_beta, gamma_n (N); mu (1);
    gravity (m/s²); dt (s); drag (N·s/m per vertex, a small viscous regulariser of the step,
    see integrator); max_step (m, largest vertex displacement per Newton iteration: the trust
    region); newton_tol (m, the step is converged when a Newton update moves no vertex farther);
    newton_max_iter (iterations per step at most); predictor (the Newton loop's first iterate:
    "linear", every module moved on by the last step's rigid motion, or "quadratic", by the
    last two steps' motions extrapolated to second order, else the linear one; see
    integrator); friction_stick (when a sliding ground contact's stick branch enters the Newton
    move: "retry", only after the plain move failed its line search, or "every_move"; see
    integrator); chord_moves (at most this many moves at a step's start solved with the last
    step's factorization, each kept only if it meets Armijo's condition at its full length,
    before the Newton loop; 0 = none; see integrator); tendon_speed (m/s, the fastest a servo
    winds or pays out a tendon: commanded lengths ramp at this speed);
    collision_d_min/d_max and ground_d_min/d_max (m, barrier ranges); ground_height (m);
    collision_direction ("contact": the contact normal at the closest points, the gradient of
    the gap; "centroid": the paper's eq. 8 along the centroid axis; see collision);
    k_torsion (N·m/rad per connection: a rotational spring on the change of the joined modules'
    relative orientation, torsion.py; 0 = the paper's ball joints).

    Hardware options (issue 16, docs/ring-weight.md; each off by default): joint_preload (N,
    the rubber band's tension when the joint is closed, 0 = the plain joint spring) and
    joint_closure (m, the length over which the closed joint's contact gives: its stiffness is
    joint_preload / joint_closure; see ``joints``); tendon_max_tension (N, the servo's stall
    torque / spool radius, 0 = unlimited; see ``forces.tendon_forces``); collision_shape
    ("solid" tetrahedra, or "frame": capsules of frame_bar_radius along the six edges and of
    frame_corner_radius along frame_corner_length of each edge from every corner, m).
    """

    k_edge: float = 100.0 * N_PER_MM
    k_joint: float = 0.14 * N_PER_MM
    gamma_t: float = 50.0 * N_PER_MM
    gamma_beta: float = 1.0
    gamma_n: float = 0.7
    mu: float = 0.15
    gravity: float = 9.81
    dt: float = 0.05
    drag: float = 1e-3
    max_step: float = 2e-3
    newton_tol: float = 1e-7
    newton_max_iter: int = 30
    predictor: str = "linear"
    friction_stick: str = "retry"
    chord_moves: int = 0
    tendon_speed: float = TGY_1370A_TENDON_SPEED
    collision_d_min: float = 0.0
    collision_d_max: float = 2e-3
    ground_d_min: float = 0.0
    ground_d_max: float = 2e-3
    ground_height: float = 0.0
    collision_direction: str = "contact"
    k_torsion: float = 0.0
    joint_preload: float = 0.0
    joint_closure: float = 1e-4
    tendon_max_tension: float = 0.0
    collision_shape: str = "solid"
    frame_bar_radius: float = BAR_RADIUS
    frame_corner_radius: float = 3.5e-3
    frame_corner_length: float = 11.3e-3
    ground: bool = True
    self_collision: bool = True
    friction: bool = True

    def __post_init__(self) -> None:
        """Every field checked against its type and ``PARAM_RANGES`` / ``CHOICE_PARAMS``:
        ``ParamError`` names the first that is wrong (so no bad value reaches a simulation)."""
        for name in PARAM_NAMES:
            check_param(name, getattr(self, name))
        if not self.collision_d_max > self.collision_d_min:
            raise ParamError("collision_d_max", f"must exceed collision_d_min ({self.collision_d_min}), got {self.collision_d_max}")
        if not self.ground_d_max > self.ground_d_min:
            raise ParamError("ground_d_max", f"must exceed ground_d_min ({self.ground_d_min}), got {self.ground_d_max}")

    def with_overrides(self, **values: Any) -> ModelParams:
        """A copy with ``values`` replaced (validated; unknown names raise ``ParamError``)."""
        unknown = sorted(set(values) - set(PARAM_NAMES))
        if unknown:
            raise ParamError(unknown[0], f"is not a model parameter; known: {', '.join(PARAM_NAMES)}")
        return replace(self, **values)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


#: name → (lower bound, upper bound, inclusive lower?) for validation; None = unbounded.
PARAM_RANGES: dict[str, tuple[float | None, float | None, bool]] = {
    "k_edge": (0.0, None, False),
    "k_joint": (0.0, None, False),
    "gamma_t": (0.0, None, False),
    "gamma_beta": (0.0, None, True),
    "gamma_n": (0.0, None, True),
    "mu": (0.0, 10.0, True),
    "gravity": (0.0, 100.0, True),
    "dt": (0.0, 10.0, False),
    "drag": (0.0, None, False),
    "max_step": (0.0, 1.0, False),
    "newton_tol": (0.0, 1.0, False),
    "newton_max_iter": (1, 10000, True),
    "chord_moves": (0, 100, True),
    "tendon_speed": (0.0, 1e3, False),
    "collision_d_min": (0.0, 1.0, True),
    "collision_d_max": (0.0, 1.0, False),
    "ground_d_min": (0.0, 1.0, True),
    "ground_d_max": (0.0, 1.0, False),
    "ground_height": (None, None, True),
    "k_torsion": (0.0, None, True),
    "joint_preload": (0.0, 1e3, True),
    "joint_closure": (1e-7, 1e-2, True),
    "tendon_max_tension": (0.0, 1e4, True),
    "frame_bar_radius": (0.0, 0.05, False),
    "frame_corner_radius": (0.0, 0.05, True),
    "frame_corner_length": (0.0, 0.5, True),
}

PARAM_NAMES = tuple(f.name for f in fields(ModelParams))
BOOL_PARAMS = tuple(f.name for f in fields(ModelParams) if f.type in ("bool", bool))
INT_PARAMS = tuple(f.name for f in fields(ModelParams) if f.type in ("int", int))
#: name → allowed values of the string parameters.
CHOICE_PARAMS: dict[str, tuple[str, ...]] = {
    "collision_direction": ("contact", "centroid", "witness"),
    "collision_shape": ("solid", "frame"),
    "predictor": ("linear", "quadratic"),
    "friction_stick": ("retry", "every_move"),
}


class ParamError(ValueError):
    """A model parameter outside its type or range: ``name`` and what is wrong."""

    def __init__(self, name: str, problem: str) -> None:
        super().__init__(f"{name}: {problem}")
        self.name = name
        self.problem = problem


def check_param(name: str, value: Any) -> None:
    """Raise ``ParamError`` unless ``value`` is a valid ``name``: a bool for the switches, one of
    ``CHOICE_PARAMS`` for the choices, an integer or a finite real within ``PARAM_RANGES``."""
    if name in BOOL_PARAMS:
        if not isinstance(value, bool):
            raise ParamError(name, f"must be true or false, got {value!r}")
        return
    if name in CHOICE_PARAMS:
        if value not in CHOICE_PARAMS[name]:
            raise ParamError(name, f"must be one of {list(CHOICE_PARAMS[name])}, got {value!r}")
        return
    if isinstance(value, bool) or not isinstance(value, Integral if name in INT_PARAMS else Real):
        kind = "an integer" if name in INT_PARAMS else "a number"
        raise ParamError(name, f"must be {kind}, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ParamError(name, f"must be finite, got {value!r}")
    lo, hi, lo_inclusive = PARAM_RANGES.get(name, (None, None, True))
    if lo is not None and (v < lo or (v == lo and not lo_inclusive)):
        raise ParamError(name, f"must be {'≥' if lo_inclusive else '>'} {lo}, got {value!r}")
    if hi is not None and v > hi:
        raise ParamError(name, f"must be ≤ {hi}, got {value!r}")


def parse_setting(text: str) -> tuple[str, Any]:
    """``NAME=VALUE`` (a command line's model parameter) → (name, value typed as the parameter
    is), checked as a configuration's ``params:`` entry would be: ``ParamError`` naming the
    parameter, ``ValueError`` for text that is not NAME=VALUE of a parameter."""
    name, sep, value = text.partition("=")
    if not sep or name not in PARAM_NAMES:
        raise ValueError(f"expected NAME=VALUE with NAME one of the model parameters ({', '.join(PARAM_NAMES)})")
    typed: Any
    if name in BOOL_PARAMS:
        if value.lower() not in ("1", "true", "yes", "0", "false", "no"):
            raise ParamError(name, f"must be true or false, got {value!r}")
        typed = value.lower() in ("1", "true", "yes")
    elif name in CHOICE_PARAMS:
        typed = value
    elif name in INT_PARAMS:
        typed = int(value)
    else:
        typed = float(value)
    check_param(name, typed)
    return name, typed


def setting_argument(text: str) -> tuple[str, Any]:
    """:func:`parse_setting` as an argparse ``type``: bad text is an argparse error naming it."""
    try:
        return parse_setting(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"{text!r}: {error}") from None
