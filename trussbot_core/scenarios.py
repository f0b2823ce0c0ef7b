"""The experiments' public names in one place, for scripts written against it: they live in
:mod:`trussbot_core.experiments` (one module per experiment, found by name in its registry).
The dispatch helpers below go through that registry.
"""

from __future__ import annotations

from typing import Any

from .config import Scenario
from .experiments.common import Schedule as Schedule
from .experiments.common import StepCallback as StepCallback
from .experiments.common import Trajectory as Trajectory
from .experiments.common import arc_angle as arc_angle
from .experiments.common import bar_frame_2d as bar_frame_2d
from .experiments.common import drive as drive
from .experiments.common import fit_circle as fit_circle
from .experiments.common import line_deviation as line_deviation
from .experiments.common import module_centroids as module_centroids
from .experiments.common import plane_frame as plane_frame
from .experiments.gripper import GRIPPER_CLOSE_LENGTH as GRIPPER_CLOSE_LENGTH
from .experiments.gripper import GRIPPER_OPEN_TRAVEL as GRIPPER_OPEN_TRAVEL
from .experiments.gripper import GRIPPER_POINTS as GRIPPER_POINTS
from .experiments.gripper import GRIPPER_STEPS as GRIPPER_STEPS
from .experiments.gripper import GripperResult as GripperResult
from .experiments.gripper import gripper_image_paths as gripper_image_paths
from .experiments.gripper import gripper_metrics as gripper_metrics
from .experiments.gripper import gripper_path_metrics as gripper_path_metrics
from .experiments.gripper import gripper_schedule as gripper_schedule
from .experiments.gripper import run_gripper as run_gripper
from .experiments.registry import REGISTRY, RunResult
from .experiments.registry import experiment_of as _experiment_of
from .experiments.registry import get as _get
from .experiments.ring import COUPLE_PACE_DRAG as COUPLE_PACE_DRAG
from .experiments.ring import RING_TRACKED_EDGE as RING_TRACKED_EDGE
from .experiments.ring import RingResult as RingResult
from .experiments.ring import all_edge_angle_series as all_edge_angle_series
from .experiments.ring import drive_with_couple as drive_with_couple
from .experiments.ring import edge_angle_series as edge_angle_series
from .experiments.ring import eversion_couple as eversion_couple
from .experiments.ring import meridian_angle as meridian_angle
from .experiments.ring import net_rotation_z as net_rotation_z
from .experiments.ring import per_cycle as per_cycle
from .experiments.ring import ring_metrics as ring_metrics
from .experiments.ring import ring_schedule as ring_schedule
from .experiments.ring import run_ring_gait as run_ring_gait
from .experiments.two_chain import PAPER_TWO_CHAIN as PAPER_TWO_CHAIN
from .experiments.two_chain import SETTLE_QUIET as SETTLE_QUIET
from .experiments.two_chain import SETTLE_TOL as SETTLE_TOL
from .experiments.two_chain import TWO_CHAIN_ACTUATED as TWO_CHAIN_ACTUATED
from .experiments.two_chain import TWO_CHAIN_CHAINS as TWO_CHAIN_CHAINS
from .experiments.two_chain import TWO_CHAIN_PHASE_STEPS as TWO_CHAIN_PHASE_STEPS
from .experiments.two_chain import TWO_CHAIN_RATIO as TWO_CHAIN_RATIO
from .experiments.two_chain import TWO_CHAIN_S_CURVE_LEFT as TWO_CHAIN_S_CURVE_LEFT
from .experiments.two_chain import TWO_CHAIN_SETTLE_STEPS as TWO_CHAIN_SETTLE_STEPS
from .experiments.two_chain import TwoChainResult as TwoChainResult
from .experiments.two_chain import chain_bend as chain_bend
from .experiments.two_chain import chain_length as chain_length
from .experiments.two_chain import contraction_pct as contraction_pct
from .experiments.two_chain import curve_of as curve_of
from .experiments.two_chain import run_two_chain as run_two_chain
from .experiments.two_chain import run_two_chain_shapes as run_two_chain_shapes
from .experiments.two_chain import settle as settle
from .experiments.two_chain import skeleton_points as skeleton_points
from .experiments.two_chain import two_chain_metrics as two_chain_metrics
from .experiments.two_chain import two_chain_phase_steps as two_chain_phase_steps
from .experiments.two_chain import two_chain_schedule as two_chain_schedule

#: The registered experiments' names.
EXPERIMENTS = tuple(REGISTRY)


def experiment_of(scenario: Scenario) -> str:
    """The name of the experiment a scenario runs (``experiments.experiment_of``)."""
    return _experiment_of(scenario).name


def metrics_for(experiment: str, scenario: Scenario, traj: Trajectory) -> dict[str, Any]:
    """Metrics of a (possibly partial) trajectory of ``experiment``."""
    return _get(experiment).metrics(scenario, traj)


def run_experiment(
    experiment: str,
    scenario: Scenario,
    steps: int | None = None,
    cycles: int | None = None,
    trajectory: Trajectory | None = None,
    on_step: StepCallback | None = None,
) -> RunResult:
    """Run the registered ``experiment`` on ``scenario``."""
    return _get(experiment).run(scenario, steps, cycles, trajectory, on_step)


def total_steps(experiment: str, scenario: Scenario, steps: int | None, cycles: int | None) -> int:
    """Number of steps :func:`run_experiment` will take at most (for progress bars)."""
    return _get(experiment).total_steps(scenario, steps, cycles)
