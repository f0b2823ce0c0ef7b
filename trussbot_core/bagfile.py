"""rosbag2 bags on disk, without ROS: keeping an open bag recoverable and rebuilding one that
was not closed (``trussbot bag reindex DIR``, like ``ros2 bag reindex``).

The bags are those rosbags writes (``Writer(path, version=9, storage_plugin=MCAP or SQLITE3)``):
a directory with one ``<name>.mcap`` (or ``.db3``) and ``metadata.yaml``. rosbags keeps the
messages of an MCAP chunk in memory (up to 1 MiB) and writes the summary, the footer and
``metadata.yaml`` only on ``close()``; a process killed hard (SIGKILL, power loss) leaves a file
without them, or an empty one. :func:`flush` (called on a timer by ``bag_recorder``) writes the
pending chunk — or commits the SQLite transaction — so that at most the messages since the last
flush are lost; :func:`reindex` reads back every complete record of such a file and rewrites
the bag with its summary, footer and ``metadata.yaml``.

Only rosbags is needed (pure Python); nothing here imports rclpy.
"""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import sqlite3
import struct
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rosbags.rosbag2 import StoragePlugin, Writer

MCAP_MAGIC = b"\x89MCAP0\r\n"
# MCAP opcodes (https://mcap.dev/spec)
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_DATA_END = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x0F


class BagfileError(ValueError):
    """A bag directory cannot be reindexed (not a bag, nothing readable, unsupported)."""


# ==================================================================================== flushing
def flush(writer: Writer) -> bool:
    """Put everything ``writer`` (an open rosbags Writer) has received on disk: the pending
    MCAP chunk is closed and written, or the SQLite transaction committed. Returns False if
    there was nothing to do. Relies on rosbags' storage internals (checked, 0.10–0.11)."""
    storage: Any = getattr(writer, "storage", None)
    if storage is None:
        return False
    chunk = getattr(storage, "chunk", None)
    if chunk is not None and hasattr(storage, "close_chunk") and hasattr(storage, "bio"):
        if not chunk.msgs:  # only schemas/channels pending: written with the first messages
            return False
        storage.close_chunk()
        storage.bio.flush()
        return True
    conn = getattr(storage, "conn", None)
    if isinstance(conn, sqlite3.Connection):
        if not conn.in_transaction:
            return False
        conn.commit()
        return True
    return False


# ==================================================================================== reading
@dataclass
class _Channel:
    topic: str
    msgtype: str
    encoding: str
    msgdef: str
    qos: str = ""


@dataclass
class Recovered:
    """What a damaged (or complete) bag file holds: channels by id and (channel, time, data)."""

    channels: dict[int, _Channel] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    dropped_bytes: int = 0
    complete: bool = False


def _string(buf: io.BytesIO) -> str:
    (n,) = struct.unpack("<I", _exact(buf, 4))
    return _exact(buf, n).decode()


def _exact(buf: io.BytesIO, n: int) -> bytes:
    data = buf.read(n)
    if len(data) != n:
        raise EOFError
    return data


def _records(buf: io.BytesIO) -> Iterator[tuple[int, bytes]]:
    """(opcode, body) of every complete record; stops at the end or a truncated record."""
    while True:
        head = buf.read(9)
        if len(head) < 9:
            return
        op, length = struct.unpack("<BQ", head)
        body = buf.read(length)
        if len(body) < length:
            raise EOFError
        yield op, body


def _decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return bytes(zstandard.ZstdDecompressor().decompress(data, max_output_size=size))
    if compression == "lz4":
        import lz4.frame

        return bytes(lz4.frame.decompress(data))
    raise BagfileError(f"chunk compression {compression!r} not supported")


def _read_record(op: int, body: bytes, schemas: dict[int, tuple[str, str]], out: Recovered) -> None:
    buf = io.BytesIO(body)
    if op == OP_SCHEMA:
        (sid,) = struct.unpack("<H", _exact(buf, 2))
        name, _encoding = _string(buf), _string(buf)
        (n,) = struct.unpack("<I", _exact(buf, 4))
        schemas[sid] = (name, _exact(buf, n).decode())
    elif op == OP_CHANNEL:
        cid, sid = struct.unpack("<HH", _exact(buf, 4))
        topic, encoding = _string(buf), _string(buf)
        (size,) = struct.unpack("<I", _exact(buf, 4))
        meta = io.BytesIO(_exact(buf, size))
        metadata = {}
        while meta.tell() < size:
            key = _string(meta)
            metadata[key] = _string(meta)
        name, msgdef = schemas.get(sid, ("", ""))
        out.channels[cid] = _Channel(topic, name, encoding, msgdef, metadata.get("offered_qos_profiles", ""))
    elif op == OP_MESSAGE:
        cid, _seq, log_time, _pub = struct.unpack("<HIQQ", _exact(buf, 22))
        out.messages.append((cid, log_time, buf.read()))
    elif op == OP_CHUNK:
        _start, _end, size, _crc = struct.unpack("<QQQI", _exact(buf, 28))
        compression = _string(buf)
        (n,) = struct.unpack("<Q", _exact(buf, 8))
        inner = io.BytesIO(_decompress(_exact(buf, n), compression, size))
        for inner_op, inner_body in _records(inner):
            _read_record(inner_op, inner_body, schemas, out)


