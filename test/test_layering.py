"""The layering runs one way: trussbot_core imports neither trussbot_ros nor rclpy (not even
lazily); what the core's command line needs from the ROS layer it finds through entry points."""

from __future__ import annotations

import ast
from importlib.metadata import entry_points
from pathlib import Path

import pytest

from trussbot_core.plugins import RUN_RECORDERS, VIEWER_SOURCES, PluginMissing, load_plugin

CORE = Path(__file__).resolve().parents[1] / "trussbot_core"
FORBIDDEN = ("trussbot_ros", "rclpy")


def imported_modules(path: Path) -> set[str]:
    """Every module an ``import`` or ``from … import`` anywhere in ``path`` names (absolute)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return names


@pytest.mark.parametrize("path", sorted(CORE.rglob("*.py")), ids=lambda p: str(p.relative_to(CORE)))
def test_core_never_imports_the_ros_layer(path: Path) -> None:
    bad = sorted(m for m in imported_modules(path) if m.split(".")[0] in FORBIDDEN)
    assert not bad, f"{path.name} imports {bad}"


def test_the_ros_layer_registers_what_the_core_command_line_loads() -> None:
    registered = {(g, ep.name) for g in (RUN_RECORDERS, VIEWER_SOURCES) for ep in entry_points(group=g)}
    assert {(RUN_RECORDERS, "rosbag2"), (VIEWER_SOURCES, "bag"), (VIEWER_SOURCES, "live")} <= registered
    recorder = load_plugin(RUN_RECORDERS, "rosbag2", "--bag")
    assert recorder.__module__ == "trussbot_ros.offline_bag" and hasattr(recorder, "add_step")
    assert load_plugin(VIEWER_SOURCES, "bag", "view").__module__ == "trussbot_ros.bag_frames"


def test_a_missing_extension_says_what_to_install() -> None:
    with pytest.raises(PluginMissing, match="needs the trussbot_ros package installed"):
        load_plugin(RUN_RECORDERS, "no-such-recorder", "--bag")
