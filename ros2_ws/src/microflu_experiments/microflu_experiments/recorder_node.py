"""``recorder`` (node name ``recorder``): records the project's topics into a
rosbag2-layout MCAP bag (:class:`microflu_experiments.bag.BagWriter`), the
way ``ros2 bag record -s mcap`` does.

* **Topics** (``topics``): default the whole contract of
  :mod:`microflu_common.topics` -- ``flow_rates``, ``pressure_commands``,
  ``plant_state``, ``state_estimate``, ``flow_estimate``, ``flow_setpoints``,
  ``/diagnostics``, ``/rosout``, ``/parameter_events``.  Relative names are
  resolved in the node's namespace.  A topic is subscribed once a publisher
  is discovered (checked every ``discovery_period_s``); its type, type hash
  (RIHS01) and every publisher's offered QoS come from the graph and are
  stored in the bag.  The subscription follows the offers like rosbag2:
  reliable only if every publisher is reliable, transient-local only if every
  publisher is (so best-effort sensor streams are taken best effort); a
  later publisher that needs a weaker request makes the recorder re-subscribe.
* **Messages** are taken serialized (the CDR bytes on the wire, no
  deserialization); log time = receive time (the middleware's reception
  stamp; with ``use_sim_time:=true`` the simulated time then, from the
  ``/clock`` messages received before it: :mod:`.receipt_clock`), publish
  time = the header stamp for messages that start with one.
* **Working in the loop's idle time**: a message does not wake the recorder.
  The recorded topics wait in their subscription queues (``qos_depth``) and
  are taken in one batch when a message arrives on a ``wake_topics`` topic
  -- by default ``pressure_commands``, the end of a control step, so the
  recorder runs after the controller has answered and not while the filter
  and the controller compute.  Without wake-topic messages everything is
  taken at least every ``idle_drain_period_s``.  Discovery, flushing and
  diagnostics also run after a batch when due, and from a timer only when
  overdue.  The recording subscriptions (and the recorder's own ``/clock``)
  live on a helper node that is not in the executor, and carry no QoS-event
  handlers.  ``scripts/bench_recorder.py`` measures the effect on the loop.
* **Crash safety**: the chunk in progress is closed and flushed to the file at
  least every ``flush_period_s`` (steady clock); after ``kill -9`` the bag is
  readable by this package up to the last flushed chunk, so at most
  ``flush_period_s`` plus one batch interval (a control step, or
  ``idle_drain_period_s``) is lost.  SIGINT / SIGTERM
  finish the file (summary, footer, ``metadata.yaml``).
* **Errors**: an unwritable path or a write failure (disk full, ...) is logged
  and reported as ERROR on ``/diagnostics`` every second with the number of
  messages dropped since; the node keeps running so that the failure stays
  visible -- it never stops silently.
"""

from __future__ import annotations

import importlib
import os
import time
from datetime import datetime
from functools import partial

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidHandle
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)
from rosgraph_msgs.msg import Clock as ClockMsg

from microflu_common import ros_edge as rc

from .bag import (COMPRESSIONS, DEFAULT_CHUNK_SIZE, DEFAULT_FLUSH_PERIOD_S, BagError,
                  BagWriter, TopicInfo, qos_profile_dict)
from .msgdefs import DefinitionError, cdr_stamp_ns, full_definition, split_type, \
    starts_with_stamp
from .receipt_clock import ReceiptClock

DEFAULT_TOPICS = [rc.FLOW_RATES, rc.PRESSURE_COMMANDS, rc.PLANT_STATE, rc.STATE_ESTIMATE,
                  rc.FLOW_ESTIMATE, rc.FLOW_SETPOINTS, rc.DIAGNOSTICS, "/rosout",
                  "/parameter_events"]
DEFAULT_WAKE_TOPICS = [rc.PRESSURE_COMMANDS]
ERROR_LOG_PERIOD_S = 10.0
DIAGNOSTICS_PERIOD_S = 1.0
#: messages held while use_sim_time waits for the first /clock
HELD_BEFORE_CLOCK_MAX = 10000


def message_class(msgtype: str):
    """The Python class of ``pkg/msg/Type`` (raises DefinitionError if absent)."""
    pkg, name = split_type(msgtype)
    try:
        return getattr(importlib.import_module(f"{pkg}.msg"), name)
    except (ImportError, AttributeError) as exc:
        raise DefinitionError(f"message type '{msgtype}' is not importable: {exc}") from None