def read_mcap(path: Path) -> Recovered:
    """Every complete record of an MCAP file, also one without summary and footer."""
    data = path.read_bytes()
    out = Recovered()
    if len(data) < len(MCAP_MAGIC) or not data.startswith(MCAP_MAGIC):
        raise BagfileError(f"{path}: not an MCAP file ({len(data)} bytes" +
                           (", empty: nothing was flushed before the recorder ended)" if not data else ")"))
    buf = io.BytesIO(data)
    buf.seek(len(MCAP_MAGIC))
    schemas: dict[int, tuple[str, str]] = {}
    offset = buf.tell()
    try:
        for op, body in _records(buf):
            if op in (OP_DATA_END, OP_FOOTER):
                out.complete = True
                break
            _read_record(op, body, schemas, out)
            offset = buf.tell()
    except (EOFError, struct.error, UnicodeDecodeError):
        pass
    if not out.complete:
        out.dropped_bytes = len(data) - offset
    return out


def read_sqlite(path: Path) -> Recovered:
    """Topics, definitions and committed messages of a rosbag2 SQLite file."""
    out = Recovered(complete=True)
    con = sqlite3.connect(str(path))  # read-write: a hot journal of a killed writer is rolled back
    try:
        defs: dict[str, str] = {}
        with contextlib.suppress(sqlite3.DatabaseError):  # older bags have no definitions table
            defs = dict(con.execute("SELECT topic_type, encoded_message_definition FROM message_definitions"))
        for tid, name, msgtype, encoding, qos in con.execute(
                "SELECT id, name, type, serialization_format, offered_qos_profiles FROM topics"):
            out.channels[int(tid)] = _Channel(name, msgtype, encoding, defs.get(msgtype, ""), qos or "")
        out.messages = [(int(t), int(ts), bytes(d)) for t, ts, d in
                        con.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY id")]
    except sqlite3.DatabaseError as exc:
        raise BagfileError(f"{path}: not a readable rosbag2 SQLite file: {exc}") from exc
    finally:
        con.close()
    return out


# ================================================================================== rewriting
def _qos_profiles(text: str) -> list[Any]:
    """QoS profiles of a channel's ``offered_qos_profiles`` (empty if they cannot be parsed)."""
    if not text:
        return []
    try:
        from rosbags.rosbag2.storage_mcap import get_qos

        meta = io.BytesIO()
        for part in ("offered_qos_profiles", text):
            raw = part.encode()
            meta.write(struct.pack("<I", len(raw)) + raw)
        return list(get_qos(meta.getvalue()))
    except Exception:  # an unparseable or older QoS text is not worth losing the bag over
        return []


def _rihs01(msgtype: str, msgdef: str) -> str:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    if msgdef:
        with contextlib.suppress(Exception):  # the Jazzy store may know it anyway
            store.register(get_types_from_msg(msgdef, msgtype))
    return str(store.hash_rihs01(msgtype))


@dataclass(frozen=True)
class ReindexResult:
    path: Path
    storage: str
    messages: int
    topics: dict[str, int]
    dropped_bytes: int
    was_complete: bool

    def summary(self) -> str:
        state = "was complete" if self.was_complete else (
            f"was not closed; {self.dropped_bytes} bytes of an incomplete last record dropped"
            if self.dropped_bytes else "was not closed")
        topics = ", ".join(f"{t} {n}" for t, n in sorted(self.topics.items())) or "no topics"
        return f"{self.path}: rebuilt ({self.storage}; {state}): {self.messages} messages ({topics})"


def _bag_file(path: Path) -> tuple[Path, str]:
    if not path.is_dir():
        raise BagfileError(f"{path}: no such bag directory")
    files = sorted(path.glob("*.mcap")) + sorted(path.glob("*.db3"))
    if not files:
        raise BagfileError(f"{path}: no .mcap or .db3 file in it")
    if len(files) > 1:
        raise BagfileError(f"{path}: {len(files)} storage files ({', '.join(f.name for f in files)}); "
                           "reindex handles single-file bags (what bag_recorder writes)")
    return files[0], "mcap" if files[0].suffix == ".mcap" else "sqlite3"


def reindex(path: str | Path) -> ReindexResult:
    """Rebuild the bag directory ``path``: read every complete message of its storage file and
    write it again with a summary, a footer and ``metadata.yaml`` (the storage file is replaced
    only once the new one is complete). BagfileError if nothing can be read."""
    path = Path(path)
    file, storage = _bag_file(path)
    recovered = read_mcap(file) if storage == "mcap" else read_sqlite(file)
    if not recovered.channels:
        raise BagfileError(f"{file}: no channel record could be read (nothing recoverable)")
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    tmp_root = Path(tempfile.mkdtemp(prefix=".reindex-", dir=path.parent))
    try:
        tmp = tmp_root / path.name  # same name: same storage file name and metadata paths
        writer = Writer(tmp, version=9, storage_plugin=plugin)
        writer.open()
        connections = {}
        for cid, ch in sorted(recovered.channels.items()):
            connections[cid] = writer.add_connection(
                ch.topic, ch.msgtype, msgdef=ch.msgdef, rihs01=_rihs01(ch.msgtype, ch.msgdef),
                serialization_format=ch.encoding or "cdr", offered_qos_profiles=_qos_profiles(ch.qos))
        topics: dict[str, int] = {}
        count = 0
        for cid, stamp, data in sorted(recovered.messages, key=lambda m: m[1]):
            if cid not in connections:
                continue  # a message whose channel record was lost
            writer.write(connections[cid], stamp, data)
            topics[recovered.channels[cid].topic] = topics.get(recovered.channels[cid].topic, 0) + 1
            count += 1
        writer.close()
        new_file = tmp / file.name
        if not new_file.is_file():
            raise BagfileError(f"{path}: the rewritten storage file is not {file.name}")
        os.replace(new_file, file)
        os.replace(tmp / "metadata.yaml", path / "metadata.yaml")
    finally:
        shutil.rmtree(tmp_root, ignore_errors=True)
    return ReindexResult(path, storage, count, topics, recovered.dropped_bytes, recovered.complete)
