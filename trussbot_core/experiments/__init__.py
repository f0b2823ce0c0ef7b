"""The paper's experiments (Section V), one module each, found by name in the registry.

- :mod:`.gripper` — Fig. 5-6, the gripper closing and opening;
- :mod:`.two_chain` — Fig. 7, the 2-DoF truss;
- :mod:`.ring` — Fig. 8-9, the everting ring.

:mod:`.common` holds what they share (the recorded trajectory, the driver, geometric helpers);
:mod:`.registry` the :class:`~.registry.Experiment` record. Adding an experiment is one new
module that calls :func:`~.registry.register`, imported here.
"""

from __future__ import annotations

from . import gripper, ring, two_chain
from .registry import REGISTRY, Experiment, experiment_of, get, register

__all__ = ["REGISTRY", "Experiment", "experiment_of", "get", "gripper", "register", "ring", "two_chain"]
