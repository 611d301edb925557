"""
``recorder`` (node name ``recorder``): records the project's topics into a rosbag2-layout
MCAP bag (:class:`.bag.BagWriter`), as ``ros2 bag record -s mcap`` does. The logic is in
rclpy-free cores: parameters in :mod:`.recorder_params`, subscriptions and QoS in
:mod:`.discovery`; batches, log times, the hold before ``/clock``, drops, errors, schedule,
diagnostics in :mod:`.recording`; what may be lost in :mod:`.loss`. The recording
subscriptions live on a helper node no executor spins; their queues (``qos_depth``) are
emptied in one batch when a ``wake_topics`` message arrives or every
``idle_drain_period_s``. Each discovered node's parameters go into the bag as a
``ParameterEvent`` (:mod:`.parameter_snapshot_node`). SIGINT / SIGTERM finish the bag; after
``kill -9`` it is readable up to the last chunk flushed (every ``flush_period_s``).
"""

from __future__ import annotations

from functools import partial

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from microflu_common import ros_edge as rc
from microflu_common.topics import PARAMETER_EVENTS

from .discovery import Discovery, Resubscribe, Unrecordable, offer, taps_node_name
from .parameter_snapshot_node import ParameterSnapshots, event_cdr
from .recorder_params import TABLE
from .recorder_taps_node import (LostPoll, clock_subscription, events as _events, poll_lost,
                                 qos_for, take_all as _take_all)
from .recording import RecorderConfig, Recording, Schedule, recorder_status, sent_ns

LEVELS = {0: rc.OK, 1: rc.WARN, 2: rc.ERROR}
__all__ = ["RecorderNode", "qos_for", "main"]


