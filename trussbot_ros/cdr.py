"""Serialised ROS 2 messages written straight from numpy arrays: little-endian CDR (XCDR1, the
encoding rmw_fastrtps and rosbag2 use), for messages too large to build as message objects at
the rate a node publishes them.

A ``visualization_msgs/MarkerArray`` of the ring holds ~800 points; rclpy needs one
``geometry_msgs/Point`` object per point and converts each again when it publishes, which
dominates the cost of publishing such an array (``bench/bench_messages.py``). :class:`CdrWriter` appends whole arrays instead (a sequence of points is
one aligned block of float64 triples), and ``rclpy`` publishes the resulting ``bytes`` as they
are (``Publisher.publish`` takes a serialised message). The layout rules: every primitive is
aligned to its size (at most 8) counted from the end of the 4-byte encapsulation header, padding
bytes are zero, a string is its uint32 length including the terminating NUL, then its bytes and
the NUL, and a sequence is its uint32 element count, then its elements.
"""

from __future__ import annotations

import struct

import numpy as np

#: The encapsulation header of little-endian plain CDR (representation identifier CDR_LE).
CDR_LE_HEADER = b"\x00\x01\x00\x00"


class CdrWriter:
    """Appends CDR values to a growing buffer; :meth:`data` is the serialised message."""

    def __init__(self) -> None:
        self._chunks: list[bytes] = [CDR_LE_HEADER]
        self._size = 0  # bytes after the encapsulation header: what alignment is counted from

    def _append(self, raw: bytes) -> None:
        self._chunks.append(raw)
        self._size += len(raw)

    def align(self, size: int) -> None:
        """Zero padding up to the next multiple of ``size`` bytes."""
        pad = -self._size % size
        if pad:
            self._append(bytes(pad))

    def int32(self, value: int) -> None:
        self.align(4)
        self._append(struct.pack("<i", value))

    def uint32(self, value: int) -> None:
        self.align(4)
        self._append(struct.pack("<I", value))

    def boolean(self, value: bool) -> None:
        self._append(b"\x01" if value else b"\x00")

    def string(self, value: str) -> None:
        raw = value.encode()
        self.uint32(len(raw) + 1)
        self._append(raw + b"\x00")

    def float64s(self, values: np.ndarray) -> None:
        """Consecutive float64 values (a struct of doubles, or a sequence of such structs) as one block."""
        flat = np.ascontiguousarray(values, dtype="<f8").ravel()
        if flat.size:
            self.align(8)
            self._append(flat.tobytes())

    def float32s(self, values: np.ndarray) -> None:
        """Consecutive float32 values (e.g. ColorRGBA structs) as one block."""
        flat = np.ascontiguousarray(values, dtype="<f4").ravel()
        if flat.size:
            self.align(4)
            self._append(flat.tobytes())

    def time(self, stamp_ns: int) -> None:
        """builtin_interfaces/Time (or Duration) of ``stamp_ns`` ns: int32 sec, uint32 nanosec."""
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        self.int32(sec)
        self.uint32(nanosec)

    def header(self, stamp_ns: int, frame_id: str) -> None:
        """std_msgs/Header."""
        self.time(stamp_ns)
        self.string(frame_id)

    def data(self) -> bytes:
        return b"".join(self._chunks)
