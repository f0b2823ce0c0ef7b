"""What every trussbot node shares: typed parameters, callbacks that never end the process,
throttled warnings, ``--help``, start-up checks and the ``main`` wrapper.

* :class:`Param` tables declare typed parameters. Every parameter is declared with dynamic
  typing (so ``-p rate:=1`` is accepted for a double) and checked here instead: a value of the
  wrong type or out of range is refused with a one-line reason — at start-up the node exits 2
  with that line, at run time (parameters marked ``dynamic``) the set-parameters request fails
  with it and the node keeps its value.
* :class:`GuardedNode` wraps every subscription, timer, service and set-parameters callback: an
  exception is logged (throttled) and dropped, never propagated to the executor.
* :func:`run_node` is a node executable's ``main``: ``-h/--help`` prints the node's usage
  (parameters with types, defaults and units, topics with QoS, services) and exits 0; a bad
  ``--params-file`` (unreadable, YAML syntax, a wrong-type value) or bad ROS arguments give one
  line naming the file / key and exit 2; unknown parameter names are warned about.
"""

from __future__ import annotations

import difflib
import math
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import ExternalShutdownException
from rclpy.impl.rcutils_logger import RcutilsLogger
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args

from .text import MAX_REASON, short_name, shorten

F = TypeVar("F", bound=Callable[..., Any])


