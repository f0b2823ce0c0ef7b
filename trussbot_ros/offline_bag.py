"""Offline rosbag2 writing through ``rosbags`` (no rclpy): what ``trussbot simulate … --bag DIR``
writes, and the typestore/writer shared with the ``bag_recorder`` node.

Bags are rosbag2 metadata version 9 (what ROS 2 Jazzy writes), MCAP storage by default, CDR
serialisation; they open with ``rosbags`` (``AnyReader``), ``ros2 bag`` and the ``mcap`` reader
(``mcap-ros2-support``). The ``trussbot_msgs`` types are registered from their ``.msg`` files
(the source tree's ``msg/msg`` or an installed ``share/trussbot_msgs/msg``) into a Jazzy
typestore.

Topics written per step (stamped with simulation time, s → ns) — the same as the nodes publish:
``/truss/vertices`` (sensor_msgs/PointCloud2), ``/tendon_state`` (trussbot_msgs/TendonState),
``/truss/markers`` (visualization_msgs/MarkerArray, every ``markers_every`` steps, default 5;
0 = never; a marker message costs ~2-3 ms to build and serialise, more than a ring step)
and, when commands are added, ``/tendon_cmd`` (trussbot_msgs/TendonCommand).

Streaming use (an interrupted run still leaves a readable bag when the ``with`` block exits)::

    with RunBagWriter("out/run1", scenario) as bag:
        for _ in range(steps):
            sim.step()
            bag.add_step(sim)
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Self

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from . import conversions as conv

if TYPE_CHECKING:
    from rosbags.interfaces import Connection
    from rosbags.typesys.store import Typestore

    from trussbot_core.config import Scenario

MSG_PACKAGE = "trussbot_msgs"
TOPIC_VERTICES, TOPIC_MARKERS, TOPIC_STATE, TOPIC_CMD = (
    "/truss/vertices", "/truss/markers", "/tendon_state", "/tendon_cmd")
TOPIC_TYPES = {
    TOPIC_VERTICES: "sensor_msgs/msg/PointCloud2",
    TOPIC_MARKERS: "visualization_msgs/msg/MarkerArray",
    TOPIC_STATE: "trussbot_msgs/msg/TendonState",
    TOPIC_CMD: "trussbot_msgs/msg/TendonCommand",
}
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}


class BagError(ValueError):
    """A bag cannot be written (path exists, unknown storage, message types missing)."""


def msg_dirs() -> list[Path]:
    """Candidate directories of the ``trussbot_msgs`` ``.msg`` files, most specific first."""
    dirs = [Path(__file__).resolve().parent.parent / "msg" / "msg"]
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    dirs += [Path(p) / "share" / MSG_PACKAGE / "msg" for p in [*prefixes, sys.prefix]]
    return dirs


def _find_msg_dir() -> Path:
    for d in msg_dirs():
        if any(d.glob("*.msg")):
            return d
    raise BagError(f"no {MSG_PACKAGE} .msg files in {[str(d) for d in msg_dirs()]}")


@lru_cache(maxsize=1)
def typestore() -> Typestore:
    """A ROS 2 Jazzy typestore with the ``trussbot_msgs`` types registered."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for path in sorted(_find_msg_dir().glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"{MSG_PACKAGE}/msg/{path.stem}"))
    store.register(types)
    return store


def open_writer(path: str | Path, storage: str = "mcap") -> Writer:
    """An opened rosbags Writer (version 9) for a new bag directory ``path``."""
    if storage not in STORAGES:
        raise BagError(f"unknown storage {storage!r}; allowed: {sorted(STORAGES)}")
    path = Path(path)
    if path.exists():
        raise BagError(f"{path} exists already (a bag is written to a new directory)")
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = Writer(path, version=9, storage_plugin=STORAGES[storage])
    writer.open()
    return writer


