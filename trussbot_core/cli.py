"""The ``trussbot`` console script.

::

    trussbot analyze {chain,ring,gripper,two-chain,PATH.yaml} [--modules N] [--json]
    trussbot export CONFIG [--modules N] -o FILE.{json,stl,ply,glb}
    trussbot modes CONFIG [--modules N] [--count K] -o FILE.png
    trussbot simulate CONFIG --out DIR [--bag DIR] ...          (simulate_cli.py)
    trussbot derive-gait CONFIG -o FILE [--gravity G] ...      (gait_design.py)
    trussbot optimize CONFIG --objective NAME --budget N --out DIR ...   (optimize/cli.py)
    trussbot view PATH | --live [--host H] [--port P] ...      (viewer.py)
    trussbot bag reindex DIR...      rebuild a bag whose recorder was killed (trussbot_core.bagfile)
    trussbot reproduce --out DIR [--quick] [--only ID,...]   every claim of the paper (reproduce/)

``CONFIG`` is a named configuration (``chain`` = 8 modules unless ``--modules``; ``ring`` = the
31-module config/ring31.yaml unless ``--modules``; ``gripper``; ``two-chain``) or a YAML file.

Every subcommand is one pair of functions: ``_add_<name>(subparsers)`` declares its arguments
and sets ``func=cmd_<name>``; ``cmd_<name>(args) -> int`` runs it and returns the exit code.
:data:`SUBCOMMANDS` lists the ``_add_*`` functions in help order; a new subcommand is one more
pair and one more entry there.

Exit codes: 0 success; 2 for every error the user can fix — bad arguments, an invalid or
missing configuration (``ConfigError``), an unknown output extension, an unwritable output —
reported as one line ``trussbot: error: ...`` on stderr, without a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from . import analysis, geometry
from .config import CONFIG_DIR, NAMED, ConfigError, Scenario, load_scenario
from .optimize.cli import add_optimize_parser
from .reproduce.cli import add_reproduce_parser
from .simulate_cli import add_simulate_parser, positive_int
from .viewer import add_view_parser

PROG = "trussbot"
EXIT_OK = 0
EXIT_ERROR = 2

#: Eigenpairs of K reported in ``stiffness_eigenvalues``.
N_EIGENVALUES = 12
#: Eigenpairs computed beyond the rigidity nullity, so the first non-zero eigenvalue (the gap)
#: is always seen, even when the nullity reaches ``N_EIGENVALUES`` (the 2-DoF truss: 12).
GAP_MODES = 3
#: BLAS threads while a subcommand runs.
BLAS_THREADS = 1
#: Output formats of ``modes`` (matplotlib, by extension).
FIGURE_FORMATS = (".png", ".pdf", ".svg")


class CliError(Exception):
    """An error reported as one line on stderr with exit code ``code``."""

    def __init__(self, message: str, code: int = EXIT_ERROR) -> None:
        super().__init__(message)
        self.code = code


class _Parser(argparse.ArgumentParser):
    """argparse with errors raised as :class:`CliError` (one line, exit 2) instead of usage + exit."""

    def error(self, message: str) -> NoReturn:
        command = self.prog.removeprefix(PROG).strip()  # "analyze" for a subcommand's parser
        raise CliError(f"{command}: {message}" if command else message)


# ---------------------------------------------------------------------------------------------
# shared helpers


def _add_config_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", metavar="CONFIG", help="chain | ring | gripper | two-chain | PATH.yaml")
    parser.add_argument("--modules", type=positive_int, default=None, metavar="N", help="number of modules (chain, ring)")


def load(config_name: str, modules: int | None) -> Scenario:
    """``config.load_scenario`` with its errors turned into :class:`CliError`."""
    try:
        # analysis and export accept rings whose modules overlap (reported as interpenetration_m)
        return load_scenario(config_name, modules, allow_overlap=True)
    except ConfigError as exc:
        raise CliError(str(exc)) from exc
    except ValueError as exc:
        raise CliError(f"{config_name}: {exc}") from exc


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _finite_or_none(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


# ---------------------------------------------------------------------------------------------
# analyze


def analysis_report(scenario: Scenario, n_eigenvalues: int = N_EIGENVALUES) -> dict[str, Any]:
    """Rigidity, stiffness and geometry facts of ``scenario`` (the ``analyze --json`` object).

    Keys (SI units): modules, connections, tendons, side_m, k_edge, k_joint (N/m),
    rigidity_nullity, internal_dof (nullity − 6), stiffness_eigenvalues (the ``n_eigenvalues``
    lowest of K, ascending, N/m), zero_modes (eigenvalues below zero_tolerance, N/m),
    rigid_modes, internal_modes, first_nonzero_eigenvalue (N/m or null), zero_gap (its ratio to
    the tolerance), counts_agree (zero_modes == rigidity_nullity; false for long chains, see
    analysis.zero_mode_tolerance), max_joint_gap_m, max_edge_strain, module_regularity_error_m,
    min_module_distance_m (smallest signed distance between solid modules that share no joint,
    negative = overlap; null if no pair is within a quarter side), interpenetration_m, timing_s.
    """
    truss, q, p = scenario.truss, scenario.q0, scenario.params
    t0 = time.perf_counter()
    null = analysis.rigidity_null_space(truss, q)
    nullity = int(null.shape[1])
    t1 = time.perf_counter()
    k = min(max(n_eigenvalues, nullity + GAP_MODES), 3 * truss.n_vertices)
    modes = analysis.stiffness_modes(truss, q, p.k_edge, p.k_joint, k=k, null_basis=null)
    t2 = time.perf_counter()
    soft = modes.eigenvalues[modes.eigenvalues >= modes.zero_tolerance]
    first = float(soft[0]) if soft.size else None
    gaps = geometry.connection_gaps(truss, q)
    lengths = geometry.edge_lengths(q)
    min_distance = _min_module_distance(scenario)
    t3 = time.perf_counter()
    return {
        "name": truss.name,
        "source": scenario.source,
        "modules": truss.n_modules,
        "connections": truss.n_connections,
        "tendons": len(truss.tendons),
        "side_m": float(truss.side),
        "k_edge": float(p.k_edge),
        "k_joint": float(p.k_joint),
        "rigidity_nullity": nullity,
        "internal_dof": nullity - 6,
        "stiffness_eigenvalues": [float(w) for w in modes.eigenvalues[:n_eigenvalues]],
        "zero_modes": int(modes.n_zero),
        "zero_tolerance": float(modes.zero_tolerance),
        "rigid_modes": int(modes.n_rigid),
        "internal_modes": int(modes.n_internal),
        "first_nonzero_eigenvalue": first,
        "zero_gap": first / modes.zero_tolerance if first is not None and modes.zero_tolerance > 0 else None,
        "counts_agree": int(modes.n_zero) == nullity,
        "max_joint_gap_m": float(gaps.max()) if gaps.size else 0.0,
        "max_edge_strain": float(np.max(np.abs(lengths - truss.side)) / truss.side),
        "module_regularity_error_m": geometry.module_regularity_error(q, truss.side),
        "min_module_distance_m": _finite_or_none(min_distance),
        "interpenetration_m": max(0.0, -min_distance) if np.isfinite(min_distance) else 0.0,
        "timing_s": {
            "nullity": t1 - t0,
            "eigenpairs": t2 - t1,
            "geometry": t3 - t2,
            "analysis": t3 - t0,
        },
    }


def _min_module_distance(scenario: Scenario) -> float:
    """Smallest signed distance (m) between solid modules sharing no joint; inf if none is near."""
    from .collision import SelfCollision

    truss = scenario.truss
    if truss.n_modules < 2:
        return float("inf")
    detector = SelfCollision(
        truss.n_modules, truss.connected_module_pairs(), d_min=0.0, d_max=0.25 * truss.side, backend="numpy"
    )
    return float(detector.detect(scenario.q0).min_distance)


def _print_report(report: dict[str, Any]) -> None:
    def fmt(x: float | None, unit: str = "") -> str:
        return "n/a" if x is None else f"{x:.4g}{unit}"

    rows = [
        ("configuration", f"{report['name']} ({report['source']})"),
        ("modules / connections", f"{report['modules']} / {report['connections']}  (tendons {report['tendons']})"),
        ("side", fmt(report["side_m"], " m")),
        ("rigidity nullity", f"{report['rigidity_nullity']}  (internal DoF {report['internal_dof']})"),
        (
            "zero modes of K",
            f"{report['zero_modes']}  ({report['rigid_modes']} rigid + {report['internal_modes']} internal; "
            f"tolerance {report['zero_tolerance']:.3g} N/m)",
        ),
        ("first non-zero eigenvalue", f"{fmt(report['first_nonzero_eigenvalue'], ' N/m')}  (gap {fmt(report['zero_gap'])} x tolerance)"),
        ("max joint gap", fmt(report["max_joint_gap_m"], " m")),
        ("max edge strain", fmt(report["max_edge_strain"])),
        ("module regularity error", fmt(report["module_regularity_error_m"], " m")),
        ("min module distance", fmt(report["min_module_distance_m"], " m")),
    ]
    width = max(len(r[0]) for r in rows)
    for label, value in rows:
        print(f"{label:<{width}}  {value}")
    if not report["counts_agree"]:
        print(
            f"{'':<{width}}  note: K's zero count differs from the rigidity nullity: soft bending modes of "
            "long chains fall like N^-4 below K's tolerance; the nullity is the DoF count"
        )
    print("lowest eigenvalues of K (N/m):")
    for k, w in enumerate(report["stiffness_eigenvalues"], start=1):
        tag = "zero" if w < report["zero_tolerance"] else ""
        print(f"  {k:>3}  {w: .6e}  {tag}")
    t = report["timing_s"]
    print(f"time: nullity {t['nullity']:.3f} s, eigenpairs {t['eigenpairs']:.3f} s, geometry {t['geometry']:.3f} s")


def cmd_analyze(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    scenario = load(args.config, args.modules)
    load_time = time.perf_counter() - t0
    report = analysis_report(scenario)
    report["config"] = args.config
    report["timing_s"]["load"] = load_time
    report["timing_s"]["total"] = time.perf_counter() - t0
    if args.json:
        json.dump(report, sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
    else:
        _print_report(report)
    return EXIT_OK


def _add_analyze(sub: argparse._SubParsersAction[_Parser]) -> None:
    p = sub.add_parser("analyze", help="rigidity nullity, lowest stiffness eigenvalues, geometry checks")
    _add_config_arguments(p)
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(func=cmd_analyze)


# ---------------------------------------------------------------------------------------------
# export


def cmd_export(args: argparse.Namespace) -> int:
    from . import export

    try:
        export.output_format(args.output)
    except export.ExportError as exc:
        raise CliError(str(exc)) from exc
    scenario = load(args.config, args.modules)
    try:
        fmt = export.export(scenario.truss, scenario.q0, args.output)
    except OSError as exc:
        raise CliError(f"{args.output}: cannot write: {exc.strerror or exc}") from exc
    print(f"wrote {args.output} ({fmt[1:]}: {scenario.truss.n_modules} modules, {scenario.truss.n_connections} connections)")
    return EXIT_OK


def _add_export(sub: argparse._SubParsersAction[_Parser]) -> None:
    p = sub.add_parser("export", help="write vertices + topology (.json) or the module mesh (.stl/.ply/.glb)")
    _add_config_arguments(p)
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="output file: .json, .stl, .ply or .glb")
    p.set_defaults(func=cmd_export)


# ---------------------------------------------------------------------------------------------
# modes


def cmd_modes(args: argparse.Namespace) -> int:
    ext = Path(args.output).suffix.lower()
    if ext not in FIGURE_FORMATS:
        raise CliError(f"{args.output}: unknown figure extension {ext or '(none)'!r}; allowed: {', '.join(FIGURE_FORMATS)}")
    scenario = load(args.config, args.modules)
    from . import plotting

    truss, q, p = scenario.truss, scenario.q0, scenario.params
    null = analysis.rigidity_null_space(truss, q)
    k = min(null.shape[1] + args.count, 3 * truss.n_vertices)
    modes = analysis.stiffness_modes(truss, q, p.k_edge, p.k_joint, k=k, null_basis=null)
    try:
        shapes = plotting.plot_modes(truss, q, modes, args.output, count=args.count)
    except ValueError as exc:
        raise CliError(f"{args.config}: {exc}") from exc
    except OSError as exc:
        raise CliError(f"{args.output}: cannot write: {exc.strerror or exc}") from exc
    print(f"wrote {args.output} ({', '.join(s.label for s in shapes)})")
    return EXIT_OK


def _add_modes(sub: argparse._SubParsersAction[_Parser]) -> None:
    p = sub.add_parser("modes", help="draw the lowest non-rigid modes (paper Fig. 2-3 style)")
    _add_config_arguments(p)
    p.add_argument("--count", type=positive_int, default=4, metavar="K", help="number of modes drawn (default 4)")
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="figure file: .png, .pdf or .svg")
    p.set_defaults(func=cmd_modes)


# ---------------------------------------------------------------------------------------------
# derive-gait


def cmd_derive_gait(args: argparse.Namespace) -> int:
    from . import gait_design
    from .config import load_yaml, scenario_from_dict

    source = args.config if args.config.endswith((".yaml", ".yml")) else str(CONFIG_DIR / NAMED.get(args.config, args.config))
    try:
        base = load_yaml(source)
        if args.gravity is not None:
            base = {**base, "params": {**(base.get("params") or {}), "gravity": args.gravity}}
        scenario = scenario_from_dict(base, source)
    except ConfigError as exc:
        raise CliError(str(exc)) from exc
    started = time.perf_counter()
    path = gait_design.eversion_path(scenario, torque=args.torque, pace_drag=args.pace_drag)
    print(f"eversion path: {len(path.infos)} steps, mean twist {path.twist_deg[-1]:+.1f} deg, "
          f"largest joint gap {max(i.max_joint_gap for i in path.infos) * 1e3:.1f} mm ({time.perf_counter() - started:.0f} s)")
    try:
        layout = gait_design.choose_layout(path, scenario, monotone_tol=args.monotone_tol)
    except ValueError as exc:
        raise CliError(f"{source}: {exc}") from exc
    derived = gait_design.layout_scenario(scenario, layout, release_margin=args.release_margin)
    for c in layout:
        print(f"  phase {c.phase + 1}: spool {c.spool} -> {c.far}, side {c.side}: {c.start_length * 1e3:.1f} -> {c.contracted * 1e3:.1f} mm, longest {c.longest * 1e3:.1f} mm")
    report: dict[str, Any] = {"path_steps": len(path.infos), "path_twist_deg": float(path.twist_deg[-1])}
    if args.verify_cycles:
        report["verify"] = gait_design.verify_gait(derived, cycles=args.verify_cycles)
        v = report["verify"]
        print(f"verified ({args.verify_cycles} cycles): mean twist {[round(x, 1) for x in v['mean_twist_per_cycle_deg']]} deg/cycle, "
              f"tracked edge {[round(x, 1) for x in v['twist_per_cycle_deg']]}, drift {v['centroid_drift_m'] * 1e3:.1f} mm")
    header = (f"Ring gait derived from the eversion path by `trussbot derive-gait` (trussbot_core/gait_design.py):\n"
              f"couple {args.torque} N m per module, pace drag {args.pace_drag} N s/m, {len(path.infos)} steps for "
              f"{path.twist_deg[-1]:+.1f} deg; released = longest along the path + {args.release_margin * 1e3:.0f} mm.")
    try:
        Path(args.output).write_text(gait_design.layout_yaml(base, derived, header))
    except OSError as exc:
        raise CliError(f"{args.output}: cannot write: {exc.strerror or exc}") from exc
    print(f"wrote {args.output}")
    if args.json:
        print(json.dumps(report, default=float))
    return EXIT_OK


def _add_derive_gait(sub: argparse._SubParsersAction[_Parser]) -> None:
    p = sub.add_parser("derive-gait", help="derive a ring tendon layout from the eversion path (docs/ring-gait.md)")
    p.add_argument("config", help="ring configuration: a name (ring) or a YAML file")
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="YAML configuration to write")
    p.add_argument("--torque", type=float, default=0.03, help="couple per module driving the eversion, N m (default 0.03)")
    p.add_argument("--pace-drag", type=float, default=30.0, help="drag along the couple's pattern, N s/m (default 30)")
    p.add_argument("--gravity", type=float, default=None, help="override the configuration's gravity, m/s^2")
    p.add_argument("--monotone-tol", type=float, default=5e-4, help="largest lengthening per step of a 'steady' tendon, m (default 5e-4)")
    p.add_argument("--release-margin", type=float, default=0.01, help="released = longest along the path + this, m (default 0.01)")
    p.add_argument("--verify-cycles", type=int, default=1, help="gait cycles run in the full simulator to verify (0: none)")
    p.add_argument("--json", action="store_true", help="print the report as JSON too")
    p.set_defaults(func=cmd_derive_gait)

# ---------------------------------------------------------------------------------------------
# bag


def cmd_bag_reindex(args: argparse.Namespace) -> int:
    from .bagfile import BagfileError, reindex

    failed = 0
    for path in args.bags:
        try:
            print(reindex(path).summary())
        except BagfileError as exc:
            sys.stderr.write(f"{PROG}: error: {_one_line(str(exc))}\n")
            failed += 1
    return EXIT_ERROR if failed else EXIT_OK


def _add_bag(sub: argparse._SubParsersAction[_Parser]) -> None:
    p = sub.add_parser("bag", help="rosbag2 tools (reindex a bag whose recorder was killed)")
    bag = p.add_subparsers(dest="bag_command", required=True, metavar="BAGCOMMAND", parser_class=_Parser)
    r = bag.add_parser("reindex", help="rebuild summary, footer and metadata.yaml of a bag that was not closed "
                                        "(e.g. bag_recorder killed with SIGKILL), like ros2 bag reindex")
    r.add_argument("bags", nargs="+", type=Path, metavar="DIR", help="bag directory (with one .mcap or .db3 file)")
    r.set_defaults(func=cmd_bag_reindex)


# ---------------------------------------------------------------------------------------------
# entry point

SUBCOMMANDS: tuple[Callable[[argparse._SubParsersAction[_Parser]], Any], ...] = (
    _add_analyze,
    _add_export,
    _add_modes,
    add_simulate_parser,
    _add_derive_gait,
    add_optimize_parser,
    add_view_parser,
    _add_bag,
    add_reproduce_parser,
)


def build_parser() -> _Parser:
    parser = _Parser(prog=PROG, description="TrussBot truss model: analysis, export, mode figures.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    for add in SUBCOMMANDS:
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``trussbot`` with ``argv`` (default ``sys.argv[1:]``); returns the exit code.

    BLAS runs single-threaded: the analysis is sparse LU plus thin QR/SVD on small matrices,
    where BLAS threads only contend (docs/performance.md).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        from threadpoolctl import ThreadpoolController

        with ThreadpoolController().limit(limits=BLAS_THREADS, user_api="blas"):
            return int(args.func(args))
    except CliError as exc:
        sys.stderr.write(f"{PROG}: error: {_one_line(str(exc))}\n")
        return exc.code
    except SystemExit as exc:  # --help
        return exc.code if isinstance(exc.code, int) else EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