# ======================================================================= throttled warnings
class Throttle:
    """At most one message per ``period`` s per key; the ones held back are counted and reported
    with the next message of that key or by :meth:`flush` once the period is over."""

    def __init__(self, emit: Callable[[str], None], period: float = 1.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.emit, self.period, self.clock = emit, float(period), clock
        self._last: dict[str, float] = {}
        self._held: dict[str, tuple[int, str]] = {}

    def __call__(self, key: str, message: str) -> bool:
        """Emit ``message`` (shortened) unless ``key`` was emitted less than ``period`` ago."""
        now = self.clock()
        last = self._last.get(key)
        if last is not None and now - last < self.period:
            held, _ = self._held.get(key, (0, ""))
            self._held[key] = (held + 1, message)
            return False
        held, _ = self._held.pop(key, (0, ""))
        suffix = f" ({held} more like this in the last {now - last:.1f} s)" if held and last is not None else ""
        self.emit(shorten(message, MAX_REASON + 60) + suffix)
        self._last[key] = now
        return True

    def flush(self) -> None:
        """Report the held-back count of every key whose period is over (the last message held
        back stands for them); call it from a timer."""
        now = self.clock()
        for key, (held, message) in list(self._held.items()):
            last = self._last[key]
            if now - last >= self.period:
                del self._held[key]
                self.emit(f"{shorten(message, MAX_REASON + 60)} (and {held - 1} more like this in the last "
                          f"{now - last:.1f} s)" if held > 1 else shorten(message, MAX_REASON + 60))
                self._last[key] = now


# =============================================================================== parameters
class ParameterError(ValueError):
    """A parameter value is not allowed; ``name`` is the parameter."""

    def __init__(self, name: str, message: str) -> None:
        super().__init__(f"parameter {name}: {message}")
        self.name = name
        self.reason = message


_TYPE_WORDS = {"double": "a number", "int": "an integer", "bool": "true or false", "string": "a string",
               "string[]": "a list of strings", "double[]": "a list of numbers"}


def _describe(value: Any) -> str:
    kind = {bool: "bool", int: "integer", float: "double", str: "string"}.get(type(value), type(value).__name__)
    return f"{kind} {shorten(repr(value), 60)}"


@dataclass(frozen=True)
class Param:
    """A typed node parameter. ``kind``: double | int | bool | string | string[] | double[];
    ``default`` None: unset (read back as None). ``minimum``/``positive``, ``choices`` and
    ``nonempty`` are checked at start-up and on every run-time change (``dynamic``)."""

    kind: str
    default: Any
    description: str
    unit: str = ""
    minimum: float | None = None
    positive: bool = False
    choices: tuple[str, ...] = ()
    nonempty: bool = False
    dynamic: bool = False

    def constraints(self) -> str:
        parts = []
        if self.positive:
            parts.append("> 0")
        elif self.minimum is not None:
            parts.append(f">= {self.minimum:g}")
        if self.choices:
            parts.append(" | ".join(self.choices))
        if self.nonempty:
            parts.append("not empty")
        if self.dynamic:
            parts.append("settable at run time")
        return ", ".join(parts)

    def check(self, name: str, value: Any) -> Any:
        """``value`` converted to this parameter's Python type; ParameterError if not allowed."""
        if value is None:
            if self.default is None:
                return None
            raise ParameterError(name, f"must be set ({_TYPE_WORDS[self.kind]})")
        want = _TYPE_WORDS[self.kind]
        if self.kind == "double":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(name, f"expected {want}, got {_describe(value)}")
            out: Any = float(value)
            self._check_number(name, out)
        elif self.kind == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                raise ParameterError(name, f"expected {want}, got {_describe(value)}")
            out = int(value)
            self._check_number(name, out)
        elif self.kind == "bool":
            if not isinstance(value, bool):
                raise ParameterError(name, f"expected {want}, got {_describe(value)}")
            out = value
        elif self.kind == "string":
            if not isinstance(value, str):
                raise ParameterError(name, f"expected {want}, got {_describe(value)}")
            out = value
            if self.nonempty and not value.strip():
                raise ParameterError(name, "must not be empty")
            if self.choices and value not in self.choices:
                raise ParameterError(name, f"{short_name(value)} is not one of {list(self.choices)}")
        elif self.kind == "string[]":
            if isinstance(value, str) or not isinstance(value, (list, tuple)) or \
                    not all(isinstance(v, str) for v in value):
                raise ParameterError(name, f"expected {want}, got {_describe(value)}")
            out = [str(v) for v in value]
            if self.nonempty and not out:
                raise ParameterError(name, "must not be empty")
        elif self.kind == "double[]":
            if isinstance(value, str) or not hasattr(value, "__len__") or \
                    not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
                raise ParameterError(name, f"expected {want}, got {_describe(value)}")
            out = [float(v) for v in value]
            bad = [v for v in out if not math.isfinite(v)]
            if bad:
                raise ParameterError(name, f"every value must be finite, got {bad[0]}")
        else:  # pragma: no cover - a table error
            raise ValueError(f"parameter {name}: unknown kind {self.kind!r}")
        return out

    def _check_number(self, name: str, value: float) -> None:
        if not math.isfinite(value):
            raise ParameterError(name, f"must be finite, got {value}")
        if self.positive and not value > 0:
            raise ParameterError(name, f"must be > 0, got {value:g}")
        if self.minimum is not None and value < self.minimum:
            raise ParameterError(name, f"must be >= {self.minimum:g}, got {value:g}")


ParamTable = dict[str, Param]

#: Parameters a node declares itself (rclpy) or that configure QoS overrides.
_FOREIGN_PREFIXES = ("qos_overrides.",)


class Parameters:
    """The checked values of a node's :class:`Param` table and its run-time change handlers."""

    def __init__(self, node: Node, table: ParamTable, values: dict[str, Any]) -> None:
        self.node, self.table, self.values = node, table, values
        self._handlers: dict[str, Callable[[Any], None]] = {}
        node.add_on_set_parameters_callback(self._on_set)

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    def on_change(self, name: str, handler: Callable[[Any], None]) -> None:
        """Call ``handler(value)`` with the checked value when ``name`` is set at run time; a
        ParameterError (or ValueError) it raises refuses the change with its reason."""
        self._handlers[name] = handler

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        checked: list[tuple[str, Any]] = []
        for param in params:
            spec = self.table.get(param.name)
            if spec is None:
                continue  # rclpy's own (use_sim_time, ...)
            try:
                checked.append((param.name, spec.check(param.name, param.value)))
            except ParameterError as exc:
                return SetParametersResult(successful=False, reason=shorten(str(exc)))
        for name, value in checked:
            handler = self._handlers.get(name)
            try:
                if handler is not None:
                    handler(value)
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=shorten(f"parameter {name}: {exc}"))
            self.values[name] = value
        return SetParametersResult(successful=True)