class RunBagWriter:
    """Streams a simulation run into a new bag (see the module docstring).

    ``markers_every``: write ``/truss/markers`` every that many steps (0: never);
    ``tension_scale`` N: full red of the tendon colours.
    """

    def __init__(self, path: str | Path, scenario: Scenario, *, storage: str = "mcap",
                 frame_id: str = conv.FRAME_ID, markers_every: int = 5,
                 tension_scale: float = 2.0) -> None:
        self.path = Path(path)
        self.store = typestore()
        self.messages = conv.RosbagsMessages(self.store)
        self.names = list(scenario.truss.tendon_names)
        self.edges = scenario.truss.edges()
        self.tendon_pairs = scenario.truss.tendon_pairs()
        self.frame_id = frame_id
        self.markers_every = int(markers_every)
        self.tension_scale = float(tension_scale)
        self.frames = 0
        self.counts: dict[str, int] = dict.fromkeys(TOPIC_TYPES, 0)
        self._writer: Writer | None = open_writer(self.path, storage)
        self._connections: dict[str, Connection] = {
            topic: self._writer.add_connection(topic, msgtype, typestore=self.store)
            for topic, msgtype in TOPIC_TYPES.items()}

    def _write(self, topic: str, stamp_ns: int, msg: Any) -> None:
        """Write ``msg`` (a typestore message, or its CDR bytes) on ``topic`` at ``stamp_ns``."""
        if self._writer is None:
            raise BagError(f"{self.path}: the bag is closed")
        data = msg if isinstance(msg, bytes) else self.store.serialize_cdr(msg, TOPIC_TYPES[topic])
        self._writer.write(self._connections[topic], stamp_ns, data)
        self.counts[topic] += 1

    def add_frame(self, t: float, q: np.ndarray, max_lengths: np.ndarray, lengths: np.ndarray,
                  tensions: np.ndarray) -> None:
        """One state at simulation time ``t`` s: vertices (V, 3) m, per-tendon (T,) arrays."""
        ns = conv.seconds_to_ns(t)
        f = self.messages
        self._write(TOPIC_VERTICES, ns, conv.pointcloud2(f, q, ns, self.frame_id))
        self._write(TOPIC_STATE, ns, conv.tendon_state(f, self.names, max_lengths, lengths,
                                                       tensions, ns, self.frame_id))
        if self.markers_every > 0 and self.frames % self.markers_every == 0:
            self._write(TOPIC_MARKERS, ns, conv.marker_array_cdr(
                q, self.edges, self.tendon_pairs, tensions, ns, frame_id=self.frame_id,
                tension_scale=self.tension_scale))
        self.frames += 1

    def add_step(self, sim: Any, t: float | None = None) -> None:
        """The current state of a ``Simulator`` (at ``sim.time`` unless ``t`` is given)."""
        self.add_frame(sim.time if t is None else t, sim.q, sim.tendon_max_lengths(),
                       sim.tendon_lengths(), sim.tendon_tensions())

    def add_command(self, t: float, names: Sequence[str], lengths: Sequence[float]) -> None:
        """A tendon command (maximum lengths, m) issued at simulation time ``t`` s."""
        ns = conv.seconds_to_ns(t)
        self._write(TOPIC_CMD, ns, conv.tendon_command(self.messages, names, lengths, ns))

    def close(self) -> None:
        """Finish the bag (MCAP summary + metadata.yaml); idempotent."""
        if self._writer is not None:
            writer, self._writer = self._writer, None
            writer.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def write_run_bag(path: str | Path, scenario: Scenario, times: Sequence[float],
                  q_frames: Sequence[np.ndarray] | np.ndarray,
                  tendon_frames: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None,
                  **options: Any) -> Path:
    """Write a finished run: ``times`` (F,) s, ``q_frames`` (F, V, 3) m and, per frame,
    ``(max_lengths, lengths, tensions)`` (T,) arrays (default: the scenario's initial maximum
    lengths, the actual lengths from ``q``, zero tensions). ``options`` go to RunBagWriter."""
    if len(times) != len(q_frames) or (tendon_frames is not None and len(tendon_frames) != len(times)):
        raise BagError("times, q_frames and tendon_frames must have the same length")
    pairs = scenario.truss.tendon_pairs()
    initial = np.array([t.length for t in scenario.truss.tendons], dtype=float)
    with RunBagWriter(path, scenario, **options) as bag:
        for k, (t, q) in enumerate(zip(times, q_frames, strict=True)):
            if tendon_frames is not None:
                max_l, lengths, tensions = tendon_frames[k]
            else:
                qq = np.asarray(q)
                lengths = np.linalg.norm(qq[pairs[:, 1]] - qq[pairs[:, 0]], axis=1)
                max_l, tensions = initial, np.zeros(len(initial))
            bag.add_frame(float(t), np.asarray(q), max_l, lengths, tensions)
    return Path(path)
