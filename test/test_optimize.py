"""trussbot optimize: a LocalCluster of 2 processes (on 127.0.0.1) improves a poor start of the
gripper-opening objective (a real, short gripper simulation), resume == uninterrupted, a diverging
evaluation does not stop the search, the CLI's validation errors."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import cloudpickle
import numpy as np
import pytest

from trussbot_core import cli
from trussbot_core.config import load_scenario
from trussbot_core.optimize import objectives
from trussbot_core.optimize.evaluate import dask_client
from trussbot_core.optimize.parameters import ParameterSpace
from trussbot_core.optimize.search import SearchSettings, run_search

#: Gripper steps per evaluation: a short close/open cycle (about 0.5 s per evaluation on an idle core).
STEPS = 24
SETTINGS = SearchSettings(config="gripper", objective="gripper-opening", seed=3, popsize=4, eval=objectives.EvalSettings(steps=STEPS, timeout_s=120.0))


@pytest.fixture(scope="module")
def client() -> Iterator[Any]:
    with dask_client(workers=2) as c:
        yield c


@pytest.fixture(scope="module")
def poor_space() -> ParameterSpace:
    """The gripper space started where the closing tendon may hardly wind (min_length near its
    rest length): a small stroke."""
    space = objectives.gripper_space(load_scenario("gripper"))
    close = space.parameters[0]
    assert close.name == "tendons.close.min_length"
    return ParameterSpace((replace(close, start=close.lower + 0.9 * (close.upper - close.lower)), *space.parameters[1:]))


@pytest.fixture(scope="module")
def uninterrupted(client: Any, poor_space: ParameterSpace, tmp_path_factory: pytest.TempPathFactory) -> Any:
    return run_search(SETTINGS, 8, tmp_path_factory.mktemp("full"), client, space=poor_space, progress=False)


def test_cluster_is_local(client: Any) -> None:
    info = client.scheduler_info()
    addresses = [info["address"], *info["workers"]]
    assert len(info["workers"]) == 2
    assert all(a.startswith("tcp://127.0.0.1:") for a in addresses), addresses


def test_improves_a_poor_start(uninterrupted: Any) -> None:
    records = uninterrupted.state.records
    assert len(records) == 8 and all(r.score is not None for r in records), [r.error for r in records]
    start, best = records[0], uninterrupted.best
    assert start.evaluation == 0 and start.generation == 0
    assert start.params == pytest.approx({p.name: p.start for p in uninterrupted.state.space.parameters})  # the poor start itself
    assert best.score < start.score - 2.0, (start.score, best.score)  # stroke in mm, negated
    assert len({r.worker for r in records}) == 2  # both workers evaluated
    out = uninterrupted.out
    for name in ("best.yaml", "history.csv", "history.json", "convergence.png", "checkpoint.pkl"):
        assert (out / name).is_file(), name
    again = load_scenario(str(out / "best.yaml"))  # runnable by trussbot simulate: a valid configuration
    close = next(t for t in again.truss.tendons if t.name == "close")
    assert close.min_length == pytest.approx(best.params["tendons.close.min_length"])
    assert len((out / "history.csv").read_text().splitlines()) == 9


def test_each_search_scatters_its_problem_under_a_key_of_its_own(client: Any, poor_space: ParameterSpace, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """An interrupted search cancels its scattered problem as it ends; the search resumed on the
    same client must not get that key back (by content hash it would, and a cancel still being
    processed then lost its evaluations' input: CI saw generation 1 come back without scores)."""
    keys: list[str] = []
    scatter = client.scatter

    def recording(*args: Any, **kwargs: Any) -> Any:
        future = scatter(*args, **kwargs)
        keys.append(future.key)
        return future

    monkeypatch.setattr(client, "scatter", recording)
    run_search(SETTINGS, 8, tmp_path, client, space=poor_space, progress=False, stop_after_generations=1)
    resumed = run_search(SETTINGS, 8, tmp_path, client, space=poor_space, progress=False, resume=True)
    assert len(keys) == 2 and keys[0] != keys[1], keys
    assert all(r.score is not None for r in resumed.state.records), [r.error for r in resumed.state.records]


def test_resume_after_interrupt_is_identical(client: Any, poor_space: ParameterSpace, uninterrupted: Any, tmp_path: Path) -> None:
    part = run_search(SETTINGS, 8, tmp_path, client, space=poor_space, progress=False, stop_after_generations=1)
    assert len(part.state.records) == 4 and not part.completed
    resumed = run_search(SETTINGS, 8, tmp_path, client, space=poor_space, progress=False, resume=True)
    a = [(r.generation, r.params, r.score, r.layout) for r in uninterrupted.state.records]
    b = [(r.generation, r.params, r.score, r.layout) for r in resumed.state.records]
    assert a == b
    assert resumed.best.evaluation == uninterrupted.best.evaluation and resumed.best.score == uninterrupted.best.score
    assert np.array_equal(resumed.state.es.mean, uninterrupted.state.es.mean)


#: A candidate whose closing tendon may not wind below this (m) diverges (injected, below).
DIVERGE_ABOVE = 0.042


def _inject_divergence() -> None:
    """On a worker: a gripper run whose closing tendon's min_length exceeds DIVERGE_ABOVE stops
    after 5 steps as diverged (what ``run_gripper`` returns on SimulationDiverged)."""
    from trussbot_core import scenarios

    real = scenarios.run_gripper

    def run(scenario: Any, steps: Any = None, cycles: int = 1, trajectory: Any = None, on_step: Any = None, **kw: Any) -> Any:
        close = next(t for t in scenario.truss.tendons if t.name == "close")
        if close.min_length <= DIVERGE_ABOVE:
            return real(scenario, steps=steps, cycles=cycles, trajectory=trajectory, on_step=on_step, **kw)
        result = real(scenario, steps=5, on_step=on_step)
        result.completed, result.reason = False, "SimulationDiverged: step 5: injected: a joint opened"
        return result

    scenarios._real_run_gripper = real  # type: ignore[attr-defined]
    scenarios.run_gripper = run  # type: ignore[assignment]


def _restore() -> None:
    from trussbot_core import scenarios

    scenarios.run_gripper = scenarios._real_run_gripper  # type: ignore[attr-defined]


def test_diverging_evaluations_do_not_stop_the_search(client: Any, tmp_path: Path) -> None:
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    client.run(_inject_divergence)
    try:
        result = run_search(replace(SETTINGS, seed=5), 8, tmp_path, client, progress=False)
    finally:
        client.run(_restore)
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    records = result.state.records
    failed = [r for r in records if r.score is None]
    assert len(records) == 8 and result.completed
    assert failed and len(failed) < len(records), [r.params for r in records]
    assert all("SimulationDiverged" in r.error and r.penalised_score == 1e6 for r in failed)
    assert all(r.params["tendons.close.min_length"] > DIVERGE_ABOVE for r in failed)
    assert result.best is not None and result.best.params["tendons.close.min_length"] <= DIVERGE_ABOVE
    assert "failed" in (tmp_path / "history.json").read_text() or (tmp_path / "history.json").is_file()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["gripper", "--objective", "nope", "--budget", "4", "--out", "{tmp}"], "invalid choice"),
        (["gripper", "--objective", "gripper-opening", "--budget", "0", "--out", "{tmp}"], "--budget: must be a positive integer"),
        (["gripper", "--objective", "gripper-opening", "--budget", "4", "--out", "{tmp}", "--workers", "0"], "--workers: must be a positive integer"),
        (["gripper", "--objective", "gripper-opening", "--budget", "4", "--out", "{tmp}", "--scheduler", "localhost"], "tcp://HOST:8786"),
        (["gripper", "--objective", "gripper-opening", "--budget", "4", "--out", "{tmp}", "--scheduler", "tcp://127.0.0.1:1", "--workers", "2"], "with --scheduler"),
        (["gripper", "--objective", "gripper-opening", "--budget", "4", "--out", "{tmp}", "--seed", "-1"], "--seed: must be an integer >= 0"),
        (["gripper", "--objective", "gripper-opening", "--budget", "4", "--out", "{tmp}", "--sigma0", "2"], "--sigma0: must be in (0, 1]"),
        (["nosuch.yaml", "--objective", "gripper-opening", "--budget", "4", "--out", "{tmp}"], "nosuch.yaml: field '<file>': no such file"),
        (["gripper", "--objective", "ring-twist", "--budget", "4", "--out", "{tmp}"], "needs a ring configuration"),
        (["gripper", "--objective", "gripper-opening", "--budget", "4", "--out", "{tmp}", "--resume"], "holds no checkpoint.pkl"),
    ],
)
def test_cli_validation(argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = cli.main(["optimize", *[a.replace("{tmp}", str(tmp_path / "out")) for a in argv]])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("trussbot: error: optimize") and message in err, err
    assert "Traceback" not in err


def test_cli_refuses_to_overwrite_a_search(uninterrupted: Any, capsys: pytest.CaptureFixture[str]) -> None:
    code = cli.main(["optimize", "gripper", "--objective", "gripper-opening", "--budget", "4", "--out", str(uninterrupted.out)])
    assert code == 2 and "--resume" in capsys.readouterr().err