def declare(node: Node, table: ParamTable) -> Parameters:
    """Declare and check every parameter of ``table`` on ``node`` (ParameterError on a bad
    value); parameters not ``dynamic`` are read-only. Warns about overrides (``-p``, params
    files) naming no parameter of the node."""
    values: dict[str, Any] = {}
    for name, spec in table.items():
        descriptor = ParameterDescriptor(
            description=spec.description + (f" [{spec.unit}]" if spec.unit else ""),
            additional_constraints=spec.constraints(), read_only=not spec.dynamic, dynamic_typing=True)
        node.declare_parameter(name, spec.default, descriptor)
        try:
            value = node.get_parameter(name).value
        except ParameterUninitializedException:
            value = None
        values[name] = spec.check(name, value)
    warn_unknown_overrides(node, table)
    return Parameters(node, table, values)


def warn_unknown_overrides(node: Node, table: Mapping[str, Param]) -> list[str]:
    """Log a warning for every parameter override the node does not declare; returns them."""
    # rclpy keeps the node's overrides (command line, params files, constructor) here only
    overrides: Iterable[str] = getattr(node, "_parameter_overrides", {}).keys()
    unknown = sorted(n for n in overrides if not node.has_parameter(n) and not n.startswith(_FOREIGN_PREFIXES))
    for name in unknown:
        close = difflib.get_close_matches(name, list(table), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        node.get_logger().warning(
            f"unknown parameter {short_name(name)} ignored{hint}; parameters of {node.get_name()}: {', '.join(table)}")
    return unknown


# =========================================================================== guarded callbacks
class GuardedNode(Node):
    """A Node whose callbacks never end the process (see the module docstring)."""

    def __init__(self, node_name: str, **kwargs: Any) -> None:
        self._callback_errors = Throttle(lambda m: self.get_logger().error(m), period=5.0)
        super().__init__(node_name, **kwargs)

    def get_logger(self) -> RcutilsLogger:  # annotated: rclpy's is not
        logger: RcutilsLogger = super().get_logger()  # type: ignore[no-untyped-call]
        return logger

    def _guard(self, callback: F, what: str, failed: Callable[..., Any] | None = None) -> F:
        def guarded(*args: Any) -> Any:
            try:
                return callback(*args)
            except Exception as exc:  # a callback must never end the node
                self._callback_errors(what, f"{what} failed and was skipped: {type(exc).__name__}: {exc}")
                return failed(exc, *args) if failed is not None else None
        guarded.__name__ = getattr(callback, "__name__", "callback")
        return guarded  # type: ignore[return-value]

    def create_subscription(self, msg_type: Any, topic: str, callback: Callable[..., Any],
                            qos_profile: QoSProfile | int, **kwargs: Any) -> Any:
        return super().create_subscription(msg_type, topic, self._guard(callback, f"callback of {topic}"),
                                           qos_profile, **kwargs)

    def create_timer(self, timer_period_sec: float, callback: Callable[..., Any],
                     *args: Any, **kwargs: Any) -> Any:
        return super().create_timer(timer_period_sec, self._guard(callback, "timer callback"), *args, **kwargs)

    def create_service(self, srv_type: Any, srv_name: str, callback: Callable[..., Any],
                       **kwargs: Any) -> Any:
        def failed(exc: Exception, _request: Any, response: Any) -> Any:
            if hasattr(response, "success"):
                response.success = False
            if hasattr(response, "message"):
                response.message = shorten(f"internal error: {type(exc).__name__}: {exc}")
            return response
        return super().create_service(srv_type, srv_name, self._guard(callback, f"service {srv_name}", failed),
                                      **kwargs)

    def add_on_set_parameters_callback(self, callback: Callable[[list[Parameter]], SetParametersResult]) -> None:
        def failed(exc: Exception, _params: Any) -> SetParametersResult:
            return SetParametersResult(successful=False, reason=shorten(f"{type(exc).__name__}: {exc}"))
        super().add_on_set_parameters_callback(self._guard(callback, "set-parameters callback", failed))


# ===================================================================================== QoS
def reliable(depth: int) -> QoSProfile:
    """Reliable, volatile, keep-last ``depth``."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


#: /tendon_cmd subscriptions and /tendon_cmd_status publishers: deep enough that a burst of
#: commands (1 kHz for a second) is queued, not overwritten, so every command gets its status.
COMMAND_DEPTH = 1000


# ======================================================================================= usage
@dataclass(frozen=True)
class Interface:
    """A topic or service of a node, for its usage text: ``kind`` pub | sub | srv."""

    kind: str
    name: str
    type: str
    qos: str
    description: str


def usage(executable: str, summary: str, table: Mapping[str, Param], interfaces: Sequence[Interface]) -> str:
    """The ``--help`` text of a node executable."""
    lines = [f"usage: {executable} [--ros-args [-p NAME:=VALUE]... [--params-file FILE] [-r __ns:=/NS] "
             "[-r FROM:=TO]...]", "", summary.replace("``", ""), "",
             "parameters (-p NAME:=VALUE or a --params-file; read-only unless 'settable at run time'):"]
    width = max(len(n) for n in table) if table else 0
    for name, spec in table.items():
        default = ("(unset)" if spec.default is None else str(spec.default).lower() if isinstance(spec.default, bool)
                   else repr(spec.default))
        unit = f" {spec.unit}" if spec.unit else ""
        constraint = f" ({spec.constraints()})" if spec.constraints() else ""
        lines.append(f"  {name:<{width}}  {spec.kind:<8} default {default}{unit}{constraint}")
        lines.append(f"  {'':<{width}}  {spec.description}")
    lines += ["", "topics and services (relative names: -r __ns:=/robot1 moves them all; remap one with -r NAME:=NEW):"]
    for i in interfaces:
        lines.append(f"  {i.kind:<3} {i.name:<22} {i.type:<34} {i.qos}")
        lines.append(f"      {i.description}")
    lines += ["", "Exit codes: 0 after SIGINT/SIGTERM or --help; 2 for a bad parameter, parameters file or "
              "configuration (one line on stderr)."]
    return "\n".join(lines)


# ================================================================================ start-up checks
def _params_files(argv: Sequence[str]) -> list[str]:
    files, in_ros = [], False
    for k, arg in enumerate(argv):
        if arg == "--ros-args":
            in_ros = True
        elif arg == "--":
            in_ros = False
        elif in_ros and arg == "--params-file" and k + 1 < len(argv):
            files.append(argv[k + 1])
    return files


def _node_matches(key: str, name: str) -> bool:
    key = key.strip()
    return key in ("/**", "**", "/*", name, f"/{name}") or key.endswith(f"/{name}")


def check_params_files(name: str, argv: Sequence[str]) -> dict[str, str]:
    """Read every ``--params-file`` of ``argv`` (ValueError naming the file on a missing file,
    bad YAML or a bad structure); returns parameter name -> file for ``name``'s sections."""
    import yaml

    sources: dict[str, str] = {}
    for file in _params_files(argv):
        path = Path(file)
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
        except OSError as exc:
            raise ValueError(f"{file}: cannot read the parameters file: {exc.strerror or exc}") from exc
        except UnicodeDecodeError as exc:
            raise ValueError(f"{file}: not UTF-8 text: {exc}") from exc
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
            problem = getattr(exc, "problem", None) or str(exc)
            raise ValueError(f"{file}: not valid YAML{where}: {shorten(str(problem), 120)}") from exc
        if not isinstance(data, dict):
            raise ValueError(f"{file}: a parameters file maps node names to {{ros__parameters: {{...}}}}, "
                             f"got {type(data).__name__}")
        for key, section in data.items():
            if not isinstance(section, dict) or "ros__parameters" not in section:
                raise ValueError(f"{file}: key {short_name(key)}: expected 'ros__parameters:' under the node name")
            if _node_matches(str(key), name) and isinstance(section["ros__parameters"], dict):
                for param in _flatten(section["ros__parameters"]):
                    sources[param] = file
    for k, arg in enumerate(argv[:-1]):  # -p NAME:=VALUE wins over any file
        if arg in ("-p", "--param"):
            sources.pop(argv[k + 1].split(":=")[0], None)
    return sources


def _flatten(d: Mapping[str, Any], prefix: str = "") -> list[str]:
    out: list[str] = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        out += _flatten(v, key + ".") if isinstance(v, dict) else [key]
    return out


# ================================================================================== the main
def run_node(name: str, factory: Callable[[], Node], args: list[str] | None = None, *,
             help_text: str | None = None) -> int:
    """``main`` of a node executable: ``--help``; checks; init; spin until SIGINT/SIGTERM;
    ``node.close()`` (if defined); shut down. Start-up errors (a ValueError: a bad parameter,
    parameters file or configuration) are one line on stderr and exit 2."""
    argv = list(sys.argv[1:] if args is None else args)
    if "-h" in argv or "--help" in argv:
        print(help_text or f"usage: {name} [--ros-args ...]")
        return 0
    try:
        sources = check_params_files(name, argv)
    except ValueError as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        return 2
    try:
        extra = remove_ros_args(args=[name, *argv])[1:]
        if not extra:
            rclpy.init(args=[name, *argv])
    except RuntimeError as exc:  # rclpy's RCLInvalidROSArgsError, RCLError, UnknownROSArgsError
        print(f"{name}: bad ROS arguments: {_rcl_message(exc)}", file=sys.stderr)
        return 2
    if extra:
        print(f"{name}: unknown argument {short_name(extra[0])} (node options go after --ros-args; see --help)",
              file=sys.stderr)
        return 2
    node: Node | None = None
    code = 0
    try:
        node = factory()
        _spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # SIGINT/SIGTERM while the node was being built: rclpy then raises RCLError ("context
        # is invalid") from whatever it was creating. A shutdown like any other.
        if rclpy.ok():
            raise
    except ParameterError as exc:
        where = f"{sources[exc.name]}: " if exc.name in sources else ""
        print(f"{name}: {where}{exc}", file=sys.stderr)
        code = 2
    except ValueError as exc:
        print(f"{name}: {shorten(str(exc), 400)}", file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def _rcl_message(exc: Exception) -> str:
    """rcl's error text without its source locations."""
    text = str(exc).split(", at /")[0].split(". Error:")[0]
    for prefix in ("Failed to parse ROS arguments: ", "failed to initialize rcl: "):
        text = text.replace(prefix, "")
    return shorten(text, 300)


def _spin(node: Node) -> None:
    """``rclpy.spin(node)`` on the global executor, which lives until ``rclpy.shutdown`` (an
    executor of our own, shut down before the node is destroyed, made a SIGINT end in a
    segfault about one time in ten); an exception escaping the executor is logged."""
    executor = rclpy.get_global_executor()
    executor.add_node(node)
    errors = Throttle(lambda m: node.get_logger().error(m), period=5.0)
    try:
        while executor.context.ok():
            try:
                executor.spin_once(timeout_sec=0.5)
            except (KeyboardInterrupt, ExternalShutdownException):
                break
            except Exception as exc:
                if not executor.context.ok():  # SIGINT/SIGTERM while the executor was waiting
                    break
                errors("executor", f"executor error (node keeps running): {type(exc).__name__}: {exc}")
    finally:
        executor.remove_node(node)


def stamp_ns(stamp: Any) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_time(ns: int) -> Any:
    from builtin_interfaces.msg import Time

    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


__all__ = ["COMMAND_DEPTH", "MAX_REASON", "GuardedNode", "Interface", "Param", "ParamTable", "Parameter",
           "ParameterError", "Parameters", "Throttle", "check_params_files", "declare", "ns_to_time", "reliable",
           "run_node", "short_name", "shorten", "stamp_ns", "usage"]
