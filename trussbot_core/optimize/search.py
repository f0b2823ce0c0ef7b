"""The search: CMA-ES (``cma``) over the unit cube of a :class:`ParameterSpace`, plus buildable
moves of tendon attachments, one generation at a time on a Dask client; checkpointed after every
generation so that ``resume`` continues to the same result as an uninterrupted run.

Per generation: CMA-ES asks for λ points (numpy's global generator, which ``cma`` samples from,
is set from and saved into the search state around every ``ask``, so nothing else in the process
perturbs it); for objectives with moves, each candidate takes a random buildable move of the
incumbent layout with probability ``move_rate`` (a seeded generator of its own); all λ are
evaluated in parallel; failed ones score ``INFEASIBLE``; CMA-ES is told the scores; a better
best whose layout differs becomes the incumbent layout. Then ``checkpoint.pkl`` (the pickled
``CMAEvolutionStrategy``, both generators' states, the history, the incumbent), history.csv/json
and best.yaml are rewritten atomically. The last generation evaluates only what is left of the
budget (and is not told: the search ends there).
"""

from __future__ import annotations

import contextlib
import math
import pickle
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..config import load_scenario, load_yaml
from .evaluate import Candidate, Outcome, Problem, evaluate
from .history import Record, plot_convergence, write_atomic, write_history
from .objectives import EvalSettings, get_objective
from .parameters import Layout, ParameterSpace, apply_candidate, layout_changes, layout_of, random_move

#: Score given to a failed evaluation (finite: CMA-ES ranks it last).
INFEASIBLE = 1e6
CHECKPOINT = "checkpoint.pkl"
CHECKPOINT_FORMAT = 1


class SearchError(ValueError):
    """A search cannot start or resume (message says why)."""