def offered_profile(info) -> dict:
    """A TopicEndpointInfo's QoS as the rosbag2 metadata dict."""
    q = info.qos_profile
    return qos_profile_dict(
        history=int(q.history), depth=int(q.depth), reliability=int(q.reliability),
        durability=int(q.durability), deadline_ns=q.deadline.nanoseconds,
        lifespan_ns=q.lifespan.nanoseconds, liveliness=int(q.liveliness),
        liveliness_lease_duration_ns=q.liveliness_lease_duration.nanoseconds,
        avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions))


def request_for_offers(infos, depth: int) -> QoSProfile:
    """rosbag2's adapt_request_to_offers: reliable / transient-local only if
    every publisher offers it."""
    reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=(ReliabilityPolicy.RELIABLE if reliable
                                   else ReliabilityPolicy.BEST_EFFORT),
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                  else DurabilityPolicy.VOLATILE))


def taps_node_name(recorder_name: str) -> str:
    """Name of the helper node that holds a recorder's non-wake subscriptions
    (hidden: a leading underscore); ``ros2 topic info -v`` shows it."""
    return f"_{recorder_name}_taps"


def _take_all(sub, raw: bool) -> list:
    """Every message queued on ``sub``, as (message, info) pairs."""
    out = []
    while True:
        try:
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, raw)
        except InvalidHandle:          # destroyed meanwhile (shutdown)
            break
        if taken is None:
            break
        out.append(taken)
    return out


def parse_custom_data(entries) -> dict[str, str]:
    out = {}
    for e in entries:
        if "=" not in e or not e.split("=", 1)[0].strip():
            raise ValueError(f"custom_data entries must be 'key=value', got '{e}'")
        k, v = e.split("=", 1)
        out[k.strip()] = v.strip()
    return out


