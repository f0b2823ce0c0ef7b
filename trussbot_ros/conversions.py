"""Truss state → ROS messages: the vertex cloud, the RViz markers, tendon state and commands.

* ``/truss/vertices``: sensor_msgs/PointCloud2, one point per vertex (row ``k`` of ``q``),
  fields x, y, z float32 little-endian, ``height`` 1, dense (built without sensor_msgs_py).
* ``/truss/markers``: visualization_msgs/MarkerArray of three markers, always with the same
  namespaces and ids (so RViz updates them in place): ``edges`` (LINE_LIST, the 6 edges of every
  module), ``faces`` (TRIANGLE_LIST, the 4 faces of every module, wound outwards, translucent)
  and ``tendons`` (LINE_LIST, one segment per tendon, per-vertex colours from its tension:
  grey when slack, green → yellow → red up to ``tension_scale`` N). Identity poses (unit
  quaternion), non-zero scales, frame ``world`` by default.

The builders are message-library agnostic: they create messages through a
:class:`MessageFactory`, either :class:`RclpyMessages` (the nodes) or :class:`RosbagsMessages`
(rosbags typestore classes, for offline bags in ``trussbot_ros.offline_bag``).
:func:`marker_array_cdr` writes the same MarkerArray as CDR bytes straight from its arrays
(``trussbot_ros.cdr``), which a publisher or bag writer takes as they are: what sim_node and the
offline bag writer publish. This module imports neither rclpy nor rosbags at module level.
"""

from __future__ import annotations

import array
import importlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

import numpy as np

from .cdr import CdrWriter

FRAME_ID = "world"
NS_EDGES, NS_FACES, NS_TENDONS = "edges", "faces", "tendons"
MARKER_ID = 0
LINE_LIST, TRIANGLE_LIST = 5, 11  # visualization_msgs/Marker types
ADD, DELETE = 0, 2
FLOAT32 = 7  # sensor_msgs/PointField datatype
EDGE_COLOUR = (0.75, 0.75, 0.78, 1.0)
FACE_COLOUR = (0.25, 0.45, 0.85, 0.35)
SLACK_COLOUR = (0.6, 0.6, 0.6, 1.0)
#: Tetrahedron faces (corner indices) and the corner opposite each.
FACES = np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]])
OPPOSITE = np.array([3, 2, 1, 0])


class MessageFactory(Protocol):
    """Creates messages of one library by ROS type name (``pkg/msg/Name``)."""

    def new(self, msgtype: str, **fields: Any) -> Any: ...
    def uint8_array(self, data: bytes) -> Any: ...
    def float64_array(self, values: Sequence[float] | np.ndarray) -> Any: ...
    def points(self, xyz: np.ndarray) -> list[Any]: ...
    def colours(self, rgba: np.ndarray) -> list[Any]: ...


class RclpyMessages:
    """rclpy message classes (imported on first use)."""

    def __init__(self) -> None:
        self._classes: dict[str, Any] = {}

    def cls(self, msgtype: str) -> Any:
        if msgtype not in self._classes:
            pkg, _, name = msgtype.split("/")
            self._classes[msgtype] = getattr(importlib.import_module(f"{pkg}.msg"), name)
        return self._classes[msgtype]

    def new(self, msgtype: str, **fields: Any) -> Any:
        return self.cls(msgtype)(**fields)

    def uint8_array(self, data: bytes) -> Any:
        return array.array("B", data)

    def float64_array(self, values: Sequence[float] | np.ndarray) -> Any:
        return array.array("d", np.asarray(values, dtype=float).tobytes())

    def points(self, xyz: np.ndarray) -> list[Any]:
        point = self.cls("geometry_msgs/msg/Point")
        return [point(x=x, y=y, z=z) for x, y, z in np.asarray(xyz, dtype=float).tolist()]

    def colours(self, rgba: np.ndarray) -> list[Any]:
        colour = self.cls("std_msgs/msg/ColorRGBA")
        return [colour(r=r, g=g, b=b, a=a) for r, g, b, a in np.asarray(rgba, dtype=float).tolist()]


