"""``trussbot simulate``: run one of the paper's experiments and write its record.

::

    trussbot simulate {gripper,two-chain,ring,PATH.yaml} [--cycles K] [--steps S] --out DIR
                      [--bag DIR] [--no-plots] [--no-progress] [--animate FILE.gif|FILE.mp4]

``DIR`` receives

- ``summary.json`` — ``experiment``, ``config``, ``steps`` (simulated), ``steps_planned``,
  ``wall_time_s``, ``completed`` and ``reason`` (why it stopped early, else ""), and the
  experiment's metrics (trussbot_core/experiments/): ring ``twist_per_cycle_deg`` (list),
  ``mean_twist_per_cycle_deg``, ``centroid_drift_m``, ``net_rotation_deg``; gripper
  ``B_arc_radius_m``, ``B_arc_spread_m``, ``E_arc_radius_m``, ``E_arc_spread_m`` (closing stroke;
  ``open_stroke`` the same for re-opening), ``B_centre_to_C_m``, ``E_centre_to_D_m``,
  ``A_straightness``, ``F_straightness``; two-chain ``right_contraction_pct`` and
  ``left_contraction_pct`` (phase name → %), ``shapes``. It is written when the run starts,
  refreshed every ``CHECKPOINT_S`` seconds, and finally in a ``finally`` block, so an interrupted
  run (Ctrl-C, SIGTERM) or a diverged one still leaves a readable summary with
  ``"completed": false``.
- ``trajectory.npz`` — ``q`` (S, V, 3) m (sample 0 = start, then one per step), ``times`` (S,)
  s, ``tendon_lengths`` / ``tendon_max_lengths`` (S, T) m, ``tendon_names``, ``phases``;
  checkpointed with the summary and rewritten at the end.
- PNG figures like the paper's: ``gripper_paths.png`` (Fig. 6), ``two_chain_lengths.png``
  (Fig. 7), ``ring_twist.png`` (Fig. 9), and ``snapshots.png``.

``--animate FILE`` writes an animation of the run (``animate.py``: GIF, or MP4 where ffmpeg is
present; ~40 frames spread over the run) after it ends, also after an interrupted run.
``--bag DIR`` also streams the run into a rosbag2 (MCAP) at DIR through the ``rosbag2`` run recorder that trussbot_ros provides (``plugins``).
Exit codes: 0 completed, 1 stopped early (diverged or interrupted; outputs written), 2 usage
or configuration errors.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from . import experiments
from .config import ConfigError, Scenario, load_scenario
from .experiments.common import Trajectory
from .plugins import RUN_RECORDERS, PluginMissing, load_plugin

#: Seconds between summary/trajectory checkpoints during a run.
CHECKPOINT_S = 10.0
#: Metric fields kept out of summary.json (per-sample series; they are in trajectory.npz or
#: reproducible from it).
_SERIES_KEYS = ("tracked_angle_deg", "chain_lengths_m")


class Interrupted(Exception):
    """Raised between two steps of a run after SIGTERM (and mapped from KeyboardInterrupt)."""


def add_simulate_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Declare ``simulate`` on an argparse ``subparsers`` object; sets ``func=run_simulate``."""
    p: argparse.ArgumentParser = subparsers.add_parser("simulate", help="run the gripper, 2-DoF truss or ring experiment; write summary, trajectory, figures")
    p.add_argument("config", metavar="CONFIG", help="gripper | two-chain | ring | PATH.yaml (with 'experiment:' or a gait)")
    p.add_argument("--cycles", type=positive_int, default=None, metavar="K", help="actuation cycles (ring default 5, gripper 1)")
    p.add_argument("--steps", type=positive_int, default=None, metavar="S", help="total simulation steps (overrides --cycles)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created)")
    p.add_argument("--bag", default=None, metavar="DIR", help="also write a rosbag2 (MCAP) of the run to DIR (must not exist)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--animate", default=None, metavar="FILE", help="also write an animation of the run: FILE.gif, or FILE.mp4 (needs ffmpeg)")
    p.set_defaults(func=run_simulate)
    return p


def positive_int(text: str) -> int:
    """argparse type: an integer ≥ 1 (shared by every ``trussbot`` subcommand)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return value


def usage_error(command: str, message: object) -> int:
    """Print ``trussbot: error: COMMAND: MESSAGE`` on one line to stderr; returns exit code 2
    (shared by every ``trussbot`` subcommand)."""
    sys.stderr.write(f"trussbot: error: {command}: {' '.join(str(message).split())}\n")
    return 2


def output_dir_problem(out: Path) -> str | None:
    """Create the output directory ``out`` (with parents) and return what keeps a run from
    writing there ("cannot create: …", "not writable"), or None (shared by every ``trussbot``
    subcommand that writes a run)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return f"cannot create: {exc.strerror or exc}"
    return None if os.access(out, os.W_OK) else "not writable"


def _usage_error(message: str) -> int:
    return usage_error("simulate", message)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    return str(obj)


