"""One evaluation on a Dask worker, and the Dask client: a LocalCluster by default, else an
existing scheduler.

The problem (:class:`Problem`: base configuration, its vertices, the parameter space, the
objective's name and settings) is scattered to every worker once (``broadcast=True``); each task
then carries only a :class:`Candidate`. A failed evaluation — an exception, SimulationDiverged,
a non-finite score, the per-evaluation deadline — comes back as an :class:`Outcome` with its
error; it never raises.
"""

from __future__ import annotations

import os
import socket
import time
import traceback
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..config import scenario_from_dict
from ..topology import Truss
from .objectives import EvalSettings, get_objective
from .parameters import Layout, ParameterSpace, apply_candidate

#: Environment of every LocalCluster worker process: one BLAS / OpenMP thread (the simulator's
#: linear algebra is small and banded; K workers share the machine's cores).
BLAS_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "VECLIB_MAXIMUM_THREADS": "1", "NUMEXPR_NUM_THREADS": "1"}
#: The only interface the LocalCluster's scheduler, nannies and workers listen on.
LOCAL_HOST = "127.0.0.1"


class EvaluationTimeout(RuntimeError):
    """An evaluation ran past its deadline (checked after every simulation step)."""


@dataclass(frozen=True)
class Problem:
    """What every evaluation shares (scattered once): the parsed base configuration ``data``
    and its ``source``, the base scenario's vertices ``q0`` (m), the space, the objective."""

    objective: str
    data: dict[str, Any]
    source: str
    q0: np.ndarray
    space: ParameterSpace
    settings: EvalSettings
    truss: Truss


@dataclass(frozen=True)
class Candidate:
    """One point to evaluate: unit-cube coordinates ``u`` and the tendon ``layout``."""

    index: int
    u: np.ndarray
    layout: Layout | None


@dataclass
class Outcome:
    """An evaluation's result: ``score`` (None if it failed), ``components``, ``error``."""

    index: int
    score: float | None
    components: dict[str, float] = field(default_factory=dict)
    error: str = ""
    wall_time_s: float = 0.0
    worker: str = ""


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return f"{socket.gethostname()}:{os.getpid()}"


def evaluate(problem: Problem, candidate: Candidate) -> Outcome:
    """Run one candidate (on a worker); every failure becomes ``Outcome.error``."""
    from threadpoolctl import threadpool_limits

    started = time.perf_counter()
    deadline = started + problem.settings.timeout_s
    worker = _worker_name()

    def hook(*_: Any) -> None:
        if time.perf_counter() > deadline:
            raise EvaluationTimeout(f"evaluation exceeded its timeout of {problem.settings.timeout_s:g} s")

    try:
        with threadpool_limits(limits=1, user_api="blas"):
            values = problem.space.from_unit(candidate.u)
            data = apply_candidate(problem.data, values, candidate.layout, problem.q0)
            scenario = scenario_from_dict(data, problem.source)
            score, components = get_objective(problem.objective).score(scenario, problem.settings, hook)
        if not np.isfinite(score):
            raise FloatingPointError(f"non-finite score {score}")
        return Outcome(candidate.index, float(score), components, "", time.perf_counter() - started, worker)
    except Exception as exc:  # recorded and scored infeasible; the search goes on
        last = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
        where = f" ({os.path.basename(last.filename)}:{last.lineno})" if last else ""
        message = " ".join(f"{type(exc).__name__}: {exc}".split())
        return Outcome(candidate.index, None, {}, message + where, time.perf_counter() - started, worker)


@contextmanager
def dask_client(workers: int = 1, scheduler: str | None = None, connect_timeout_s: float = 30.0) -> Iterator[Any]:
    """A ``distributed.Client``: on an existing scheduler at ``scheduler`` (``tcp://host:port``),
    else on a LocalCluster of ``workers`` processes, one thread and one BLAS thread each, every
    socket on 127.0.0.1 and no dashboard (the scheduler's HTTP health/metrics endpoint listens on
    a free 127.0.0.1 port). Closed (with its cluster) on exit."""
    import logging

    from distributed import Client, LocalCluster

    if scheduler is not None:
        client = Client(scheduler, timeout=connect_timeout_s)
        try:
            yield client
        finally:
            client.close()
        return
    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        host=LOCAL_HOST,
        scheduler_port=0,
        dashboard_address=None,  # no dashboard
        worker_dashboard_address=None,
        # the scheduler's small HTTP endpoint (health, metrics) stays up: on loopback, any free port
        scheduler_kwargs={"dashboard_address": f"{LOCAL_HOST}:0"},
        silence_logs=logging.ERROR,
        env=dict(BLAS_ENV),
    )
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()
