"""
``replay`` (node name ``replay``): republishes a bag on its original topics
with the original timing, like ``ros2 bag play``, so that the estimator or a
controller can be rerun offline against recorded flows.

    replay --ros-args -p bag_path:=BAG [-p rate:=10.0] [-p start_offset_s:=5.0]
           [-p topics:="['/flow_rates', '/pressure_commands']"] [-p loop:=true]
           [-p publish_clock:=true] [-p wait_for_topics:="['/flow_rates']"]

The serialized messages are published as recorded (no re-encoding), on the
recorded (fully qualified) names -- remap with ``-r`` as usual -- with the
QoS the original publishers offered and history depth ``qos_depth``.  The
parameters are in :mod:`.replay_params`; the timing in
:class:`.playback.Player` (spacing of the log times divided by ``rate``;
``start_offset_s`` skips the bag's first seconds; ``loop`` restarts at the
end); the start, ``/clock`` (the recorded log time, i.e. the simulated time
of a ``use_sim_time`` recording), progress and the end in
:class:`.replay_core.ReplayLoop`.  At the end the node exits
(``exit_when_done``).
"""

from __future__ import annotations

import threading

import rclpy
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg

from microflu_common import ros_edge as rc

from .recorder_node import qos_for
from .replay_core import MAX_SLEEP_S, ReplayLoop, open_player, publications, recovery_warning
from .replay_params import TABLE


class ReplayNode(Node):
    def __init__(self, **kwargs):
        super().__init__("replay", **kwargs)
        v = rc.declare_table(self, TABLE)
        self.add_on_set_parameters_callback(rc.parameter_validator(self, TABLE))
        self.player = open_player(v)
        self.reader = self.player.reader
        warning = recovery_warning(self.reader)
        if warning:
            self.get_logger().warning(warning)
        self.pubs = {t: self.create_publisher(cls, t, qos_for(request, v["qos_depth"]))
                     for t, cls, request in publications(self.reader, self.player.topics)}
        self.clock_pub = (self.create_publisher(ClockMsg, rc.CLOCK, 10)
                          if v["publish_clock"] else None)
        self.loop = ReplayLoop(
            self.player, publish=lambda m: self.pubs[m.topic].publish(m.data),
            publish_clock=None if self.clock_pub is None else self._publish_clock,
            clock_rate_hz=v["clock_rate_hz"], start_delay_s=v["start_delay_s"],
            wait_for_topics=v["wait_for_topics"], wait_timeout_s=v["wait_timeout_s"],
            progress_period_s=v["progress_period_s"], subscribers=self.count_subscribers,
            log=lambda level, text: getattr(self.get_logger(), level)(text))
        self.exit_when_done = v["exit_when_done"]
        self.error: str | None = None
        self._stop = threading.Event()
        self.get_logger().info(
            f"replaying {len(self.pubs)} topics of {self.reader.path} "
            f"({self.reader.duration_s:.1f} s, {self.reader.message_count} messages) at "
            f"x{v['rate']:g}{', looping' if v['loop'] else ''}"
            f"{', publishing /clock' if v['publish_clock'] else ''}")
        # publishing runs in its own thread that sleeps until the next message
        # is due: exact timing, and no executor time taken from other nodes
        self._thread = threading.Thread(target=self._run, name="replay", daemon=True)
        self._thread.start()

    def _publish_clock(self, ns: int) -> None:
        self.clock_pub.publish(ClockMsg(clock=rc.ns_to_stamp(ns)))

    @property
    def finished(self) -> bool:
        return self.loop.finished

    def _run(self) -> None:
        try:
            while not self._stop.is_set() and not self.loop.finished:
                wait = self.loop.tick()
                if not self.loop.finished:
                    self._stop.wait(min(wait, MAX_SLEEP_S))
        except Exception as exc:  # noqa: BLE001 - reported, never silent
            if self._stop.is_set():
                return                       # shutting down: publishers are gone
            self.error = f"{type(exc).__name__}: {exc}"
            self.get_logger().error(f"replay stopped: {self.error}")
            self.loop.finished = True
        if self.loop.finished and self.exit_when_done and not self._stop.is_set():
            rclpy.try_shutdown(context=self.context)     # ends the node's spin

    def on_shutdown(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)

    def destroy_node(self):
        self.on_shutdown()
        return super().destroy_node()


def main(args=None):
    raise SystemExit(rc.run_node(ReplayNode, args))


if __name__ == "__main__":
    main()
