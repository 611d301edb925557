"""The recorder's logic without rclpy: its configuration, the recording
(batches, log times, what waits for the first ``/clock``, drops, errors),
when its periodic work is due, and what it reports on ``/diagnostics``.

* **Batches**: the node takes every queued message and the ``/clock``
  messages received meanwhile (in that order, so that each message's
  simulated reception time is known) and hands them to
  :meth:`Recording.batch`.
* **Log time** = receive time: the middleware's reception stamp (wall ns);
  the node's clock when a message has no reception stamp.  With
  ``use_sim_time`` it is the simulated time when the message was *sent*: its
  source timestamp mapped through the source timestamps of the ``/clock``
  messages (:class:`~microflu_experiments.receipt_clock.ReceiptClock`, no
  slack: the plant sends ``/clock`` t before its samples of t, and every
  other message is caused by one).  Not the reception stamps: when the
  recorder's process is descheduled, its middleware thread stamps the whole
  backlog at once on wake-up, ``/clock`` t+0.1, t+0.2 included, and a 1800 s
  run logged 200-350 messages per topic up to 2.3 s late (the "gap" of 16-28
  messages near t = 1615 s; every message was there).  Sender and recorder
  must share a wall clock (one host, or hosts synchronised by NTP/PTP).
* **Publish time** = when the message was sent: the DDS source timestamp
  (``MessageInfo.source_timestamp``, wall ns), as ``ros2 bag record`` writes
  it; the log time when the middleware gives none.  With ``use_sim_time``
  the source timestamp is mapped to the simulated clock like the log time
  (rosbag2 would keep the wall stamp, so a sim-time bag would mix
  1.7e18 ns wall times into a 0..1800 s timeline; ``/rosout`` and
  ``/diagnostics``, whose header stamps are wall times, are the topics a
  user saw it on).  Every time in a sim-time bag is simulated time, and the
  header stamps keep whatever the publisher wrote.
* **Before the first /clock** (``use_sim_time``; a recorder joining a running
  simulation may get latched ``/rosout`` first) messages are held, at most
  :data:`HELD_BEFORE_CLOCK_MAX` (the oldest are dropped and counted), and
  written with the first batch that knows the time -- or at close, at t = 0,
  if no ``/clock`` ever came.
* **Errors**: the first failure (unwritable path, disk full) aborts the
  writer; every message after it is counted as dropped, and the error is
  logged again every :data:`ERROR_LOG_PERIOD_S`.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from datetime import datetime
from typing import Callable, Iterable, Mapping

from .bag import BagError, BagWriter, TopicInfo
from .discovery import Discovery
from .loss import LossCounters
from .msgdefs import cdr_stamp_ns
from .receipt_clock import ReceiptClock

ERROR_LOG_PERIOD_S = 10.0
DIAGNOSTICS_PERIOD_S = 1.0
#: messages held while use_sim_time waits for the first /clock
HELD_BEFORE_CLOCK_MAX = 10000
#: the simulated clock's topic (its stamp gaps are counted too)
CLOCK_TOPIC = "/clock"
#: diagnostic_msgs/DiagnosticStatus levels
OK, WARN, ERROR = 0, 1, 2


def parse_custom_data(entries: Iterable[str]) -> dict[str, str]:
    """``['key=value', ...]`` as a dict (keys and values stripped).

    Raises
    ------
    ValueError
        An entry without ``=`` or with an empty key.
    """
    out = {}
    for e in entries:
        if "=" not in e or not e.split("=", 1)[0].strip():
            raise ValueError(f"custom_data entries must be 'key=value', got '{e}'")
        k, v = e.split("=", 1)
        out[k.strip()] = v.strip()
    return out


@dataclass(frozen=True)
class RecorderConfig:
    """The recorder's parameters, resolved and cross-checked.

    Build it with :meth:`from_values` from the checked values of
    :data:`microflu_experiments.recorder_params.TABLE`.
    """

    topics: list[str]              # fully qualified, each once, in order
    wake_topics: set[str]
    bag_path: str                  # absolute
    writer_options: dict           # BagWriter keyword arguments
    qos_depth: int
    discovery_period_s: float
    idle_drain_period_s: float
    flush_period_s: float

    @classmethod
    def from_values(cls, values: Mapping, resolve: Callable[[str], str] = lambda t: t,
                    now: Callable[[], datetime] = datetime.now) -> "RecorderConfig":
        """``resolve`` maps a topic name to its fully qualified form (the
        node's namespace); ``now`` names an automatic bag.

        Raises
        ------
        ValueError
            No topics or an empty name, a bad ``custom_data`` entry, or a wake
            topic that is not recorded; the message names the parameter.
        """
        topics = list(values["topics"])
        if not topics or any(not t for t in topics):
            raise ValueError(f"parameter 'topics' must list topic names, got {topics}")
        custom_data = parse_custom_data([c for c in values["custom_data"] if c])
        wake = {resolve(t) for t in values["wake_topics"] if t}
        bag_path = values["bag_path"]
        if not bag_path:
            stamp = now().strftime("%Y_%m_%d-%H_%M_%S")
            bag_path = os.path.join(os.path.expanduser(values["bag_root"]),
                                    f"{values['bag_prefix']}_{stamp}")
        resolved = list(dict.fromkeys(resolve(t) for t in topics))
        stray = sorted(wake - set(resolved))
        if stray:
            raise ValueError(f"parameter 'wake_topics' must name recorded topics; {stray} "
                             f"is not in 'topics' {resolved}")
        options = dict(chunk_size_bytes=values["chunk_size_bytes"],
                       compression=values["compression"],
                       flush_period_s=values["flush_period_s"], fsync=values["fsync"],
                       custom_data=custom_data)
        return cls(resolved, wake, os.path.abspath(os.path.expanduser(bag_path)), options,
                   values["qos_depth"], values["discovery_period_s"],
                   values["idle_drain_period_s"], values["flush_period_s"])


def sent_ns(info) -> int:
    """When a message was sent (wall ns): its source timestamp, else its
    reception stamp, else 0 (unknown)."""
    if not info:
        return 0
    return info.get("source_timestamp", 0) or info.get("received_timestamp", 0)


class Recording:
    """One bag being written from batches of received messages.

    Parameters
    ----------
    config : RecorderConfig
    now_ns : callable
        The node clock in ns: the log time of a message without a reception
        stamp (outside simulated time).
    on_fail : callable, optional
        Called with the reason at the first failure (the node logs it).
    clock : callable
        Steady wall clock in s (the error log's period).
    writer : callable
        The bag writer class (:class:`~microflu_experiments.bag.BagWriter`).

    A writer that cannot be created is the first failure: :attr:`error` is
    set and the recording stays closed.
    """

    def __init__(self, config: RecorderConfig, *, now_ns: Callable[[], int],
                 on_fail: Callable[[str], None] = lambda reason: None,
                 clock: Callable[[], float] = time.monotonic, writer=BagWriter):
        self.bag_path = config.bag_path
        self.error: str | None = None
        self.dropped = 0
        self.batches = 0
        self.closed = False
        self.sim_time = False                 # log times from the /clock receptions
        self.receipts = ReceiptClock(slack_ns=0)      # by source timestamps
        self.held: list = []                  # taken before the first /clock
        self.loss = LossCounters(config.qos_depth)
        self._now_ns = now_ns
        self._on_fail = on_fail
        self._clock = clock
        self._stamped: set[str] = set()
        self._last_error_log = 0.0
        self.writer: BagWriter | None = None
        try:
            self.writer = writer(self.bag_path, **config.writer_options)
        except BagError as exc:
            self.fail(str(exc))

    def fail(self, reason: str) -> None:
        """Stop writing (the bag stays readable up to its last flushed chunk)."""
        first = self.error is None
        self.error = reason
        if self.writer is not None:
            self.writer.abort()
            self.writer = None
        if first:
            self._last_error_log = self._clock()
            self._on_fail(reason)

    def add_topic(self, info: TopicInfo, stamped: bool) -> bool:
        """Register a topic in the bag; False if it cannot be (closed, failed)."""
        if self.writer is None:
            return False
        try:
            self.writer.add_topic(info)
        except BagError as exc:
            self.fail(str(exc))
            return False
        if stamped:
            self._stamped.add(info.name)
        return True

    def clock_received(self, sent_ns: int, sim_ns: int) -> None:
        """A ``/clock`` message carrying ``sim_ns`` was sent at ``sent_ns`` (its
        source timestamp, wall ns; else its reception stamp)."""
        self.receipts.add(sent_ns, sim_ns)
        self.loss.stamp(CLOCK_TOPIC, sim_ns)

    def batch(self, taken: list) -> None:
        """Write ``taken`` ((topic, cdr bytes, message info) in reception
        order), or hold it while the simulated time is still unknown."""
        if self.sim_time and not self.receipts.known:
            # simulated time unknown yet (e.g. latched /rosout came first):
            # hold them rather than log them at t = 0
            self.held.extend(taken)
            excess = len(self.held) - HELD_BEFORE_CLOCK_MAX
            if excess > 0:
                del self.held[:excess]
                self.dropped += excess
            taken = []
        elif self.held:
            taken, self.held = self.held + taken, []
        for topic, data, info in taken:
            self.record(topic, data, info)
        self.batches += 1

    def log_time_ns(self, info) -> int:
        """Log time of a message whose middleware info is ``info``."""
        received = info.get("received_timestamp", 0) if info else 0
        if self.sim_time:
            return self.receipts.sim_ns_at(sent_ns(info))
        return received if received > 0 else self._now_ns()

    def publish_time_ns(self, info, log_time_ns: int) -> int:
        """Publish time of a message whose middleware info is ``info``: its
        source timestamp (on the simulated clock with ``use_sim_time``), else
        ``log_time_ns``."""
        source = info.get("source_timestamp", 0) if info else 0
        if source <= 0:
            return log_time_ns
        return self.receipts.sim_ns_at(source) if self.sim_time else source

    def record(self, topic: str, data: bytes, info) -> None:
        if self.writer is None:
            if not self.closed:
                self.dropped += 1
            return
        stamp = cdr_stamp_ns(data) if topic in self._stamped else None
        self.loss.stamp(topic, stamp)
        log_ns = self.log_time_ns(info)
        try:
            self.writer.write(topic, data, log_ns, self.publish_time_ns(info, log_ns))
        except BagError as exc:
            self.dropped += 1
            self.fail(str(exc))

    def maybe_flush(self) -> None:
        """Flush the chunk in progress if the flush period has passed."""
        if self.writer is not None:
            try:
                self.writer.maybe_flush()
            except BagError as exc:
                self.fail(str(exc))

    def error_log_due(self) -> str | None:
        """The error line to log again, every :data:`ERROR_LOG_PERIOD_S`."""
        if self.error and self._clock() - self._last_error_log >= ERROR_LOG_PERIOD_S:
            self._last_error_log = self._clock()
            return f"not recording: {self.error} ({self.dropped} messages dropped since)"
        return None

    def close(self, write_held: bool = True) -> tuple[dict | None, str]:
        """Finish the bag (summary, footer, metadata.yaml); idempotent.

        ``write_held``: write what still waits for a ``/clock`` (none ever
        came: t = 0 is all that is known).  Returns the metadata (None if
        there is no bag or it could not be finished) and the line to print.
        """
        if write_held:
            held, self.held = self.held, []
            for topic, data, info in held:
                self.record(topic, data, info)
        self.closed = True
        if self.writer is None:
            return None, ""
        w, self.writer = self.writer, None
        w.custom_data.update(self.loss.summary(), recorder_dropped=str(self.dropped))
        try:
            meta = w.close()
        except BagError as exc:
            self.error = str(exc)
            return None, f"could not finish {self.bag_path}: {exc}"
        return meta, (f"wrote {meta['message_count']} messages "
                      f"({len(meta['topics_with_message_count'])} topics, "
                      f"{meta['duration']['nanoseconds'] * 1e-9:.1f} s) to {self.bag_path}")


class Schedule:
    """When the recorder's periodic work is due (steady wall clock, s).

    A batch is due ``idle_drain_period_s`` after the last one; discovery and
    diagnostics after their periods, plus ``overdue_s`` when asked from the
    timer (so that they rarely run while the loop computes).  One timer of
    :attr:`tick_period_s` covers whatever a quiet loop leaves overdue.
    """

    def __init__(self, idle_drain_period_s: float, discovery_period_s: float,
                 flush_period_s: float, clock: Callable[[], float] = time.monotonic):
        self.idle_drain_period_s = idle_drain_period_s
        self.discovery_period_s = discovery_period_s
        self.tick_period_s = min(idle_drain_period_s, flush_period_s / 4)
        self._clock = clock
        now = clock()
        self.last = {"batch": now, "discovery": now, "diagnostics": now}

    def batched(self) -> None:
        self.last["batch"] = self._clock()

    def drain_due(self) -> bool:
        return self._clock() - self.last["batch"] >= self.idle_drain_period_s

    def due(self, overdue_s: float) -> tuple[bool, bool]:
        """(discover, diagnostics): which is due now (and counted as done)."""
        now = self._clock()
        discover = now - self.last["discovery"] >= self.discovery_period_s + overdue_s
        if discover:
            self.last["discovery"] = now
        diagnose = now - self.last["diagnostics"] >= DIAGNOSTICS_PERIOD_S + overdue_s
        if diagnose:
            self.last["diagnostics"] = now
        return discover, diagnose


def recorder_status(rec: Recording, disc: Discovery) -> tuple[int, str, dict]:
    """The ``/diagnostics`` status: (level, message, key values)."""
    subscribed = sorted(disc.subscribed)
    values = {"bag_path": rec.bag_path, "subscribed": subscribed,
              "waiting_for_publishers": disc.waiting, "dropped": rec.dropped}
    w = rec.writer
    if rec.error or w is None:
        state = f"not recording: {rec.error}" if rec.error else "closed"
        return (ERROR if rec.error else OK), state, values
    values.update({"messages": w.message_count, "bytes": w.bytes_written,
                   "flushes": w.flushes, "unflushed": w.unflushed,
                   "batches": rec.batches, "wake_topics": sorted(disc.wake_topics)})
    values.update({f"count {t}": n for t, n in w.counts.items()})
    values.update(rec.loss.summary())
    if rec.held:
        values["held_before_clock"] = len(rec.held)
        return (WARN, f"use_sim_time: waiting for /clock, {len(rec.held)} messages held",
                values)
    if disc.unrecordable:
        values["unrecordable"] = "; ".join(f"{t}: {r}" for t, r in disc.unrecordable.items())
        return (WARN, f"recording {len(subscribed)} topics; cannot record "
                f"{sorted(disc.unrecordable)}", values)
    if rec.loss.any or rec.dropped:
        return (WARN, rec.loss.line() or f"{rec.dropped} messages dropped", values)
    return OK, f"recording {len(subscribed)} topics to {rec.bag_path}", values