def _write_atomic(path: Path, write: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    os.replace(tmp, path)


def _finite(obj: Any) -> Any:
    """Replace non-finite floats by None so summary.json is strict JSON."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


class RunRecord:
    """Writes summary.json / trajectory.npz / figures of one run into ``out``."""

    def __init__(self, out: Path, experiment: str, scenario: Scenario, planned: int, traj: Trajectory) -> None:
        self.out = out
        self.experiment = experiment
        self.scenario = scenario
        self.planned = planned
        self.traj = traj
        self.t0 = time.perf_counter()
        self.completed = False
        self.reason = "running"
        self.last_checkpoint = time.perf_counter()
        #: per step: Newton iterations, final update (m), converged, chord moves
        self.newton: list[tuple[int, float, bool, int]] = []

    def add_step(self, info: Any) -> None:
        """Record one step's Newton statistics (a ``StepInfo``)."""
        self.newton.append((info.iterations, info.residual, info.converged, info.chord_moves))

    def newton_summary(self) -> dict[str, Any]:
        """Iterations per step (mean, max), chord moves per step (mean), the largest final update
        (m) and the unconverged steps."""
        if not self.newton:
            return {"steps": 0}
        its = np.array([n[0] for n in self.newton])
        res = np.array([n[1] for n in self.newton])
        return {
            "iterations_mean": float(its.mean()),
            "iterations_max": int(its.max()),
            "chord_moves_mean": float(np.mean([n[3] for n in self.newton])),
            "final_update_max_m": float(res.max()),
            "final_update_median_m": float(np.median(res)),
            "unconverged_steps": int(sum(not n[2] for n in self.newton)),
            "tolerance_m": self.scenario.params.newton_tol,
            "max_iterations": self.scenario.params.newton_max_iter,
        }

    def summary(self, with_metrics: bool = True) -> dict[str, Any]:
        data: dict[str, Any] = {
            "experiment": self.experiment,
            "config": self.scenario.source,
            "steps": self.traj.steps,
            "steps_planned": self.planned,
            "wall_time_s": time.perf_counter() - self.t0,
            "completed": self.completed,
            "reason": self.reason,
            "dt_s": self.scenario.params.dt,
            "simulated_time_s": self.traj.times[-1] if self.traj.times else 0.0,
            "params": self.scenario.params.as_dict(),
            "newton": self.newton_summary(),
        }
        data.update(experiments.get(self.experiment).summary_extra(self.scenario))
        if with_metrics and len(self.traj) > 0:
            try:
                metrics = experiments.get(self.experiment).metrics(self.scenario, self.traj)
            except Exception as exc:  # a partial record must never lose the summary
                metrics = {"metrics_error": f"{type(exc).__name__}: {exc}"}
            for key in _SERIES_KEYS:
                metrics.pop(key, None)
            data.update(metrics)
        return data

    def write_summary(self, with_metrics: bool = True) -> dict[str, Any]:
        data: dict[str, Any] = _finite(self.summary(with_metrics))
        _write_atomic(self.out / "summary.json", lambda p: p.write_text(json.dumps(data, indent=1, default=_json_default) + "\n"))
        return data

    def write_trajectory(self) -> None:
        arrays = self.traj.arrays()
        # np.savez appends .npz to names without it: write to a .npz temp name
        tmp = self.out / "trajectory.tmp.npz"
        np.savez_compressed(tmp, **arrays)  # type: ignore[arg-type]
        os.replace(tmp, self.out / "trajectory.npz")

    def checkpoint(self, force: bool = False) -> None:
        now = time.perf_counter()
        if force or now - self.last_checkpoint >= CHECKPOINT_S:
            self.last_checkpoint = now
            self.write_summary()
            self.write_trajectory()

    def write_plots(self) -> list[str]:
        from . import experiment_plots as plots

        written: list[str] = []
        qs = np.asarray(self.traj.q)
        if len(qs) < 2:
            return written
        experiment = experiments.get(self.experiment)
        metrics = experiment.metrics(self.scenario, self.traj)
        written += [str(path) for path in experiment.plots(self.scenario, self.traj, metrics, self.out)]
        picks = sorted(set(np.linspace(0, len(qs) - 1, 5).round().astype(int).tolist()))
        titles = [f"t = {self.traj.times[i]:.1f} s" for i in picks]
        written.append(str(plots.plot_snapshots(qs, self.scenario.truss.edges(), picks, self.out / "snapshots.png", titles)))
        return written


def run_simulate(args: argparse.Namespace) -> int:
    """Run ``trussbot simulate`` for parsed ``args``; returns the exit code."""
    try:
        scenario = load_scenario(args.config)
        experiment = experiments.experiment_of(scenario).name
    except ConfigError as exc:
        return _usage_error(str(exc))
    except ValueError as exc:
        return _usage_error(f"{args.config}: {exc}")
    animation = Path(args.animate) if getattr(args, "animate", None) else None
    if animation is not None:
        from .animate import FORMATS, ffmpeg_available

        if animation.suffix.lower() not in FORMATS:
            return _usage_error(f"--animate {animation}: unknown extension {animation.suffix or '(none)'!r}; allowed: {', '.join(FORMATS)}")
        if animation.suffix.lower() == ".mp4" and not ffmpeg_available():
            return _usage_error(f"--animate {animation}: MP4 needs ffmpeg on PATH (not found); use a .gif")
    out = Path(args.out)
    if (problem := output_dir_problem(out)) is not None:
        return _usage_error(f"{out}: {problem}")
    bag_path = Path(args.bag) if args.bag else None
    if bag_path is not None and bag_path.exists():
        return _usage_error(f"{bag_path}: exists; choose a new directory for the bag")
    recorder = None
    if bag_path is not None:
        try:  # bags are ROS output: the writer lives with the nodes (rosbags only, no rclpy)
            recorder = load_plugin(RUN_RECORDERS, "rosbag2", "--bag")
        except PluginMissing as exc:
            return _usage_error(str(exc))
    if experiment == "ring" and scenario.gait is None:
        return _usage_error(f"{scenario.source}: the ring experiment needs a gait section")

    planned = experiments.get(experiment).total_steps(scenario, args.steps, args.cycles)
    traj = Trajectory()
    record = RunRecord(out, experiment, scenario, planned, traj)
    record.write_summary(with_metrics=False)

    bag = None if recorder is None else recorder(bag_path, scenario)
    last_cmd: dict[str, float] = {}

    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=planned, desc=f"simulate {experiment}", unit="step", file=sys.stderr, dynamic_ncols=True)

    def on_step(sim: Any, k: int, total: int, phase: str) -> None:
        if bag is not None:
            names = list(sim.tendon_names)
            cmd = dict(zip(names, sim.tendon_max_lengths().tolist(), strict=False))
            if cmd != last_cmd:
                bag.add_command(sim.time - sim.params.dt, names, list(cmd.values()))
                last_cmd.clear()
                last_cmd.update(cmd)
            bag.add_step(sim)
        if sim.last_info is not None:
            record.add_step(sim.last_info)
        if bar is not None:
            bar.update(1)
            if k % 24 == 0:
                bar.set_postfix_str(phase)
        record.checkpoint()
        stop_if_asked()

    # SIGTERM and Ctrl-C are acted on between steps: an exception raised by the handler inside
    # a step could surface in a compiled kernel's return as a SystemError instead
    asked: list[str] = []

    def on_signal(signum: int, frame: Any) -> None:
        asked.append(signal.Signals(signum).name)

    def stop_if_asked() -> None:
        if asked and asked[0] == "SIGINT":
            raise KeyboardInterrupt
        if asked:
            raise Interrupted(f"signal {asked[0]}")

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    code = 1
    try:
        result = experiments.get(experiment).run(scenario, args.steps, args.cycles, traj, on_step)
        stop_if_asked()
        record.completed = result.completed
        record.reason = result.reason
        code = 0 if result.completed else 1
    except KeyboardInterrupt:
        record.reason = "interrupted (KeyboardInterrupt)"
    except Interrupted as exc:
        record.reason = f"interrupted ({exc})"
    except Exception as exc:
        record.reason = f"{type(exc).__name__}: {exc}"
        raise
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if bar is not None:
            bar.close()
        if bag is not None:
            bag.close()
        record.write_trajectory()
        summary = record.write_summary()
        figures: list[str] = []
        if not args.no_plots:
            try:
                figures = record.write_plots()
            except Exception as exc:  # figures are a convenience; never lose the run over them
                sys.stderr.write(f"trussbot: warning: figures not written: {exc}\n")
        if animation is not None and len(traj) > 1:
            try:
                from .animate import write_animation

                titles = [f"t = {t:.1f} s ({ph})" for t, ph in zip(traj.times, traj.phases, strict=True)]
                figures.append(str(write_animation(np.asarray(traj.q), scenario.truss.edges(), animation, titles=titles)))
            except Exception as exc:  # like the figures: never lose the run over it
                sys.stderr.write(f"trussbot: warning: animation not written: {exc}\n")
    _print_summary(summary, out, figures, bag_path)
    return code


