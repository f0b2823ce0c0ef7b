"""Model parameters in SI units, with the paper's values as defaults.

The paper (Section V) gives edge stiffness 100, joint stiffness 0.14, tendon stiffness 50,
γ_β 1.0, γ_n 0.7, μ 0.15 and dt 0.05 s without units. The reading that makes them mutually
sensible (notes/ring-eversion-and-units.md) is kg, N, mm: stiffnesses in N/mm, forces in N.
Converted to SI: k_edge = 1e5 N/m, k_joint = 140 N/m, γ_t = 5e4 N/m (a tendon is a stiff
one-sided spring, i.e. the gain of the servo's length control), γ_β = 1 N, γ_n = 0.7 N.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any

#: Factor from the paper's stiffness unit (N/mm) to SI (N/m).
N_PER_MM = 1000.0


@dataclass(frozen=True)
class ModelParams:
    """Every physical and numerical constant of the model, SI.

    Attributes (unit): k_edge, k_joint, gamma_t (N/m); gamma_beta, gamma_n (N); mu (1);
    gravity (m/s²); dt (s); drag (N·s/m per vertex, the viscous regularisation of the step,
    see integrator); max_step (m, largest vertex displacement per step);
    collision_d_min/d_max and ground_d_min/d_max (m, barrier ranges); ground_height (m).
    """

    k_edge: float = 100.0 * N_PER_MM
    k_joint: float = 0.14 * N_PER_MM
    gamma_t: float = 50.0 * N_PER_MM
    gamma_beta: float = 1.0
    gamma_n: float = 0.7
    mu: float = 0.15
    gravity: float = 9.81
    dt: float = 0.05
    drag: float = 2.0
    max_step: float = 2e-3
    collision_d_min: float = 0.0
    collision_d_max: float = 2e-3
    ground_d_min: float = 0.0
    ground_d_max: float = 2e-3
    ground_height: float = 0.0
    ground: bool = True
    self_collision: bool = True
    friction: bool = True

    def with_overrides(self, **values: Any) -> ModelParams:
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
    "collision_d_min": (0.0, 1.0, True),
    "collision_d_max": (0.0, 1.0, False),
    "ground_d_min": (0.0, 1.0, True),
    "ground_d_max": (0.0, 1.0, False),
    "ground_height": (None, None, True),
}

PARAM_NAMES = tuple(f.name for f in fields(ModelParams))
BOOL_PARAMS = tuple(f.name for f in fields(ModelParams) if f.type in ("bool", bool))
