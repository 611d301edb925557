"""
The experiment runner's eyes on the ROS graph: a small rclpy node in the
runner's process (``experiment_runner``, a private context) that follows the
simulated time on ``/clock``, counts subscribers, tells whether the recorder
has subscribed to a topic, and reads a remote parameter.  It only observes:
it publishes nothing and sets nothing.
"""

from __future__ import annotations

import time

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rosgraph_msgs.msg import Clock

from microflu_common.ros_edge import CLOCK, CLOCK_QOS, stamp_to_seconds

from .recorder_node import taps_node_name

#: wall seconds a parameter read may take before it counts as "not yet"
PARAMETER_TIMEOUT_S = 2.0


class GraphWatch:
    """Sim time, graph readiness and remote parameters for the runner."""

    def __init__(self, name: str = "experiment_runner"):
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.sim_time_s = -1.0
        self.node.create_subscription(Clock, CLOCK, self._on_clock, CLOCK_QOS)
        self._param_clients: dict[str, AsyncParameterClient] = {}

    def _on_clock(self, msg) -> None:
        self.sim_time_s = stamp_to_seconds(msg.clock)

    def spin(self, seconds: float) -> None:
        """Handle callbacks for ``seconds`` of wall time."""
        end = time.monotonic() + seconds
        while True:
            self.executor.spin_once(timeout_sec=max(0.0, min(0.02, end - time.monotonic())))
            if time.monotonic() >= end:
                return

    def present(self, node_names, recorder: str = "recorder") -> list[str]:
        """
        Those of ``node_names`` (and the recorder's taps node) that are in
        the ROS graph.
        """
        wanted = set(node_names) | {taps_node_name(recorder)}
        return sorted(wanted & set(self.node.get_node_names()))

    def subscribers(self, topic: str) -> int:
        return self.node.count_subscribers(topic)

    def subscribed_by(self, topic: str, node_names) -> bool:
        """Whether one of ``node_names`` has a subscription on ``topic``."""
        return any(i.node_name in node_names
                   for i in self.node.get_subscriptions_info_by_topic(topic))

    def recorder_listens(self, topics, recorder: str = "recorder") -> bool:
        """Whether the recorder (or its taps node) subscribes every topic."""
        names = {recorder, taps_node_name(recorder)}
        return all(self.subscribed_by(t, names) for t in topics)

    def parameter(self, node_name: str, param: str):
        """Current value of a remote parameter, or None if not reachable yet."""
        client = self._param_clients.get(node_name)
        if client is None:
            client = AsyncParameterClient(self.node, node_name)
            self._param_clients[node_name] = client
        if not client.services_are_ready():
            return None
        future = client.get_parameters([param])
        end = time.monotonic() + PARAMETER_TIMEOUT_S
        while not future.done() and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)
        if not future.done() or future.result() is None or not future.result().values:
            return None
        return parameter_value_to_python(future.result().values[0])

    def close(self) -> None:
        self.node.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)
