"""In-process rclpy test harness: one executor on the test's Context, a probe node that records
messages per topic, publishers and service calls, and ``spin_until``."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy


class Harness:
    def __init__(self, ctx: Any) -> None:
        self.ctx = ctx
        self.executor = SingleThreadedExecutor(context=ctx)
        self.probe = rclpy.create_node("test_probe", context=ctx)
        self.executor.add_node(self.probe)
        self.received: dict[str, list[Any]] = {}
        self._publishers: dict[str, Any] = {}
        self.nodes: list[Node] = []

    def add(self, node: Node) -> Node:
        self.executor.add_node(node)
        self.nodes.append(node)
        return node

    def listen(self, msg_type: Any, topic: str, best_effort: bool = False) -> list[Any]:
        box = self.received.setdefault(topic, [])
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT if best_effort
                         else ReliabilityPolicy.RELIABLE)
        self.probe.create_subscription(msg_type, topic, box.append, qos)
        return box

    def publish(self, topic: str, msg: Any) -> None:
        if topic not in self._publishers:
            self._publishers[topic] = self.probe.create_publisher(type(msg), topic, 10)
            self.spin_until(lambda: self._publishers[topic].get_subscription_count() > 0, 5.0,
                            f"a subscriber on {topic}")
        self._publishers[topic].publish(msg)

    def spin_until(self, predicate: Callable[[], bool], timeout: float = 10.0, what: str = "condition") -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            assert time.monotonic() < deadline, f"timed out waiting for {what}"
            self.executor.spin_once(timeout_sec=0.01)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def call(self, srv_type: Any, name: str, request: Any, timeout: float = 10.0) -> Any:
        client = self.probe.create_client(srv_type, name)
        self.spin_until(client.service_is_ready, timeout, f"service {name}")
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f"response of {name}")
        return future.result()

    def close(self) -> None:
        self.executor.shutdown()
        for node in self.nodes:
            node.destroy_node()
        self.probe.destroy_node()
