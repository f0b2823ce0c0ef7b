"""``bag_recorder``: record chosen topics to a rosbag2 (metadata version 9, MCAP storage by
default) through ``rosbags`` — there is no rosbag2_py on PyPI.

Every ``discovery_period`` s (wall time) the node looks for the requested ``topics`` in the
graph and subscribes (serialized, ``raw=True``) to each one as soon as it has a publisher, with the type
it is published with; messages are written as received (CDR bytes from rclpy), stamped with the
node clock (``use_sim_time:=true``: simulation time). Types must be known to the typestore
(ROS 2 Jazzy standard types + trussbot_msgs); others are skipped with a warning.

SIGINT and SIGTERM close the bag (MCAP summary + ``metadata.yaml``), so it is readable with
everything received up to then. The output directory must not exist; empty ``output`` means
``trussbot_bag_<YYYYmmdd_HHMMSS>`` in the working directory.
"""

from __future__ import annotations

import functools
import sys
import time
from pathlib import Path
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import Writer

from trussbot_ros.offline_bag import STORAGES, open_writer, typestore

from .node_common import ParamTable, declare, run_node

DEFAULT_TOPICS = ["/truss/vertices", "/truss/markers", "/tendon_state", "/tendon_cmd",
                  "/tendon_setpoint", "/tendon_cmd_status", "/gait_status"]

PARAMETERS: ParamTable = {
    "topics": (DEFAULT_TOPICS, "topics to record"),
    "output": ("", "bag directory to create ('' = ./trussbot_bag_<date>_<time>)"),
    "storage": ("mcap", f"storage plugin: {' | '.join(sorted(STORAGES))}"),
    "discovery_period": (0.5, "s between looks for requested topics not yet subscribed"),
    "queue_depth": (1000, "subscription queue depth (messages)"),
}


def ros_to_typestore_name(ros_type: str) -> str:
    """'pkg/msg/Name' stays; 'pkg/Name' -> 'pkg/msg/Name'."""
    parts = ros_type.split("/")
    return ros_type if len(parts) == 3 else f"{parts[0]}/msg/{parts[-1]}"


class BagRecorder(Node):
    """See the module docstring."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("bag_recorder", **node_kwargs)
        p = declare(self, PARAMETERS)
        self.topics = [str(t) for t in p["topics"]]
        if not self.topics or any(not t.startswith("/") for t in self.topics):
            raise ValueError(f"parameter topics: absolute topic names needed, got {self.topics}")
        if p["storage"] not in STORAGES:
            raise ValueError(f"parameter storage: {p['storage']!r} not in {sorted(STORAGES)}")
        self.path = Path(p["output"] or time.strftime("trussbot_bag_%Y%m%d_%H%M%S")).expanduser()
        self.store = typestore()
        self.depth = int(p["queue_depth"])
        self.writer: Writer | None = open_writer(self.path, str(p["storage"]))
        self.connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self._skipped: set[str] = set()
        # graph polling runs on wall time: with use_sim_time the node clock stands still
        # until the first /clock message
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.timer = self.create_timer(float(p["discovery_period"]), self.discover, clock=steady)
        self.get_logger().info(f"bag_recorder: recording {self.topics} to {self.path} ({p['storage']})")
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
        self.connections[topic] = self.writer.add_connection(topic, msgtype, typestore=self.store)
        self.counts[topic] = 0
        self.create_subscription(cls, topic, functools.partial(self._on_message, topic),
                                 self._qos(topic), raw=True)
        self.get_logger().info(f"recording {topic} ({msgtype})")

    def _on_message(self, topic: str, data: bytes) -> None:
        if self.writer is None:
            return
        self.writer.write(self.connections[topic], self.get_clock().now().nanoseconds, data)
        self.counts[topic] += 1

    def close(self) -> None:
        """Finish the bag; idempotent."""
        if self.writer is None:
            return
        writer, self.writer = self.writer, None
        writer.close()
        total = sum(self.counts.values())
        # the context may be shut down already (SIGINT/SIGTERM): no /rosout, plain stderr
        print(f"[bag_recorder] bag closed: {total} messages on {len(self.counts)} topics in {self.path}",
              file=sys.stderr, flush=True)


def _import_message(msgtype: str) -> Any:
    import importlib

    pkg, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run trussbot_ros bag_recorder``."""
    return run_node("bag_recorder", BagRecorder, args)


if __name__ == "__main__":
    sys.exit(main())
