"""``trussbot view --live``: follow a running ``sim_node`` in the browser (viser page, see
``trussbot_core.viewer``).

An rclpy node ``trussbot_viewer`` in ``--namespace`` (default: the root namespace) subscribes to
the relative topics ``truss/vertices`` (PointCloud2) and ``tendon_state`` (TendonState), so
``--namespace /robot1`` follows a simulator started with ``-r __ns:=/robot1``. The tendon vertex
pairs come from ``--config`` or, by default, from the shipped configuration whose vertex count and
tendon names match the first messages. The page shows the latest state (at most 30 updates per
wall second) with a pause checkbox and a status line.

DDS: the process applies ``trussbot_ros.dds_env`` before rclpy starts (``TRUSSBOT_DDS``,
default loopback: every DDS socket on 127.0.0.1), like the project's scripts.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from trussbot_core.viewer import (
    Topology,
    TrussScene,
    ViewerError,
    guess_topology,
    reorder_tendons,
    run_loop,
    start_server,
    topology_from_scenario,
)

from .dds_env import DdsConfigError
from .dds_env import apply as dds_apply

TOPIC_VERTICES, TOPIC_STATE = "truss/vertices", "tendon_state"


class LiveState:
    """The latest vertices and tendon state received (written by the ROS thread)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.q: np.ndarray | None = None
        self.stamp = 0.0
        self.names: list[str] = []
        self.tensions: np.ndarray | None = None
        self.count = 0
        self.version = 0

    def on_vertices(self, msg: Any) -> None:
        from .conversions import pointcloud2_xyz

        q = pointcloud2_xyz(msg)
        with self.lock:
            self.q = q
            self.stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            self.count += 1
            self.version += 1

    def on_state(self, msg: Any) -> None:
        with self.lock:
            self.names = list(msg.names)
            self.tensions = np.asarray(msg.tensions, dtype=np.float64)


def normalise_namespace(namespace: str) -> str:
    ns = namespace.strip()
    if not ns or ns == "/":
        return "/"
    ns = "/" + ns.strip("/")
    if not all(part and (part[0].isalpha() or part[0] == "_") and all(c.isalnum() or c == "_" for c in part)
               for part in ns[1:].split("/")):
        raise ViewerError(f"--namespace {namespace!r}: not a valid ROS namespace (e.g. /robot1)")
    return ns


def serve_live(namespace: str = "", host: str = "127.0.0.1", port: int = 8080, config: str | None = None,
               tension_scale: float = 2.0, stop: threading.Event | None = None,
               on_ready: Callable[[str], None] | None = None) -> int:
    """Serve the live page until ``stop`` / Ctrl-C. Returns the exit code (0)."""
    ns = normalise_namespace(namespace)
    try:
        dds_apply(os.environ)
    except DdsConfigError as exc:
        raise ViewerError(str(exc)) from None
    fixed: Topology | None = topology_from_scenario(config) if config else None
    server = start_server(host, port, f"trussbot view --live {ns}")

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import PointCloud2
    from trussbot_msgs.msg import TendonState

    state = LiveState()
    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=[])
    node = rclpy.create_node("trussbot_viewer", namespace=ns, context=ctx)
    qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)  # matches reliable publishers too
    node.create_subscription(PointCloud2, TOPIC_VERTICES, state.on_vertices, qos)
    node.create_subscription(TendonState, TOPIC_STATE, state.on_state, qos)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, name="trussbot-viewer-ros", daemon=True)
    spinner.start()

    topics = f"{node.resolve_topic_name(TOPIC_VERTICES)}, {node.resolve_topic_name(TOPIC_STATE)}"
    gui = server.gui
    gui.add_markdown(f"**live** — `{topics}`")
    status = gui.add_text("status", "waiting for the first message", disabled=True)
    paused = gui.add_checkbox("pause", False)
    scene: list[TrussScene] = []
    shown = [-1]
    started = time.monotonic()

    def tick(_dt: float) -> None:
        with state.lock:
            q, version, names = state.q, state.version, list(state.names)
            tensions = None if state.tensions is None else state.tensions.copy()
            stamp, count = state.stamp, state.count
        if q is None:
            waited = time.monotonic() - started
            status.value = f"waiting for {node.resolve_topic_name(TOPIC_VERTICES)} ({waited:.0f} s)"
            return
        if not scene:
            if len(q) % 4:
                status.value = f"{len(q)} points on {TOPIC_VERTICES}: not a truss (4 per module)"
                return
            topo = fixed or guess_topology(len(q), names) or Topology(np.zeros((0, 2), dtype=np.int64), [])
            if names and topo.tendon_names:
                topo = reorder_tendons(topo, names)
            scene.append(TrussScene(server, len(q), topo, tension_scale, reference=q))
        if paused.value or version == shown[0]:
            return
        shown[0] = version
        sc = scene[0]
        t_row = None
        if tensions is not None and names:
            idx = {n: k for k, n in enumerate(names)}
            if all(n in idx for n in sc.topology.tendon_names) and len(tensions) == len(names):
                t_row = tensions[[idx[n] for n in sc.topology.tendon_names]]
        sc.show(q, t_row)
        status.value = f"t = {stamp:.2f} s, {count} messages"

    url = f"http://{'[' + host + ']' if ':' in host else host}:{port}"
    if on_ready is not None:
        on_ready(url)
    try:
        run_loop(tick, stop)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        server.stop()
    return 0
