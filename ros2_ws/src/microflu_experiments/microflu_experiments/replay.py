"""``replay`` (node name ``replay``): republishes a bag on its original topics
with the original timing, like ``ros2 bag play``, so that the estimator or a
controller can be rerun offline against recorded flows.

    replay --ros-args -p bag_path:=BAG [-p rate:=10.0] [-p start_offset_s:=5.0]
           [-p topics:="['/flow_rates', '/pressure_commands']"] [-p loop:=true]
           [-p publish_clock:=true] [-p wait_for_topics:="['/flow_rates']"]

* The serialized messages are published as recorded (no re-encoding), on the
  recorded (fully qualified) names -- remap with ``-r`` as usual -- with the
  QoS the original publishers offered (reliability and durability when all
  offers agree, else reliable / volatile) and history depth ``qos_depth``.
* Timing: :class:`microflu_experiments.playback.Player` (spacing of the log
  times divided by ``rate``; ``start_offset_s`` skips the bag's first
  seconds; ``loop`` restarts at the end).
* ``publish_clock``: ``/clock`` carries the bag time (the recorded log time,
  i.e. the simulated time of a ``use_sim_time`` recording) at
  ``clock_rate_hz`` and right before each message, so nodes run with
  ``use_sim_time:=true`` see the recorded timeline.  A recorded ``/clock``
  topic is then not replayed.
* Start: after ``start_delay_s`` (wall) and once every topic of
  ``wait_for_topics`` has a subscriber (at most ``wait_timeout_s``).
* Progress is logged every ``progress_period_s``; at the end the node exits
  (``exit_when_done``).
"""

from __future__ import annotations

import math
import threading
import time

import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

from microflu_common import ros_edge as rc

from .bag import BagError, BagReader
from .msgdefs import DefinitionError, message_class
from .playback import Player

WAIT_POLL_S = 0.02      # s, while waiting to start
MAX_SLEEP_S = 0.05      # s, longest sleep of the playback thread
#: wall seconds to keep the node alive after the last message (delivery)
DRAIN_S = 0.5


def qos_for_offers(offers: list[dict], depth: int) -> QoSProfile:
    """rosbag2's adapt_offer_to_recorded_offers: the recorded publishers'
    reliability and durability when they all agree, else reliable/volatile."""
    rel = {o.get("reliability") for o in offers}
    dur = {o.get("durability") for o in offers}
    reliability = ReliabilityPolicy.RELIABLE
    durability = DurabilityPolicy.VOLATILE
    if len(rel) == 1 and len(dur) == 1:
        if rel == {"best_effort"} or rel == {2}:
            reliability = ReliabilityPolicy.BEST_EFFORT
        if dur == {"transient_local"} or dur == {1}:
            durability = DurabilityPolicy.TRANSIENT_LOCAL
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                      durability=durability)


