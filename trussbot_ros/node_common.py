"""Small helpers shared by the trussbot nodes: parameter tables, stamps, the ``main`` wrapper."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterable
from typing import Any

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy._rclpy_pybind11 import RCLError
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter

#: name -> (default, description). A ``Parameter.Type`` default declares a typed parameter
#: without a value (read back as None when the user sets nothing).
ParamTable = dict[str, tuple[Any, str]]


def declare(node: Node, table: ParamTable, dynamic: Iterable[str] = ()) -> dict[str, Any]:
    """Declare every parameter of ``table`` on ``node``; returns name -> value (None: unset).

    Numbers accept ints and floats alike; parameters not in ``dynamic`` are read-only."""
    dynamic = set(dynamic)
    values: dict[str, Any] = {}
    for name, (default, description) in table.items():
        numeric = isinstance(default, (int, float)) and not isinstance(default, bool)
        descriptor = ParameterDescriptor(description=description, read_only=name not in dynamic,
                                         dynamic_typing=numeric)
        node.declare_parameter(name, default, descriptor)
        try:
            values[name] = node.get_parameter(name).value
        except ParameterUninitializedException:
            values[name] = None
    return values


def stamp_ns(stamp: Any) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_time(ns: int) -> Any:
    from builtin_interfaces.msg import Time

    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def run_node(name: str, factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """``main`` of a node executable: init, spin until SIGINT/SIGTERM, ``node.close()`` (if
    defined), shut down. A bad parameter or configuration (ValueError) exits with 2."""
    argv = list(sys.argv[1:] if args is None else args)
    rclpy.init(args=[name, *argv])
    node: Node | None = None
    code = 0
    try:
        node = factory()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        # SIGINT/SIGTERM shut the context down while the executor was building its wait set:
        # rclpy then raises RCLError ("context is not valid") instead of
        # ExternalShutdownException. A shutdown like any other; anything else is re-raised.
        if rclpy.ok():
            raise
    except ValueError as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


__all__ = ["ParamTable", "Parameter", "declare", "ns_to_time", "run_node", "stamp_ns"]