class RosbagsMessages:
    """rosbags typestore classes; fields not given get ROS defaults (zeros, empty)."""

    _NUMPY: ClassVar[dict[str, Any]] = {"bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8,
              "uint8": np.uint8, "int16": np.int16, "uint16": np.uint16, "int32": np.int32,
              "uint32": np.uint32, "int64": np.int64, "uint64": np.uint64,
              "float32": np.float32, "float64": np.float64}

    def __init__(self, typestore: Any) -> None:
        self.typestore = typestore

    def _default(self, node: tuple[Any, Any]) -> Any:
        kind, detail = int(node[0]), node[1]
        if kind == 1:  # BASE
            name = detail[0]
            return "" if name in ("string", "wstring") else (False if name == "bool" else 0)
        if kind == 2:  # NAME
            return self.new(detail)
        sub, length = detail
        if int(sub[0]) == 1 and sub[1][0] in self._NUMPY:
            return np.zeros(length if kind == 3 else 0, dtype=self._NUMPY[sub[1][0]])
        return [self._default(sub) for _ in range(length)] if kind == 3 else []

    def new(self, msgtype: str, **fields: Any) -> Any:
        _, defs = self.typestore.fielddefs[msgtype]
        for name, node in defs:
            if name not in fields:
                fields[name] = self._default(node)
        return self.typestore.types[msgtype](**fields)

    def uint8_array(self, data: bytes) -> Any:
        return np.frombuffer(data, dtype=np.uint8).copy()

    def float64_array(self, values: Sequence[float] | np.ndarray) -> Any:
        return np.array(values, dtype=np.float64)

    def points(self, xyz: np.ndarray) -> list[Any]:
        point = self.typestore.types["geometry_msgs/msg/Point"]
        return [point(x=x, y=y, z=z) for x, y, z in np.asarray(xyz, dtype=float).tolist()]

    def colours(self, rgba: np.ndarray) -> list[Any]:
        colour = self.typestore.types["std_msgs/msg/ColorRGBA"]
        return [colour(r=r, g=g, b=b, a=a) for r, g, b, a in np.asarray(rgba, dtype=float).tolist()]


# --------------------------------------------------------------------------------- headers
def seconds_to_ns(t: float) -> int:
    return round(float(t) * 1e9)


def header(f: MessageFactory, stamp_ns: int, frame_id: str = FRAME_ID) -> Any:
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    stamp = f.new("builtin_interfaces/msg/Time", sec=sec, nanosec=nanosec)
    return f.new("std_msgs/msg/Header", stamp=stamp, frame_id=frame_id)


# ----------------------------------------------------------------------------- point cloud
def pointcloud2(f: MessageFactory, q: np.ndarray, stamp_ns: int, frame_id: str = FRAME_ID) -> Any:
    """PointCloud2 of the (V, 3) vertices ``q`` (m): float32 x, y, z, little-endian."""
    xyz = np.ascontiguousarray(np.asarray(q, dtype="<f4").reshape(-1, 3))
    fields = [f.new("sensor_msgs/msg/PointField", name=n, offset=4 * k, datatype=FLOAT32, count=1)
              for k, n in enumerate("xyz")]
    return f.new("sensor_msgs/msg/PointCloud2", header=header(f, stamp_ns, frame_id), height=1,
                 width=len(xyz), fields=fields, is_bigendian=False, point_step=12,
                 row_step=12 * len(xyz), data=f.uint8_array(xyz.tobytes()),
                 is_dense=bool(np.all(np.isfinite(xyz))))


#: PointField datatype -> numpy type character (sensor_msgs/PointField constants)
POINTFIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


def pointcloud2_xyz(msg: Any) -> np.ndarray:
    """(V, 3) float64 x, y, z of a PointCloud2 (any library): fields of any numeric datatype at
    any offset, little- or big-endian (``is_bigendian``), rows of ``row_step`` bytes."""
    fields = {fld.name: fld for fld in msg.fields}
    missing = [n for n in "xyz" if n not in fields]
    if missing:
        raise ValueError(f"PointCloud2 has no field(s) {missing}; fields: {sorted(fields)}")
    order = ">" if msg.is_bigendian else "<"
    step = int(msg.point_step)
    width, height = int(msg.width), int(msg.height) or 1
    row_step = int(msg.row_step) or step * width
    data = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    rows = data[: row_step * height].reshape(height, row_step)[:, : step * width]
    raw = np.ascontiguousarray(rows).reshape(-1, step)
    cols = []
    for n in "xyz":
        fld = fields[n]
        if int(fld.datatype) not in POINTFIELD_TYPES:
            raise ValueError(f"PointCloud2 field {n}: unknown datatype {fld.datatype}")
        dtype = np.dtype(order + POINTFIELD_TYPES[int(fld.datatype)])
        off = int(fld.offset)
        cols.append(raw[:, off:off + dtype.itemsize].copy().view(dtype).ravel())
    return np.stack(cols, axis=1).astype(float)