class ReplayNode(Node):
    def __init__(self, **kwargs):
        super().__init__("replay", **kwargs)
        p, d = self.declare_parameter, rc.describe
        bag_path = p("bag_path", "", d("Bag directory or .mcap file to play",
                                       read_only=True)).value
        rate = p("rate", 1.0, d("Playback speed factor (10 = ten times faster)",
                                read_only=True, float_range=(1.0e-3, 1.0e4))).value
        offset = p("start_offset_s", 0.0, d("Skip this many seconds of the bag (s, bag time)",
                                            read_only=True, float_range=(0.0, 1.0e9))).value
        topics = p("topics", Parameter.Type.STRING_ARRAY, d(
            "Bag topics to play (fully qualified); empty = all", read_only=True)).value or []
        loop = p("loop", False, d("Restart at the end", read_only=True)).value
        self.publish_clock = p("publish_clock", False, d(
            "Publish /clock with the bag time", read_only=True)).value
        clock_rate = p("clock_rate_hz", 100.0, d(
            "Rate of /clock between messages (Hz, wall)", read_only=True,
            float_range=(0.1, 10000.0))).value
        self.start_delay_s = p("start_delay_s", 1.0, d(
            "Wall seconds to wait before playing (discovery)", read_only=True,
            float_range=(0.0, 3600.0))).value
        self.wait_for_topics = list(p("wait_for_topics", Parameter.Type.STRING_ARRAY, d(
            "Topics that must have a subscriber before playing", read_only=True)).value or [])
        self.wait_timeout_s = p("wait_timeout_s", 10.0, d(
            "Longest wall wait (s) for those subscribers; then play anyway (logged)",
            read_only=True, float_range=(0.0, 3600.0))).value
        self.exit_when_done = p("exit_when_done", True, d(
            "Shut the node down after the last message (not with loop)", read_only=True)).value
        self.progress_period_s = p("progress_period_s", 5.0, d(
            "Wall seconds between progress lines (0 = none)", read_only=True,
            float_range=(0.0, 3600.0))).value
        depth = p("qos_depth", 100, d("History depth of the publishers (messages)",
                                      read_only=True, int_range=(1, 100000))).value
        if not bag_path:
            raise ValueError("parameter 'bag_path' is empty: pass -p bag_path:=/path/to/bag")
        try:
            self.reader = BagReader(bag_path)
            selected = [t for t in (topics or sorted(self.reader.topics))
                        if not (self.publish_clock and t == "/clock")]
            self.player = Player(self.reader, selected, rate=rate, start_offset_s=offset,
                                 loop=loop)
        except BagError as exc:
            raise ValueError(str(exc)) from None
        if not self.reader.complete:
            self.get_logger().warning(
                "bag was not closed cleanly; playing what was recovered: "
                + "; ".join(r.problem for r in self.reader.recovery if not r.complete))
        self.pubs = {}
        for t in self.player.topics:
            info = self.reader.topics[t]
            try:
                cls = message_class(info.type)
            except DefinitionError as exc:
                raise ValueError(f"cannot replay {t}: {exc}") from None
            self.pubs[t] = self.create_publisher(cls, t, qos_for_offers(
                info.offered_qos_profiles, depth))
        self.clock_pub = (self.create_publisher(ClockMsg, "/clock", 10)
                          if self.publish_clock else None)
        self.clock_period_s = 1.0 / clock_rate
        self._last_clock = -1.0
        self._last_clock_ns = -1
        self._created = time.monotonic()
        self._last_progress = self._created
        self.finished = False
        self.error: str | None = None
        self._done_at = None
        self._stop = threading.Event()
        self.get_logger().info(
            f"replaying {len(self.pubs)} topics of {self.reader.path} "
            f"({self.reader.duration_s:.1f} s, {self.reader.message_count} messages) at "
            f"x{rate:g}{', looping' if loop else ''}"
            f"{', publishing /clock' if self.publish_clock else ''}")
        # publishing runs in its own thread that sleeps until the next message
        # is due: exact timing, and no executor time taken from other nodes
        self._thread = threading.Thread(target=self._run, name="replay", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------ playback
    def _ready(self, now: float) -> bool:
        waited = now - self._created
        if waited < self.start_delay_s:
            return False
        missing = [t for t in self.wait_for_topics if self.count_subscribers(t) == 0]
        if missing and waited < self.start_delay_s + self.wait_timeout_s:
            return False
        if missing:
            self.get_logger().warning(f"no subscriber on {missing} after "
                                      f"{self.wait_timeout_s:g} s; playing anyway")
        return True

    def _send_clock(self, ns: int) -> None:
        if self.clock_pub is not None and ns != self._last_clock_ns:
            self.clock_pub.publish(ClockMsg(clock=rc.ns_to_stamp(ns)))
            self._last_clock_ns = ns

    def tick(self) -> float:
        """Publish what is due; returns the wall seconds until there is more to do."""
        if self.finished:
            return math.inf
        now = time.monotonic()
        pl = self.player
        if not pl.started:
            if not self._ready(now):
                return WAIT_POLL_S
            pl.start()
            self._send_clock(pl.bag_time_ns(now))
            now = time.monotonic()
        for m in pl.due(now):
            self._send_clock(m.log_time_ns)
            self.pubs[m.topic].publish(m.data)
        wait = min(pl.seconds_to_next(now), MAX_SLEEP_S)
        if self.clock_pub is not None:
            if now - self._last_clock >= self.clock_period_s:
                self._last_clock = now
                self._send_clock(pl.bag_time_ns(now))
            wait = min(wait, self._last_clock + self.clock_period_s - now)
        if self.progress_period_s > 0 and now - self._last_progress >= self.progress_period_s:
            self._last_progress = now
            self.get_logger().info(
                f"replay {100 * pl.fraction:5.1f} % (bag t="
                f"{(pl.bag_time_ns(now) - pl.b0) * 1e-9:.1f}/{(pl.b_end - pl.b0) * 1e-9:.1f}"
                f" s, {pl.sent} messages{f', cycle {pl.cycle + 1}' if pl.loop else ''})")
        if pl.done:
            if self._done_at is None:
                self._done_at = now
                self.get_logger().info(f"replay done: {pl.sent} messages published")
            if now - self._done_at >= DRAIN_S:
                self.finished = True
                return math.inf
            wait = min(wait, self._done_at + DRAIN_S - now)
        return max(wait, 0.0)

    def _run(self) -> None:
        try:
            while not self._stop.is_set() and not self.finished:
                wait = self.tick()
                if not self.finished:
                    self._stop.wait(min(wait, MAX_SLEEP_S))
        except Exception as exc:  # noqa: BLE001 - reported, never silent
            if self._stop.is_set():
                return                       # shutting down: publishers are gone
            self.error = f"{type(exc).__name__}: {exc}"
            self.get_logger().error(f"replay stopped: {self.error}")
            self.finished = True
        if self.finished and self.exit_when_done and not self._stop.is_set():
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