@dataclass(frozen=True)
class SearchSettings:
    """Everything that defines a search's result (a resumed run must match it, budget aside)."""

    config: str
    objective: str
    seed: int = 0
    popsize: int | None = None
    sigma0: float = 0.25
    move_rate: float = 0.25
    eval: EvalSettings = field(default_factory=EvalSettings)

    def identity(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class SearchState:
    """What a checkpoint holds."""

    settings: SearchSettings
    space: ParameterSpace
    es: Any
    np_state: Any
    rng: np.random.Generator
    incumbent: Layout | None
    records: list[Record] = field(default_factory=list)
    generation: int = 0

    @property
    def best(self) -> Record | None:
        ok = [r for r in self.records if r.score is not None]
        return min(ok, key=lambda r: (r.score, r.evaluation)) if ok else None


@dataclass
class SearchResult:
    state: SearchState
    best: Record | None
    evaluations: int
    completed: bool
    out: Path


def config_source(config: str) -> Path:
    """The YAML file of ``config`` (a named configuration or a path)."""
    from ..config import CONFIG_DIR, NAMED, ConfigError

    path = CONFIG_DIR / NAMED[config] if config in NAMED else Path(config)
    if not path.is_file():
        raise ConfigError(config, "<file>", "no such file; optimize needs a named configuration with a file (gripper, two-chain, ring, ring-mm-gravity) or a YAML path")
    return path


def make_problem(settings: SearchSettings, space: ParameterSpace | None = None) -> Problem:
    """Load and check the configuration against the objective; the shared evaluation problem."""
    from ..scenarios import experiment_of

    objective = get_objective(settings.objective)
    source = config_source(settings.config)
    data = load_yaml(source)
    scenario = load_scenario(str(source))
    experiment = experiment_of(scenario)
    if experiment != objective.experiment:
        raise SearchError(f"{source}: objective {objective.name!r} needs a {objective.experiment} configuration; this one runs {experiment!r}")
    names = set(scenario.truss.tendon_names)
    need = {"ring": set(), "gripper": {"close", "open"}, "two-chain": {"left", "right"}}[experiment]
    if not need <= names:
        raise SearchError(f"{source}: field 'tendons': objective {objective.name!r} needs tendons {sorted(need)}; found {sorted(names)}")
    return Problem(objective.name, data, str(source), scenario.q0, space or objective.space(scenario), settings.eval, scenario.truss)


def new_state(settings: SearchSettings, space: ParameterSpace, data: dict[str, Any]) -> SearchState:
    import cma

    opts = {"seed": settings.seed + 1, "bounds": [0.0, 1.0], "verbose": -9, "verb_log": 0, "verb_disp": 0, "verb_filenameprefix": "/dev/null/x"}
    if settings.popsize:
        opts["popsize"] = settings.popsize
    saved = np.random.get_state()
    try:
        np.random.seed(settings.seed + 1)
        es = cma.CMAEvolutionStrategy(space.start(), settings.sigma0, opts)
        es.inject([space.start()], force=True)  # the first evaluation is the start point itself
        np_state = np.random.get_state()
    finally:
        np.random.set_state(saved)
    objective = get_objective(settings.objective)
    incumbent = layout_of(data) if objective.moves and data.get("tendons") else None
    return SearchState(settings, space, es, np_state, np.random.default_rng(settings.seed), incumbent)


def save_checkpoint(out: Path, state: SearchState) -> None:
    blob = pickle.dumps({"format": CHECKPOINT_FORMAT, "state": state}, protocol=pickle.HIGHEST_PROTOCOL)
    tmp = out / (CHECKPOINT + ".tmp")
    tmp.write_bytes(blob)
    tmp.replace(out / CHECKPOINT)


def load_checkpoint(out: Path, settings: SearchSettings, space: ParameterSpace) -> SearchState:
    path = out / CHECKPOINT
    if not path.is_file():
        raise SearchError(f"{out}: no {CHECKPOINT} to resume from")
    try:
        blob = pickle.loads(path.read_bytes())
    except Exception as exc:
        raise SearchError(f"{path}: unreadable checkpoint: {exc}") from exc
    if not isinstance(blob, dict) or blob.get("format") != CHECKPOINT_FORMAT:
        raise SearchError(f"{path}: not a checkpoint of this trussbot version")
    state: SearchState = blob["state"]
    mine, theirs = settings.identity(), state.settings.identity()
    differ = [k for k in mine if mine[k] != theirs.get(k)]
    if differ:
        raise SearchError(f"{path}: was written with other settings ({', '.join(f'{k}={theirs.get(k)!r}' for k in differ)}); resume with the same ones")
    if state.space.names != space.names:
        raise SearchError(f"{path}: was written for other parameters ({state.space.names})")
    return state


def best_yaml(problem: Problem, state: SearchState, best: Record) -> str:
    """A configuration file of the best candidate, runnable by ``trussbot simulate``."""
    data = apply_candidate(problem.data, best.params, _layout_from(problem, best.layout), problem.q0)
    s = state.settings
    run = "trussbot simulate best.yaml --out DIR" + (f" --steps {s.eval.steps}" if s.eval.steps else "") + (f" --cycles {s.eval.cycles}" if s.eval.cycles else "")
    lines = [
        f"Written by `trussbot optimize {s.config} --objective {s.objective} --seed {s.seed}` (trussbot_core/optimize).",
        f"Best of {len(state.records)} evaluations: evaluation {best.evaluation} (generation {best.generation}), score {best.score:.6g}.",
        "Searched: " + ", ".join(f"{k} = {v:.6g}" for k, v in best.params.items()) + (f"; layout: {best.layout}" if best.layout else "") + ".",
        "Components: " + ", ".join(f"{k} = {v:.4g}" for k, v in best.components.items()) + ".",
        f"As evaluated: {run}",
    ]
    header = "".join(f"# {line}\n" for line in lines)
    return header + str(yaml.safe_dump(_plain(data), sort_keys=False, default_flow_style=None, width=140))


def _plain(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x


def _layout_from(problem: Problem, changes: str) -> Layout:
    """The layout a record's ``layout`` text describes (changes from the base)."""
    layout = {n: (n, a, b) for n, a, b in layout_of(problem.data)}
    for item in changes.split():
        key, _, value = item.partition("=")
        name, _, end = key.rpartition(".")
        corner = tuple(int(v) for v in value.strip("[]").split(","))
        n, a, b = layout[name]
        layout[name] = (n, corner, b) if end == "a" else (n, a, corner)  # type: ignore[assignment]
    return tuple(layout.values())


def run_search(
    settings: SearchSettings,
    budget: int,
    out: Path,
    client: Any,
    resume: bool = False,
    space: ParameterSpace | None = None,
    stop_after_generations: int | None = None,
    progress: bool = True,
    on_generation: Callable[[SearchState], None] | None = None,
) -> SearchResult:
    """Run (or resume) a search of ``budget`` evaluations in total on ``client``, writing into
    ``out``. ``stop_after_generations`` stops after that many generations of this call (as an
    interruption would: the checkpoint allows ``resume``)."""
    from distributed import as_completed

    problem = make_problem(settings, space)
    out.mkdir(parents=True, exist_ok=True)
    if resume:
        state = load_checkpoint(out, settings, problem.space)
    elif (out / CHECKPOINT).exists():
        raise SearchError(f"{out}: holds a search already ({CHECKPOINT}); pass --resume to continue it or choose a new directory")
    else:
        state = new_state(settings, problem.space, problem.data)
    meta = {"objective": settings.objective, "config": problem.source, "seed": settings.seed, "settings": settings.identity(), "parameters": [asdict(p) for p in problem.space.parameters]}
    # a key of its own (hash=False): with the default content hash, a search resumed on the same
    # client scatters the same key that the interrupted one's ``client.cancel`` is still
    # releasing, and its evaluations then fail on lost data
    shared = client.scatter(problem, broadcast=True, hash=False)
    bar = None
    if progress:
        import sys

        from tqdm import tqdm

        bar = tqdm(total=budget, initial=min(len(state.records), budget), desc=f"optimize {settings.objective}", unit="eval", file=sys.stderr, dynamic_ncols=True)
    generations = 0
    try:
        while len(state.records) < budget and not (state.es.stop() and len(state.records) > 0):
            if stop_after_generations is not None and generations >= stop_after_generations:
                break
            np.random.set_state(state.np_state)
            xs = state.es.ask()
            state.np_state = np.random.get_state()
            if state.generation == 0:  # the injected start, exactly (cma's bound handling moves points at a bound)
                xs[0] = problem.space.start()
            take = min(len(xs), budget - len(state.records))
            layouts: list[Layout | None] = []
            moves: list[str] = []
            for _ in xs:
                layout, what = state.incumbent, ""
                if state.incumbent is not None and state.rng.random() < settings.move_rate:
                    layout, what = random_move(problem.truss, state.incumbent, state.rng)
                layouts.append(layout)
                moves.append(what)
            first = len(state.records)
            futures = [client.submit(evaluate, shared, Candidate(first + k, np.asarray(xs[k]), layouts[k]), pure=False) for k in range(take)]
            outcomes: dict[int, Outcome] = {}
            for fut in as_completed(futures):
                try:
                    o: Outcome = fut.result()
                except Exception as exc:  # a worker died, the task was lost
                    k = futures.index(fut)
                    o = Outcome(first + k, None, {}, " ".join(f"{type(exc).__name__}: {exc}".split()), 0.0, "")
                outcomes[o.index] = o
                if bar is not None:
                    bar.update(1)
            base_layout = layout_of(problem.data) if state.incumbent is not None else None
            for k in range(take):
                o = outcomes[first + k]
                lay = layouts[k]
                layout_text = layout_changes(base_layout, lay) if base_layout is not None and lay is not None else ""
                state.records.append(
                    Record(first + k, state.generation, k, problem.space.from_unit(xs[k]), o.score, o.score if o.score is not None else INFEASIBLE,
                           o.components, layout_text, o.wall_time_s, o.worker, o.error)
                )
            if take == len(xs):
                state.es.tell(xs, [state.records[first + k].penalised_score for k in range(take)])
            gen_best = min(state.records[first:], key=lambda r: r.penalised_score)
            best = state.best
            if best is gen_best and state.incumbent is not None and layouts[gen_best.candidate] != state.incumbent:
                state.incumbent = layouts[gen_best.candidate]
            state.generation += 1
            generations += 1
            _write_outputs(out, problem, state, meta, plot=False)
            save_checkpoint(out, state)
            if bar is not None and state.best is not None:
                bar.set_postfix_str(f"best {state.best.score:.4g}")
            if on_generation is not None:
                on_generation(state)
    finally:
        if bar is not None:
            bar.close()
        with contextlib.suppress(Exception):  # a lost connection must not hide why the loop ended
            client.cancel(shared)
        if state.records:
            _write_outputs(out, problem, state, meta, plot=True)
    return SearchResult(state, state.best, len(state.records), len(state.records) >= budget or bool(state.es.stop()), out)


def _write_outputs(out: Path, problem: Problem, state: SearchState, meta: dict[str, Any], plot: bool) -> None:
    best = state.best
    meta = {**meta, "generations": state.generation, "best": asdict(best) if best else None, "written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    write_history(out, state.records, meta)
    if best is not None:
        write_atomic(out / "best.yaml", best_yaml(problem, state, best))
    if plot:
        plot_convergence(state.records, out / "convergence.png", f"{state.settings.objective}: {state.settings.config}")


def improvement(records: list[Record]) -> tuple[float, float]:
    """(score of the first evaluation (the start point) or inf, best score)."""
    first = records[0].score if records and records[0].score is not None else math.inf
    ok = [r.score for r in records if r.score is not None]
    return float(first), float(min(ok)) if ok else math.inf