# --------------------------------------------------------------------------------- markers
def edge_segments(q: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(2E, 3) LINE_LIST points of the (E, 2) vertex-index pairs ``edges``."""
    return np.asarray(q)[np.asarray(edges, dtype=np.int64).reshape(-1)]


def face_triangles(q: np.ndarray) -> np.ndarray:
    """(12N, 3) TRIANGLE_LIST points: every module's 4 faces, wound outwards."""
    m = np.asarray(q, dtype=float).reshape(-1, 4, 3)
    tri = m[:, FACES]                                    # (N, 4, 3, 3)
    normal = np.cross(tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0])
    inward = np.einsum("nfk,nfk->nf", normal, m[:, OPPOSITE] - tri[:, :, 0]) > 0
    tri[inward] = tri[inward][:, [0, 2, 1]]
    return np.asarray(tri.reshape(-1, 3))


def tension_colours(tensions: np.ndarray, tension_scale: float) -> np.ndarray:
    """(T, 4) RGBA per tendon: grey if slack, else green → yellow → red at ``tension_scale`` N."""
    t = np.asarray(tensions, dtype=float)
    s = np.clip(np.where(np.isfinite(t), t, 0.0) / max(float(tension_scale), 1e-12), 0.0, 1.0)
    rgba = np.stack([np.clip(2.0 * s, 0, 1), np.clip(2.0 * (1.0 - s), 0, 1),
                     np.full_like(s, 0.1), np.ones_like(s)], axis=1)
    rgba[~(t > 0.0)] = SLACK_COLOUR
    return rgba


@dataclass(frozen=True)
class MarkerContent:
    """One marker of the truss's MarkerArray, as far as the three differ: namespace ``ns``,
    ``kind`` (LINE_LIST or TRIANGLE_LIST), ``scale`` (m), ``colour`` RGBA, ``points`` (K, 3) m
    and per-point ``colours`` (K, 4) RGBA or None. Empty points make it a DELETE."""

    ns: str
    kind: int
    scale: tuple[float, float, float]
    colour: tuple[float, float, float, float]
    points: np.ndarray
    colours: np.ndarray | None = None

    @property
    def action(self) -> int:
        return ADD if len(self.points) else DELETE


def marker_contents(q: np.ndarray, edges: np.ndarray, tendon_pairs: np.ndarray, tensions: np.ndarray, *,
                    line_width: float = 0.002, tendon_width: float = 0.0015,
                    tension_scale: float = 2.0) -> list[MarkerContent]:
    """The edges, faces and tendons markers of the state ``q`` (V, 3) m: ``edges`` (E, 2) and
    ``tendon_pairs`` (T, 2) vertex indices, ``tensions`` (T,) N."""
    tendon_points = edge_segments(q, tendon_pairs).reshape(-1, 3)
    colours = np.repeat(tension_colours(tensions, tension_scale), 2, axis=0)
    return [
        MarkerContent(NS_EDGES, LINE_LIST, (line_width,) * 3, EDGE_COLOUR, edge_segments(q, edges)),
        MarkerContent(NS_FACES, TRIANGLE_LIST, (1.0, 1.0, 1.0), FACE_COLOUR, face_triangles(q)),
        MarkerContent(NS_TENDONS, LINE_LIST, (tendon_width,) * 3, (1.0, 1.0, 1.0, 1.0), tendon_points, colours),
    ]


