"""A rosbag2 (MCAP or SQLite, as ``bag_recorder``, ``trussbot simulate --bag`` and the main job
write them) as viewer frames (``trussbot_core.viewer.Frames``), through ``rosbags`` (no rclpy).

Topics, under ``namespace`` (default: the root namespace; a bag of one namespaced robot is
found by itself): ``<ns>/truss/vertices`` (PointCloud2, required), ``<ns>/tendon_state``
(tensions, tendon names) and ``<ns>/truss/markers`` (its ``tendons`` LINE_LIST gives the
tendon vertex pairs when no configuration is known). Times are the header stamps.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from trussbot_core.viewer import Frames, Topology, ViewerError, guess_topology, reorder_tendons, topology_from_scenario

from .conversions import NS_TENDONS, pointcloud2_xyz

SUFFIXES = ("truss/vertices", "tendon_state", "truss/markers")


def _topic_base(topics: set[str], namespace: str, path: Path) -> str:
    """The namespace prefix ('' or '/robot1') whose truss/vertices the bag holds."""
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    if f"{ns}/truss/vertices" in topics:
        return ns
    candidates = sorted(t.removesuffix("/truss/vertices") for t in topics if t.endswith("/truss/vertices"))
    if not namespace.strip("/") and len(candidates) == 1:
        return candidates[0]
    where = f" under namespace {ns}" if ns else ""
    found = ", ".join(f"{c or '/'}" for c in candidates) or "none"
    raise ViewerError(f"{path}: no {ns}/truss/vertices topic{where} (namespaces with truss/vertices: {found}; "
                      "use --namespace)")


def _pairs_from_markers(q: np.ndarray, marker_points: np.ndarray) -> np.ndarray | None:
    """Tendon vertex pairs (T, 2) from a tendons LINE_LIST (2T, 3) drawn at vertex positions ``q``."""
    if len(marker_points) == 0 or len(marker_points) % 2:
        return None
    d = np.linalg.norm(marker_points[:, None, :] - q[None, :, :], axis=2)
    idx = d.argmin(axis=1)
    if float(d[np.arange(len(idx)), idx].max()) > 1e-4:  # not drawn at this frame's vertices
        return None
    return np.asarray(idx.reshape(-1, 2), dtype=np.int64)


def load_bag(path: Path, config: str | None = None, namespace: str = "") -> Frames:
    """Read the frames of the bag at ``path`` (directory or a single .mcap/.db3 file)."""
    from rosbags.highlevel import AnyReader

    from .offline_bag import typestore

    path = Path(path)
    if path.is_file() and (path.parent / "metadata.yaml").is_file():
        path = path.parent  # one file of a bag directory: open the bag
    try:
        reader_cm = AnyReader([path], default_typestore=typestore())
        reader = reader_cm.__enter__()
    except Exception as exc:  # rosbags raises its own error types for every unreadable bag
        raise ViewerError(f"{path}: not a readable rosbag2 ({type(exc).__name__}: {exc})") from None
    try:
        topics = {c.topic for c in reader.connections}
        base = _topic_base(topics, namespace, Path(path))
        wanted = {f"{base}/{s}": s for s in SUFFIXES}
        conns = [c for c in reader.connections if c.topic in wanted]
        times: list[float] = []
        frames: list[np.ndarray] = []
        state_t: list[float] = []
        state_tension: list[np.ndarray] = []
        names: list[str] = []
        marker_points: np.ndarray | None = None
        marker_t = 0.0
        for conn, _ts, raw in reader.messages(connections=conns):
            kind = wanted[conn.topic]
            if kind == "truss/markers" and marker_points is not None:
                continue
            msg: Any = reader.deserialize(raw, conn.msgtype)
            if kind == "truss/vertices":
                times.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
                frames.append(pointcloud2_xyz(msg))
            elif kind == "tendon_state":
                state_t.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
                names = list(msg.names)
                state_tension.append(np.asarray(msg.tensions, dtype=np.float64))
            else:
                for m in msg.markers:
                    if m.ns == NS_TENDONS and len(m.points):
                        marker_points = np.array([[p.x, p.y, p.z] for p in m.points], dtype=np.float64)
                        marker_t = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
    finally:
        reader_cm.__exit__(None, None, None)
    if not frames:
        raise ViewerError(f"{path}: {base}/truss/vertices has no messages")
    sizes = {len(f) for f in frames}
    if len(sizes) != 1 or next(iter(sizes)) % 4:
        raise ViewerError(f"{path}: {base}/truss/vertices clouds have {sorted(sizes)} points; expected one size 4N")
    order = np.argsort(times, kind="stable")
    t = np.asarray(times)[order]
    q = np.asarray(frames, dtype=np.float64)[order]
    notes: list[str] = []

    topo: Topology | None = topology_from_scenario(config) if config else None
    if topo is None and marker_points is not None:
        k = int(np.argmin(np.abs(t - marker_t)))
        pairs = _pairs_from_markers(q[k], marker_points)
        if pairs is not None and (not names or len(names) == len(pairs)):
            topo = Topology(pairs, names or [f"tendon{i}" for i in range(len(pairs))], None, 0.0, "truss/markers")
    if topo is None:
        topo = guess_topology(q.shape[1], names)
    if topo is None:
        notes.append("tendon vertex pairs unknown (no truss/markers, no matching configuration; give --config)")
        topo = Topology(np.zeros((0, 2), dtype=np.int64), [])
    elif names and topo.source != "truss/markers":
        topo = reorder_tendons(topo, names)

    tensions = None
    if state_tension and names and len(topo.tendon_names):
        st = np.asarray(state_t)
        tension_rows = np.asarray([row if len(row) == len(names) else np.zeros(len(names)) for row in state_tension])
        cols = [names.index(n) for n in topo.tendon_names if n in names]
        if len(cols) == len(topo.tendon_names):
            # the tendon state published with (or last before) each vertex frame
            rows = np.clip(np.searchsorted(st, t + 1e-9, side="right") - 1, 0, len(st) - 1)
            tensions = tension_rows[rows][:, cols]
    return Frames(t, q, topo, tensions, str(path), notes)
