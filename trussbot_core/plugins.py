"""Extension points the ROS layer fills: core never imports ``trussbot_ros``.

What needs ROS message types — writing a run as a rosbag2, reading one back, following live
topics — lives in ``trussbot_ros``, which declares it under the entry-point groups below
(setup.py). The command line (``trussbot simulate --bag``, ``trussbot view BAG | --live``)
finds it here by name, so the layering runs one way: ``trussbot_ros`` → ``trussbot_core``.
"""

from __future__ import annotations

from importlib.metadata import entry_points
from typing import Any

#: Run recorders: ``rosbag2`` → a class ``(path, scenario)`` with ``add_step(sim)``,
#: ``add_command(t, names, lengths)`` and the context-manager protocol.
RUN_RECORDERS = "trussbot.run_recorders"
#: Viewer sources: ``bag`` → ``load_bag(path, config=, namespace=) -> Frames``;
#: ``live`` → ``serve_live(namespace=, host=, port=, config=, tension_scale=, stop=, on_ready=)``.
VIEWER_SOURCES = "trussbot.viewer_sources"


class PluginMissing(LookupError):
    """No installed package provides the extension: the message says which and how to get it."""


def load_plugin(group: str, name: str, purpose: str) -> Any:
    """The object registered as ``name`` in the entry-point ``group``; ``purpose`` (e.g.
    "--bag") goes into the error. Raises PluginMissing if it is not installed, or if
    importing it fails (the message carries the import error, e.g. a missing rclpy)."""
    found = [ep for ep in entry_points(group=group) if ep.name == name]
    if not found:
        raise PluginMissing(
            f"{purpose} needs the trussbot_ros package installed (it provides '{name}' in the entry-point group "
            f"'{group}'): pip install -e . from the source tree, or colcon build in a ROS 2 workspace"
        )
    try:
        return found[0].load()
    except ImportError as exc:
        raise PluginMissing(f"{purpose}: {found[0].value} cannot be imported: {exc}") from exc
