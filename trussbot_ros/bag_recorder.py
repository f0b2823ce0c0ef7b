"""``bag_recorder``: record chosen topics to a rosbag2 (metadata version 9, MCAP storage by
default) through ``rosbags`` — there is no rosbag2_py on PyPI.

Every ``discovery_period`` s (wall time) the node looks for the requested ``topics`` in the
graph and subscribes (serialized, ``raw=True``) to each one as soon as it has a publisher, with the type
it is published with; messages are written as received (CDR bytes from rclpy), stamped with the
node clock (``use_sim_time:=true``: simulation time). Types must be known to the typestore
(ROS 2 Jazzy standard types + trussbot_msgs); others are skipped with a warning.

SIGINT and SIGTERM close the bag (MCAP summary + ``metadata.yaml``), so it is readable with
everything received up to then. Killed hard (SIGKILL), it loses at most the last
``flush_period`` s: what it received is written to disk every ``flush_period`` s (a closed MCAP
chunk / an SQLite commit) and ``trussbot bag reindex DIR`` rebuilds the summary and
``metadata.yaml`` (trussbot_core.bagfile). When the node clock goes backwards (``sim_node``
restarted while recording with ``use_sim_time``), the bag is closed and recording goes on into
``<output>_2`` (then ``_3``, ...), with a warning: runs are never interleaved. The output
directory must not exist; empty ``output`` means ``trussbot_bag_<YYYYmmdd_HHMMSS>`` in the
working directory. Relative ``topics`` resolve in the node's namespace.
"""

from __future__ import annotations

import functools
import sys
import time
from pathlib import Path
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import Writer

from trussbot_core.bagfile import flush
from trussbot_ros.offline_bag import STORAGES, open_writer, typestore

from .node_common import GuardedNode, Interface, Param, ParamTable, declare, run_node, usage

DEFAULT_TOPICS = ["truss/vertices", "truss/markers", "tendon_state", "tendon_cmd",
                  "tendon_setpoint", "tendon_cmd_status", "gait_status"]

PARAMETERS: ParamTable = {
    "topics": Param("string[]", DEFAULT_TOPICS, "topics to record (relative names resolve in the node's namespace)",
                    nonempty=True),
    "output": Param("string", "", "bag directory to create ('' = ./trussbot_bag_<date>_<time>)"),
    "storage": Param("string", "mcap", "storage plugin", choices=tuple(sorted(STORAGES))),
    "discovery_period": Param("double", 0.5, "wall time between looks for requested topics not yet subscribed", "s",
                              positive=True),
    "queue_depth": Param("int", 1000, "subscription queue depth", "messages", minimum=1),
    "flush_period": Param("double", 1.0, "wall time between writes of the buffered messages to disk: a recorder "
                          "killed hard loses at most this much (0: only on close)", "s", minimum=0.0),
}

INTERFACES = [
    Interface("sub", "<topics>", "as published", "publisher's reliability, depth queue_depth",
              "every requested topic once it has a publisher (serialized, written as received)"),
]


def ros_to_typestore_name(ros_type: str) -> str:
    """'pkg/msg/Name' stays; 'pkg/Name' -> 'pkg/msg/Name'."""
    parts = ros_type.split("/")
    return ros_type if len(parts) == 3 else f"{parts[0]}/msg/{parts[-1]}"


def next_bag_path(base: Path) -> Path:
    """``base`` with the first free ``_2``, ``_3``, ... suffix (the next run of a split recording)."""
    k = 2
    while (candidate := base.with_name(f"{base.name}_{k}")).exists():
        k += 1
    return candidate


