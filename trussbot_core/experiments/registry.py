"""The experiment registry: each experiment is one module that registers one :class:`Experiment`
(how to run it, its metrics, its step count, its figures and summary lines); the command line
and the reproduce/optimize tools look experiments up here by name.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from ..config import Scenario
from .common import StepCallback, Trajectory


class RunResult(Protocol):
    """What every experiment's run returns."""

    @property
    def completed(self) -> bool: ...

    @property
    def reason(self) -> str: ...

    @property
    def trajectory(self) -> Trajectory: ...


class Runner(Protocol):
    def __call__(
        self, scenario: Scenario, steps: int | None, cycles: int | None, trajectory: Trajectory | None, on_step: StepCallback | None
    ) -> RunResult: ...


@dataclass(frozen=True)
class Experiment:
    """One experiment of the paper.

    ``recognises(scenario)``: whether a configuration without ``experiment:`` is this one;
    ``run(scenario, steps, cycles, trajectory, on_step)``; ``metrics(scenario, trajectory)``
    of a (possibly partial) trajectory; ``total_steps(scenario, steps, cycles)``: the most
    steps a run takes; ``summary_extra(scenario)``: fields summary.json adds (e.g. the paper's
    values); ``plots(scenario, trajectory, metrics, out)``: the figures written to directory
    ``out``; ``summary_lines(summary)``: what the command line prints of a summary."""

    name: str
    recognises: Callable[[Scenario], bool]
    run: Runner
    metrics: Callable[[Scenario, Trajectory], dict[str, Any]]
    total_steps: Callable[[Scenario, int | None, int | None], int]
    summary_extra: Callable[[Scenario], dict[str, Any]]
    plots: Callable[[Scenario, Trajectory, dict[str, Any], Path], list[Path]]
    summary_lines: Callable[[dict[str, Any]], list[str]]


#: name → experiment, in registration order (the order :func:`experiment_of` guesses in).
REGISTRY: dict[str, Experiment] = {}


def register(experiment: Experiment) -> Experiment:
    """Add ``experiment`` to the registry (its module does this on import)."""
    if experiment.name in REGISTRY:
        raise ValueError(f"experiment {experiment.name!r} is registered twice")
    REGISTRY[experiment.name] = experiment
    return experiment


def get(name: str) -> Experiment:
    """The registered experiment ``name``; ValueError naming the known ones."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown experiment {name!r}; known: {tuple(REGISTRY)}") from None


def experiment_of(scenario: Scenario) -> Experiment:
    """Which experiment a scenario runs: its ``experiment`` field, else the first registered
    experiment that recognises it (from its gait / tendon names)."""
    if scenario.experiment:
        return get(scenario.experiment)
    for experiment in REGISTRY.values():
        if experiment.recognises(scenario):
            return experiment
    raise ValueError(f"{scenario.source}: cannot tell which experiment to run; set 'experiment: {'|'.join(REGISTRY)}'")