def _marker(f: MessageFactory, hdr: Any, content: MarkerContent) -> Any:
    pose = f.new("geometry_msgs/msg/Pose",
                 position=f.new("geometry_msgs/msg/Point", x=0.0, y=0.0, z=0.0),
                 orientation=f.new("geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=0.0, w=1.0))
    r, g, b, a = (float(c) for c in content.colour)
    sx, sy, sz = content.scale
    return f.new(
        "visualization_msgs/msg/Marker", header=hdr, ns=content.ns, id=MARKER_ID, type=content.kind,
        action=content.action, pose=pose,
        scale=f.new("geometry_msgs/msg/Vector3", x=sx, y=sy, z=sz),
        color=f.new("std_msgs/msg/ColorRGBA", r=r, g=g, b=b, a=a),
        lifetime=f.new("builtin_interfaces/msg/Duration", sec=0, nanosec=0), frame_locked=False,
        points=f.points(content.points),
        colors=f.colours(content.colours) if content.colours is not None else [])


def marker_array(f: MessageFactory, q: np.ndarray, edges: np.ndarray, tendon_pairs: np.ndarray,
                 tensions: np.ndarray, stamp_ns: int, *, frame_id: str = FRAME_ID,
                 line_width: float = 0.002, tendon_width: float = 0.0015,
                 tension_scale: float = 2.0) -> Any:
    """MarkerArray (edges, faces, tendons) of the state ``q`` (see the module docstring).

    ``edges`` (E, 2) and ``tendon_pairs`` (T, 2) are vertex indices; ``tensions`` (T,) N. A
    truss without tendons gets a DELETE for the ``tendons`` marker (same id every time)."""
    hdr = header(f, stamp_ns, frame_id)
    contents = marker_contents(q, edges, tendon_pairs, tensions, line_width=line_width,
                               tendon_width=tendon_width, tension_scale=tension_scale)
    return f.new("visualization_msgs/msg/MarkerArray", markers=[_marker(f, hdr, c) for c in contents])


def marker_array_cdr(q: np.ndarray, edges: np.ndarray, tendon_pairs: np.ndarray,
                     tensions: np.ndarray, stamp_ns: int, *, frame_id: str = FRAME_ID,
                     line_width: float = 0.002, tendon_width: float = 0.0015,
                     tension_scale: float = 2.0) -> bytes:
    """:func:`marker_array`'s message, serialised (CDR, ``trussbot_ros.cdr``) from its arrays
    without a message object per point: what a publisher or a bag writer takes as it is."""
    contents = marker_contents(q, edges, tendon_pairs, tensions, line_width=line_width,
                               tendon_width=tendon_width, tension_scale=tension_scale)
    w = CdrWriter()
    w.uint32(len(contents))
    for c in contents:
        _write_marker(w, c, stamp_ns, frame_id)
    return w.data()


def _write_marker(w: CdrWriter, c: MarkerContent, stamp_ns: int, frame_id: str) -> None:
    """One visualization_msgs/Marker (Jazzy's fields, in order) of ``c``; the fields the truss
    does not use at their defaults."""
    w.header(stamp_ns, frame_id)
    w.string(c.ns)
    for value in (MARKER_ID, c.kind, c.action):
        w.int32(value)
    w.float64s(np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]))  # pose: origin, unit quaternion
    w.float64s(np.asarray(c.scale, dtype=float))
    w.float32s(np.asarray(c.colour, dtype=float))
    w.time(0)  # lifetime: forever
    w.boolean(False)  # frame_locked
    w.uint32(len(c.points))
    w.float64s(c.points)
    colours = np.zeros((0, 4)) if c.colours is None else c.colours
    w.uint32(len(colours))
    w.float32s(colours)
    w.string("")  # texture_resource
    w.header(0, "")  # texture (sensor_msgs/CompressedImage): header, format, data
    w.string("")
    w.uint32(0)
    w.uint32(0)  # uv_coordinates
    w.string("")  # text
    w.string("")  # mesh_resource
    w.string("")  # mesh_file (visualization_msgs/MeshFile): filename, data
    w.uint32(0)
    w.boolean(False)  # mesh_use_embedded_materials


# --------------------------------------------------------------------------- tendon messages
def tendon_state(f: MessageFactory, names: Sequence[str], max_lengths: np.ndarray,
                 lengths: np.ndarray, tensions: np.ndarray, stamp_ns: int,
                 frame_id: str = FRAME_ID) -> Any:
    """trussbot_msgs/TendonState: maximum and actual lengths (m), tensions (N)."""
    return f.new("trussbot_msgs/msg/TendonState", header=header(f, stamp_ns, frame_id),
                 names=[str(n) for n in names], max_lengths=f.float64_array(max_lengths),
                 lengths=f.float64_array(lengths), tensions=f.float64_array(tensions))


def tendon_command(f: MessageFactory, names: Sequence[str], lengths: Sequence[float],
                   stamp_ns: int, frame_id: str = "") -> Any:
    """trussbot_msgs/TendonCommand: maximum lengths l_k (m) by name."""
    return f.new("trussbot_msgs/msg/TendonCommand", header=header(f, stamp_ns, frame_id),
                 names=[str(n) for n in names], lengths=f.float64_array(lengths))