class RecorderNode(Node):
    def __init__(self, **kwargs):
        super().__init__("recorder", **kwargs)
        self.config = cfg = RecorderConfig.from_values(rc.declare_table(self, TABLE),
                                                       self.resolve_topic_name)
        self.add_on_set_parameters_callback(rc.parameter_validator(self, TABLE))
        self.bag_path = cfg.bag_path
        self.discovery = Discovery(cfg.topics, cfg.wake_topics)
        self.subs: dict = {}                   # topic -> subscription, in take order
        self.recording = Recording(cfg, now_ns=lambda: self.get_clock().now().nanoseconds,
                                   on_fail=self._on_fail)
        self.diagnostics = rc.Diagnostics(self, self._diagnostic_status, "bag recorder")
        # The recording subscriptions live on a helper node that no executor
        # spins: their messages wait in the queues until a batch takes them.
        self._taps = rclpy.create_node(
            taps_node_name(self.get_name()), namespace=self.get_namespace(), context=self.context,
            start_parameter_services=False, enable_rosout=False)
        # Simulated time: rclpy's time source would wake the executor on every
        # /clock; the recorder takes /clock with each batch and feeds it instead.
        self._time_source.detach_node()
        self._clock_sub = None
        self._clock_reliable = True
        self._lost: dict = {}                 # topic -> LostPoll
        self._set_sim_time(bool(self.get_parameter("use_sim_time").value))
        self.add_post_set_parameters_callback(self._forward_sim_time)
        self.schedule = Schedule(cfg.idle_drain_period_s, cfg.discovery_period_s,
                                 cfg.flush_period_s)
        self.snapshots = (ParameterSnapshots(self, lambda: self.get_clock().now().to_msg())
                          if PARAMETER_EVENTS in cfg.topics else None)
        self.create_timer(self.schedule.tick_period_s, self._tick,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        if self.recording.writer is not None:
            self.get_logger().info(
                f"recording {cfg.topics} to {self.bag_path} (flush every "
                f"{cfg.flush_period_s:g} s; batches on {sorted(cfg.wake_topics)} or every "
                f"{cfg.idle_drain_period_s:g} s)")
        self.discover()

    def _on_fail(self, reason: str) -> None:
        self.get_logger().error(f"recording stopped: {reason}")
        if hasattr(self, "diagnostics"):
            self.diagnostics.update()

    def _forward_sim_time(self, params) -> None:
        for param in params:
            if param.name == "use_sim_time":
                self._set_sim_time(bool(param.value))

    def _set_sim_time(self, on: bool, reliable: bool = True) -> None:
        """
        /clock reliable (a best-effort one lost samples under load and misplaced the messages
        received meanwhile), best effort only if a publisher offers no more; as deep as the
        recording queues.
        """
        if self._clock_sub is not None and (not on or reliable != self._clock_reliable):
            self._take_clock()
            self._taps.destroy_subscription(self._clock_sub)
            self._clock_sub = None
        if on and self._clock_sub is None:
            self._clock_reliable = reliable
            self._clock_sub = clock_subscription(self._taps, self.config.qos_depth, reliable)
            self._lost[rc.CLOCK] = LostPoll(self._clock_sub)
        self.recording.sim_time = self._clock_sub is not None

    def _take_clock(self) -> None:
        """Take the queued /clock messages into the recording (and the node clock)."""
        if self._clock_sub is None:
            return
        taken = _take_all(self._clock_sub, raw=False)
        self.recording.loss.taken(rc.CLOCK, len(taken))
        for msg, info in taken:
            self.recording.clock_received(sent_ns(info),
                                          rc.stamp_to_ns(msg.clock))
            self._time_source.clock_callback(msg)

    # ------------------------------------------------------------ discovery
    def discover(self) -> None:
        """Subscribe topics whose publishers appeared; re-subscribe weaker for a new publisher."""
        if self.recording.writer is None:
            return
        if self.snapshots is not None:
            self.snapshots.discover(self.get_node_names_and_namespaces())
        if self._clock_sub is not None and self._clock_reliable:
            clocks = self.get_publishers_info_by_topic(rc.CLOCK)
            if clocks and not all(offer(i).reliable for i in clocks):
                self._batch()
                self._set_sim_time(True, reliable=False)
        for topic in self.discovery.candidates():
            infos = self.get_publishers_info_by_topic(topic)
            plan = self.discovery.plan(topic, [offer(i) for i in infos]) if infos else None
            if plan is None:
                continue
            if getattr(plan, "warning", ""):
                self.get_logger().warning(plan.warning)
            if isinstance(plan, Unrecordable):
                self.get_logger().error(f"cannot record {topic}: {plan.reason}")
            elif isinstance(plan, Resubscribe):
                self._batch()                    # nothing queued is lost
                self._destroy_subscription(topic)
                self._subscribe(topic, self.discovery.subscribed[topic]._replace(
                    request=plan.request))
                self.get_logger().info(f"{topic}: a new publisher offers weaker QoS; "
                                       "re-subscribed best effort / volatile")
            elif not self.recording.add_topic(plan.info, plan.subscribed.stamped):
                return
            else:
                self._subscribe(topic, plan.subscribed)

    def _subscribe(self, topic: str, subscribed) -> None:
        qos = qos_for(subscribed.request, self.config.qos_depth)
        if topic in self.discovery.wake_topics:     # only wake topics are on the executor
            sub = self.create_subscription(subscribed.msg_cls, topic,
                                           partial(self._on_wake, topic), qos, raw=True,
                                           event_callbacks=_events())
        else:
            sub = self._taps.create_subscription(subscribed.msg_cls, topic, lambda data: None,
                                                 qos, raw=True, event_callbacks=_events())
        self.subs[topic] = sub
        self._lost[topic] = LostPoll(sub)
        self.discovery.done(topic, subscribed)

    def _destroy_subscription(self, topic: str) -> None:
        sub = self.subs.pop(topic)
        (self if topic in self.discovery.wake_topics else self._taps).destroy_subscription(sub)

    # ------------------------------------------------------------ recording
    def _on_wake(self, topic: str, data: bytes, info) -> None:
        """A control step ended: take its message and everything queued."""
        self._batch([(topic, data, info)])
        self._housekeeping(overdue_s=0.0)

    def _batch(self, first=()) -> None:
        """
        Take every queued message, then /clock (so that each message's simulated reception time is
        known), then write them.
        """
        taken = list(first)
        for topic, sub in list(self.subs.items()):
            queued = _take_all(sub, raw=True)
            self.recording.loss.taken(topic, len(queued) + sum(t == topic for t, _, _ in first))
            taken.extend((topic, data, info) for data, info in queued)
        self._take_clock()
        self.recording.batch(taken)
        self.schedule.batched()

    def _tick(self) -> None:
        """Timer: what no batch did lately (a quiet loop, or none at all)."""
        if self.schedule.drain_due():
            self._batch()
        self._housekeeping(overdue_s=self.schedule.tick_period_s)

    def _housekeeping(self, overdue_s: float) -> None:
        """Flush, discover and report diagnostics when due, or ``overdue_s`` past due (timer)."""
        discover, diagnose = self.schedule.due(overdue_s)
        self.recording.maybe_flush()
        if discover:
            self.discover()
        self._write_snapshots()
        if diagnose:
            poll_lost(self._lost, self.recording.loss)
            self.diagnostics.update()
            line = self.recording.error_log_due()
            if line:
                self.get_logger().error(line)

    def _write_snapshots(self) -> None:
        """The parameters of new nodes, once /parameter_events is in the bag."""
        snaps, w = self.snapshots, self.recording.writer
        if snaps is None or w is None:
            return
        snaps.poll()
        if snaps.ready and PARAMETER_EVENTS in w.topics:
            self.recording.batch([(PARAMETER_EVENTS, event_cdr(e), {})
                                  for e in snaps.take()])

    def _diagnostic_status(self):
        level, message, values = recorder_status(self.recording, self.discovery)
        return LEVELS[level], message, values

    # ------------------------------------------------------------ shutdown
    def close(self) -> dict | None:
        """Finish the bag (summary, footer, metadata.yaml); idempotent."""
        rec = self.recording
        open_ = rec.writer is not None and not rec.closed
        if open_:
            self._batch()                      # what is still queued
            poll_lost(self._lost, self.recording.loss)
        meta, line = rec.close(write_held=open_)
        if line:
            print(f"[recorder] {line}", flush=True)
        if open_ and rec.loss.line():
            print(f"[recorder] {rec.loss.line()}", flush=True)
        return meta

    def on_shutdown(self) -> None:
        self.close()

    def destroy_node(self):
        self.close()
        if self.snapshots is not None:
            self.snapshots.destroy()
        self._taps.destroy_node()
        return super().destroy_node()


def main(args=None):
    raise SystemExit(rc.run_node(RecorderNode, args))


if __name__ == "__main__":
    main()