class RecorderNode(Node):
    def __init__(self, **kwargs):
        super().__init__("recorder", **kwargs)
        p, d = self.declare_parameter, rc.describe
        topics = list(p("topics", DEFAULT_TOPICS, d(
            "Topics to record (relative names resolve in the node namespace)",
            read_only=True)).value)
        bag_path = p("bag_path", "", d(
            "Bag directory to create (must not exist); empty = "
            "<bag_root>/<bag_prefix>_<YYYY_MM_DD-HH_MM_SS>", read_only=True)).value
        bag_root = p("bag_root", ".", d("Folder of automatically named bags",
                                        read_only=True)).value
        prefix = p("bag_prefix", "microflu", d("Name prefix of automatically named bags",
                                               read_only=True)).value
        chunk_size = p("chunk_size_bytes", DEFAULT_CHUNK_SIZE, d(
            "MCAP chunk size (bytes, uncompressed) at which a chunk is closed",
            read_only=True, int_range=(1024, 1 << 30))).value
        compression = p("compression", "none", d(
            "MCAP chunk compression", read_only=True,
            additional_constraints="one of: none, lz4, zstd")).value
        self.flush_period_s = p("flush_period_s", DEFAULT_FLUSH_PERIOD_S, d(
            "Longest wall time (s) a message waits in memory before its chunk is written: "
            "what a crash (kill -9) can lose", read_only=True,
            float_range=(0.01, 1.0))).value
        fsync = p("fsync", False, d("Also fsync the file at every flush (power-cut safety)",
                                    read_only=True)).value
        self.qos_depth = p("qos_depth", 100, d(
            "History depth of the recording subscriptions (messages)", read_only=True,
            int_range=(1, 100000))).value
        self.discovery_period_s = p("discovery_period_s", 0.5, d(
            "Wall period (s) of the check for new publishers", read_only=True,
            float_range=(0.05, 60.0))).value
        wake = p("wake_topics", DEFAULT_WAKE_TOPICS, d(
            "Recorded topics whose messages start a batch (take everything queued): the "
            "end of a control step, so the recorder works while the loop is idle; "
            "[''] = on the idle timer only", read_only=True)).value
        self.idle_drain_period_s = p("idle_drain_period_s", 0.25, d(
            "Longest wall time (s) messages wait in the subscription queues when no "
            "wake-topic message comes; qos_depth / this bounds the rate per topic",
            read_only=True, float_range=(0.01, 1.0))).value
        custom = p("custom_data", Parameter.Type.STRING_ARRAY, d(
            "Entries 'key=value' stored in the bag metadata's custom_data",
            read_only=True)).value or []
        if compression not in COMPRESSIONS:
            raise ValueError(f"parameter 'compression' must be one of {sorted(COMPRESSIONS)}, "
                             f"got '{compression}'")
        if not topics or any(not t for t in topics):
            raise ValueError(f"parameter 'topics' must list topic names, got {topics}")
        custom_data = parse_custom_data([c for c in custom if c])
        self.wake_topics = {self.resolve_topic_name(t) for t in wake if t}
        if not bag_path:
            stamp = datetime.now().strftime("%Y_%m_%d-%H_%M_%S")
            bag_path = os.path.join(os.path.expanduser(bag_root), f"{prefix}_{stamp}")
        self.bag_path = os.path.abspath(os.path.expanduser(bag_path))

        self.topics = list(dict.fromkeys(self.resolve_topic_name(t) for t in topics))
        stray = sorted(self.wake_topics - set(self.topics))
        if stray:
            raise ValueError(f"parameter 'wake_topics' must name recorded topics; {stray} "
                             f"is not in 'topics' {self.topics}")
        self.subscriptions_by_topic: dict[str, tuple] = {}
        self.unrecordable: dict[str, str] = {}
        self.error: str | None = None
        self.dropped = 0
        self.batches = 0
        self._last_error_log = 0.0
        self.closed = False
        self.writer: BagWriter | None = None
        try:
            self.writer = BagWriter(self.bag_path, chunk_size_bytes=chunk_size,
                                    compression=compression,
                                    flush_period_s=self.flush_period_s, fsync=fsync,
                                    custom_data=custom_data)
        except BagError as exc:
            self._fail(str(exc))

        self.diagnostics = rc.Diagnostics(self, self._diagnostic_status, "bag recorder")
        # The recording subscriptions live on a helper node that no executor
        # spins: their messages wait in the queues until a batch takes them.
        self._taps = rclpy.create_node(
            taps_node_name(self.get_name()), namespace=self.get_namespace(), context=self.context,
            start_parameter_services=False, enable_rosout=False)
        # Simulated time: rclpy's time source would wake the executor on every
        # /clock; the recorder takes /clock with each batch and feeds it instead.
        self._time_source.detach_node()
        self._receipts = ReceiptClock()
        self._held: list = []      # taken before the first /clock (use_sim_time)
        self._clock_sub = None
        self._set_sim_time(bool(self.get_parameter("use_sim_time").value))
        self.add_post_set_parameters_callback(self._forward_sim_time)
        now = time.monotonic()
        self._last = {"batch": now, "discovery": now, "diagnostics": now}
        # one timer for whatever a quiet loop leaves overdue
        self._tick_period_s = min(self.idle_drain_period_s, self.flush_period_s / 4)
        self.create_timer(self._tick_period_s, self._tick,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        if self.writer is not None:
            self.get_logger().info(
                f"recording {self.topics} to {self.bag_path} (flush every "
                f"{self.flush_period_s:g} s; batches on {sorted(self.wake_topics)} or every "
                f"{self.idle_drain_period_s:g} s)")
        self.discover()

    def _forward_sim_time(self, params) -> None:
        for param in params:
            if param.name == "use_sim_time":
                self._set_sim_time(bool(param.value))

    def _set_sim_time(self, on: bool) -> None:
        if on and self._clock_sub is None:
            self._clock_sub = self._taps.create_subscription(
                ClockMsg, "/clock", lambda msg: None,
                QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT),
                event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
        elif not on and self._clock_sub is not None:
            self._taps.destroy_subscription(self._clock_sub)
            self._clock_sub = None

    def _take_clock(self) -> None:
        """Take the queued /clock messages into the receipt clock (and the node
        clock)."""
        sub = self._clock_sub
        if sub is None:
            return
        for msg, info in _take_all(sub, raw=False):
            self._receipts.add(info["received_timestamp"], rc.stamp_to_ns(msg.clock))
            self._time_source.clock_callback(msg)

    def _log_time_ns(self, info: dict) -> int:
        received = info.get("received_timestamp", 0) if info else 0
        if self._clock_sub is not None:
            return self._receipts.sim_ns_at(received)
        return received if received > 0 else self.get_clock().now().nanoseconds

    # ------------------------------------------------------------ discovery
    def discover(self) -> None:
        """Subscribe topics whose publishers appeared; re-subscribe with a
        weaker request when a new publisher needs one."""
        if self.writer is None:
            return
        for topic in self.topics:
            if topic in self.unrecordable:
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            current = self.subscriptions_by_topic.get(topic)
            if current is not None:
                sub, qos, msg_cls, stamped = current
                want = request_for_offers(infos, self.qos_depth)
                weaker = ((qos.reliability == ReliabilityPolicy.RELIABLE
                           and want.reliability != ReliabilityPolicy.RELIABLE)
                          or (qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
                              and want.durability != DurabilityPolicy.TRANSIENT_LOCAL))
                if weaker:
                    self._batch()                    # nothing queued is lost
                    self._destroy_subscription(topic)
                    self._subscribe(topic, msg_cls, want, stamped)
                    self.get_logger().info(f"{topic}: a new publisher offers weaker QoS; "
                                           "re-subscribed best effort / volatile")
                continue
            msgtype = infos[0].topic_type
            others = sorted({i.topic_type for i in infos} - {msgtype})
            if others:
                self.get_logger().warning(f"{topic} has publishers of several types "
                                          f"{[msgtype] + others}; recording {msgtype}")
                infos = [i for i in infos if i.topic_type == msgtype]
            try:
                msg_cls = message_class(msgtype)
                definition = full_definition(msgtype)
            except DefinitionError as exc:
                self.unrecordable[topic] = str(exc)
                self.get_logger().error(f"cannot record {topic}: {exc}")
                continue
            info = TopicInfo(name=topic, type=msgtype, definition=definition,
                             offered_qos_profiles=[offered_profile(i) for i in infos],
                             type_description_hash=str(infos[0].topic_type_hash))
            try:
                self.writer.add_topic(info)
            except BagError as exc:
                self._fail(str(exc))
                return
            self._subscribe(topic, msg_cls, request_for_offers(infos, self.qos_depth),
                            starts_with_stamp(msgtype, definition))

    def _subscribe(self, topic, msg_cls, qos, stamped) -> None:
        # no QoS-event handlers: the recorder adapts to the offers itself
        # (see discover()); only wake topics are on the executor's node
        events = SubscriptionEventCallbacks(use_default_callbacks=False)
        if topic in self.wake_topics:
            sub = self.create_subscription(msg_cls, topic, partial(self._on_wake, topic), qos,
                                           raw=True, event_callbacks=events)
        else:
            sub = self._taps.create_subscription(msg_cls, topic, lambda data: None, qos,
                                                 raw=True, event_callbacks=events)
        self.subscriptions_by_topic[topic] = (sub, qos, msg_cls, stamped)

    def _destroy_subscription(self, topic: str) -> None:
        sub = self.subscriptions_by_topic.pop(topic)[0]
        (self if topic in self.wake_topics else self._taps).destroy_subscription(sub)

    # ------------------------------------------------------------ recording
    def _on_wake(self, topic: str, data: bytes, info) -> None:
        """A control step ended: take its message and everything queued."""
        self._batch([(topic, data, info)])
        self._housekeeping(overdue_s=0.0)

    def _batch(self, first=()) -> None:
        """Take every queued message, then /clock (so that each message's
        simulated reception time is known), then write them."""
        taken = list(first)
        for topic, (sub, *_rest) in list(self.subscriptions_by_topic.items()):
            taken.extend((topic, data, info) for data, info in _take_all(sub, raw=True))
        self._take_clock()
        if self._clock_sub is not None and not self._receipts.known:
            # simulated time unknown yet (e.g. latched /rosout came first):
            # hold them rather than log them at t = 0
            self._held.extend(taken)
            excess = len(self._held) - HELD_BEFORE_CLOCK_MAX
            if excess > 0:
                del self._held[:excess]
                self.dropped += excess
            taken = []
        elif self._held:
            taken, self._held = self._held + taken, []
        for topic, data, info in taken:
            self._record(topic, data, info)
        self.batches += 1
        self._last["batch"] = time.monotonic()

    def _record(self, topic: str, data: bytes, info) -> None:
        if self.writer is None:
            if not self.closed:
                self.dropped += 1
            return
        entry = self.subscriptions_by_topic.get(topic)
        stamped = entry is not None and entry[3]
        try:
            self.writer.write(topic, data, self._log_time_ns(info),
                              cdr_stamp_ns(data) if stamped else None)
        except BagError as exc:
            self.dropped += 1
            self._fail(str(exc))

    def _tick(self) -> None:
        """Timer: what no batch did lately (a quiet loop, or none at all)."""
        if time.monotonic() - self._last["batch"] >= self.idle_drain_period_s:
            self._batch()
        self._housekeeping(overdue_s=self._tick_period_s)

    def _housekeeping(self, overdue_s: float) -> None:
        """Flush, discover and publish diagnostics when due (after a batch) or
        ``overdue_s`` past due (from the timer, so that it rarely runs while
        the loop computes)."""
        now = time.monotonic()
        if self.writer is not None:
            try:
                self.writer.maybe_flush()
            except BagError as exc:
                self._fail(str(exc))
        if now - self._last["discovery"] >= self.discovery_period_s + overdue_s:
            self._last["discovery"] = now
            self.discover()
        if now - self._last["diagnostics"] >= DIAGNOSTICS_PERIOD_S + overdue_s:
            self._last["diagnostics"] = now
            self._diagnostics_tick()

    def _fail(self, reason: str) -> None:
        first = self.error is None
        self.error = reason
        if self.writer is not None:
            self.writer.abort()
            self.writer = None
        if first:
            self.get_logger().error(f"recording stopped: {reason}")
            self._last_error_log = time.monotonic()
            if hasattr(self, "diagnostics"):
                self.diagnostics.update()

    def _diagnostics_tick(self) -> None:
        self.diagnostics.update()
        if self.error and time.monotonic() - self._last_error_log >= ERROR_LOG_PERIOD_S:
            self._last_error_log = time.monotonic()
            self.get_logger().error(f"not recording: {self.error} ({self.dropped} messages "
                                    "dropped since)")

    # ------------------------------------------------------------ diagnostics
    def _diagnostic_status(self):
        subscribed = sorted(self.subscriptions_by_topic)
        waiting = [t for t in self.topics if t not in self.subscriptions_by_topic
                   and t not in self.unrecordable]
        values = {"bag_path": self.bag_path, "subscribed": subscribed,
                  "waiting_for_publishers": waiting, "dropped": self.dropped}
        w = self.writer
        if self.error or w is None:
            state = f"not recording: {self.error}" if self.error else "closed"
            return (rc.ERROR if self.error else rc.OK), state, values
        values.update({"messages": w.message_count, "bytes": w.bytes_written,
                       "flushes": w.flushes, "unflushed": w.unflushed,
                       "batches": self.batches, "wake_topics": sorted(self.wake_topics)})
        values.update({f"count {t}": n for t, n in w.counts.items()})
        if self._held:
            values["held_before_clock"] = len(self._held)
            return (rc.WARN, f"use_sim_time: waiting for /clock, {len(self._held)} "
                    "messages held", values)
        if self.unrecordable:
            values["unrecordable"] = "; ".join(f"{t}: {r}"
                                               for t, r in self.unrecordable.items())
            return (rc.WARN, f"recording {len(subscribed)} topics; cannot record "
                    f"{sorted(self.unrecordable)}", values)
        return rc.OK, f"recording {len(subscribed)} topics to {self.bag_path}", values

    # ------------------------------------------------------------ shutdown
    def close(self) -> dict | None:
        """Finish the bag (summary, footer, metadata.yaml); idempotent."""
        if self.writer is not None and not self.closed:
            self._batch()                      # what is still queued
            held, self._held = self._held, []  # no /clock ever came: t = 0 is all we know
            for topic, data, info in held:
                self._record(topic, data, info)
        self.closed = True
        if self.writer is None:
            return None
        w, self.writer = self.writer, None
        try:
            meta = w.close()
        except BagError as exc:
            self.error = str(exc)
            print(f"[recorder] could not finish {self.bag_path}: {exc}", flush=True)
            return None
        print(f"[recorder] wrote {meta['message_count']} messages "
              f"({len(meta['topics_with_message_count'])} topics, "
              f"{meta['duration']['nanoseconds'] * 1e-9:.1f} s) to {self.bag_path}",
              flush=True)
        return meta

    def on_shutdown(self) -> None:
        self.close()

    def destroy_node(self):
        self.close()
        self._taps.destroy_node()
        return super().destroy_node()


def main(args=None):
    raise SystemExit(rc.run_node(RecorderNode, args))


if __name__ == "__main__":
    main()