class BagRecorder(GuardedNode):
    """See the module docstring."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("bag_recorder", **node_kwargs)
        p = declare(self, PARAMETERS)
        try:
            self.topics = list(dict.fromkeys(self.resolve_topic_name(str(t)) for t in p["topics"]))
        except Exception as exc:  # rclpy raises its own errors for invalid names
            raise ValueError(f"parameter topics: {exc}") from exc
        self.base_path = Path(p["output"] or time.strftime("trussbot_bag_%Y%m%d_%H%M%S")).expanduser()
        self.path = self.base_path
        self.storage = str(p["storage"])
        self.store = typestore()
        self.depth = int(p["queue_depth"])
        self.writer: Writer | None = open_writer(self.path, self.storage)
        self.bags: list[Path] = [self.path]
        self.msgtypes: dict[str, str] = {}
        self.connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self.total = 0
        self._last_ns: int | None = None
        self._skipped: set[str] = set()
        # graph polling and flushing run on wall time: with use_sim_time the node clock stands
        # still until the first /clock message
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.timer = self.create_timer(float(p["discovery_period"]), self.discover, clock=steady)
        if float(p["flush_period"]) > 0:
            self.flush_timer = self.create_timer(float(p["flush_period"]), self.flush, clock=steady)
        self.get_logger().info(f"bag_recorder: recording {self.topics} to {self.path} ({self.storage})")
        self.discover()

    def discover(self) -> None:
        """Subscribe to every requested topic that now has a publisher."""
        if self.writer is None:
            return
        for topic in self.topics:
            if topic in self.connections or topic in self._skipped:
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if publishers:
                self._subscribe(topic, publishers[0].topic_type)

    def flush(self) -> None:
        """Write what was received to disk (a SIGKILL then loses only what came after)."""
        if self.writer is not None:
            flush(self.writer)

    def _qos(self, topic: str) -> QoSProfile:
        """Reliable unless a publisher only offers best effort."""
        infos = self.get_publishers_info_by_topic(topic)
        best_effort = any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos)
        return QoSProfile(depth=self.depth, reliability=ReliabilityPolicy.BEST_EFFORT if best_effort
                          else ReliabilityPolicy.RELIABLE)

    def _subscribe(self, topic: str, ros_type: str) -> None:
        msgtype = ros_to_typestore_name(ros_type)
        if msgtype not in self.store.types:
            self.get_logger().warning(f"{topic}: type {ros_type} unknown to the typestore, not recorded")
            self._skipped.add(topic)
            return
        try:
            cls = _import_message(msgtype)
        except (ImportError, AttributeError) as exc:
            self.get_logger().warning(f"{topic}: cannot import {ros_type} ({exc}), not recorded")
            self._skipped.add(topic)
            return
        assert self.writer is not None
        self.msgtypes[topic] = msgtype
        self.connections[topic] = self.writer.add_connection(topic, msgtype, typestore=self.store)
        self.counts[topic] = 0
        self.create_subscription(cls, topic, functools.partial(self._on_message, topic),
                                 self._qos(topic), raw=True)
        self.get_logger().info(f"recording {topic} ({msgtype})")

    def _on_message(self, topic: str, data: bytes) -> None:
        if self.writer is None:
            return
        now = self.get_clock().now().nanoseconds
        if self._last_ns is not None and now < self._last_ns:
            self._split(now)
        self._last_ns = now
        self.writer.write(self.connections[topic], now, data)
        self.counts[topic] += 1
        self.total += 1

    def _split(self, now: int) -> None:
        """Time went backwards (e.g. sim_node restarted: /clock from 0 again): close this bag
        and record on into a new one, so that the two runs never interleave."""
        assert self.writer is not None and self._last_ns is not None
        old, messages = self.path, sum(self.counts.values())
        self.writer.close()
        self.path = next_bag_path(self.base_path)
        self.writer = open_writer(self.path, self.storage)
        self.bags.append(self.path)
        self.connections = {t: self.writer.add_connection(t, m, typestore=self.store) for t, m in self.msgtypes.items()}
        self.counts = dict.fromkeys(self.counts, 0)
        self.get_logger().warning(
            f"time went backwards from {self._last_ns * 1e-9:.3f} s to {now * 1e-9:.3f} s (a restarted "
            f"simulation?): closed {old} ({messages} messages); recording on into {self.path}")

    def close(self) -> None:
        """Finish the bag; idempotent."""
        if self.writer is None:
            return
        writer, self.writer = self.writer, None
        writer.close()
        where = str(self.path) if len(self.bags) == 1 else f"{len(self.bags)} bags ({', '.join(map(str, self.bags))})"
        # the context may be shut down already (SIGINT/SIGTERM): no /rosout, plain stderr
        print(f"[bag_recorder] bag closed: {self.total} messages on {len(self.counts)} topics in {where}",
              file=sys.stderr, flush=True)


def _import_message(msgtype: str) -> Any:
    import importlib

    pkg, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run trussbot_ros bag_recorder``."""
    return run_node("bag_recorder", BagRecorder, args,
                    help_text=usage("bag_recorder", __doc__.split("\n\n")[0], PARAMETERS, INTERFACES))


if __name__ == "__main__":
    sys.exit(main())