def _print_summary(s: dict[str, Any], out: Path, figures: list[str], bag: Path | None) -> None:
    status = "completed" if s.get("completed") else f"stopped early: {s.get('reason')}"
    print(f"{s['experiment']}: {s['steps']} steps in {s['wall_time_s']:.2f} s ({status})")
    newton = s.get("newton", {})
    if newton.get("iterations_mean") is not None:
        chords = f" after {newton['chord_moves_mean']:.1f} chord moves" if newton.get("chord_moves_mean") else ""
        print(f"  Newton: {newton['iterations_mean']:.1f} iterations per step{chords} (max {newton['iterations_max']}), {newton['unconverged_steps']} steps at the cap of {newton['max_iterations']}")
    for line in experiments.get(s["experiment"]).summary_lines(s):
        print(line)
    print(f"  wrote {out / 'summary.json'}, {out / 'trajectory.npz'}" + "".join(f", {f}" for f in figures) + (f"; bag {bag}" if bag else ""))


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry (``python -m trussbot_core.simulate_cli``)."""
    parser = argparse.ArgumentParser(prog="trussbot")
    sub = parser.add_subparsers(dest="command", required=True)
    add_simulate_parser(sub)
    args = parser.parse_args(["simulate", *(sys.argv[1:] if argv is None else argv)])
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())
