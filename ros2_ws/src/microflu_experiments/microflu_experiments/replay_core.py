"""The replay's logic without rclpy: which bag topics it plays with which QoS,
when it starts, and the publishing loop around
:class:`microflu_experiments.playback.Player` (``/clock``, progress, the
end).

* **QoS**: rosbag2's ``adapt_offer_to_recorded_offers`` -- the recorded
  publishers' reliability and durability when they all agree, else reliable
  / volatile.
* **Start**: after ``start_delay_s`` (wall) and once every topic of
  ``wait_for_topics`` has a subscriber, at most ``wait_timeout_s`` longer
  (then it plays anyway, with a warning).
* **/clock** (``publish_clock``): the bag time at ``clock_rate_hz`` and right
  before each message; a value is never sent twice in a row.
* **End**: ``DRAIN_S`` after the last message (delivery) the loop reports
  itself finished.
"""

from __future__ import annotations

import math
import time
from typing import Callable, Mapping, Sequence

from microflu_common.topics import CLOCK

from .anybag import open_bag
from .bag import BagError, BagMessage, BagReader
from .discovery import Request
from .msgdefs import DefinitionError, message_class
from .playback import Player

WAIT_POLL_S = 0.02      # s, while waiting to start
MAX_SLEEP_S = 0.05      # s, longest sleep of the playback thread
#: wall seconds to keep the node alive after the last message (delivery)
DRAIN_S = 0.5


def qos_for_offers(offers: Sequence[Mapping]) -> Request:
    """rosbag2's adapt_offer_to_recorded_offers: the recorded publishers'
    reliability and durability when they all agree, else reliable/volatile
    (names as metadata version 9 writes them, or older integer enums)."""
    rel = {o.get("reliability") for o in offers}
    dur = {o.get("durability") for o in offers}
    reliable, latched = True, False
    if len(rel) == 1 and len(dur) == 1:
        if rel == {"best_effort"} or rel == {2}:
            reliable = False
        if dur == {"transient_local"} or dur == {1}:
            latched = True
    return Request(reliable, latched)


def open_player(values: Mapping, clock: Callable[[], float] = time.monotonic) -> Player:
    """The bag and its schedule from the replay's parameter values.

    Raises
    ------
    ValueError
        No ``bag_path``, a bag that cannot be read, a topic it does not hold,
        or nothing to play; the message says which.
    """
    if not values["bag_path"]:
        raise ValueError("parameter 'bag_path' is empty: pass -p bag_path:=/path/to/bag")
    try:
        reader = open_bag(values["bag_path"])
        selected = [t for t in (values["topics"] or sorted(reader.topics))
                    if not (values["publish_clock"] and t == CLOCK)]
        return Player(reader, selected, rate=values["rate"],
                      start_offset_s=values["start_offset_s"], loop=values["loop"],
                      clock=clock)
    except BagError as exc:
        raise ValueError(str(exc)) from None


def publications(reader: BagReader, topics: Sequence[str]) -> list[tuple[str, object, Request]]:
    """(topic, message class, QoS request) of each topic to play.

    Raises
    ------
    ValueError
        A type that is not installed.
    """
    out = []
    for t in topics:
        info = reader.topics[t]
        try:
            cls = message_class(info.type)
        except DefinitionError as exc:
            raise ValueError(f"cannot replay {t}: {exc}") from None
        out.append((t, cls, qos_for_offers(info.offered_qos_profiles)))
    return out


def recovery_warning(reader: BagReader) -> str | None:
    """The warning for a bag that was not closed cleanly (None if it was)."""
    if reader.complete:
        return None
    return ("bag was not closed cleanly; playing what was recovered: "
            + "; ".join(r.problem for r in reader.recovery if not r.complete))


class ReplayLoop:
    """What the playback thread does on each wake-up (:meth:`tick`).

    Parameters
    ----------
    player : Player
        Built with the same ``clock``.
    publish : callable
        ``publish(message)`` sends one :class:`~.bag.BagMessage`.
    publish_clock : callable, optional
        ``publish_clock(ns)`` sends ``/clock``; None = no ``/clock``.
    subscribers : callable
        ``subscribers(topic)``: how many subscribe to it now.
    log : callable
        ``log(level, text)`` with level ``'info'`` or ``'warning'``.
    clock : callable
        Monotonic wall clock in s.
    """

    def __init__(self, player: Player, *, publish: Callable[[BagMessage], None],
                 publish_clock: Callable[[int], None] | None = None,
                 clock_rate_hz: float = 100.0, start_delay_s: float = 1.0,
                 wait_for_topics: Sequence[str] = (), wait_timeout_s: float = 10.0,
                 progress_period_s: float = 5.0,
                 subscribers: Callable[[str], int] = lambda topic: 0,
                 log: Callable[[str, str], None] = lambda level, text: None,
                 clock: Callable[[], float] = time.monotonic):
        self.player = player
        self._publish, self._publish_clock = publish, publish_clock
        self.clock_period_s = 1.0 / clock_rate_hz
        self.start_delay_s, self.wait_timeout_s = start_delay_s, wait_timeout_s
        self.wait_for_topics = list(wait_for_topics)
        self.progress_period_s = progress_period_s
        self._subscribers, self._log, self._clock = subscribers, log, clock
        self._last_clock = -1.0
        self._last_clock_ns = -1
        self._created = clock()
        self._last_progress = self._created
        self._done_at: float | None = None
        self.finished = False

    def _ready(self, now: float) -> bool:
        waited = now - self._created
        if waited < self.start_delay_s:
            return False
        missing = [t for t in self.wait_for_topics if self._subscribers(t) == 0]
        if missing and waited < self.start_delay_s + self.wait_timeout_s:
            return False
        if missing:
            self._log("warning", f"no subscriber on {missing} after "
                                 f"{self.wait_timeout_s:g} s; playing anyway")
        return True

    def _send_clock(self, ns: int) -> None:
        if self._publish_clock is not None and ns != self._last_clock_ns:
            self._publish_clock(ns)
            self._last_clock_ns = ns

    def tick(self) -> float:
        """Publish what is due; returns the wall seconds until there is more to do."""
        if self.finished:
            return math.inf
        now = self._clock()
        pl = self.player
        if not pl.started:
            if not self._ready(now):
                return WAIT_POLL_S
            pl.start()
            self._send_clock(pl.bag_time_ns(now))
            now = self._clock()
        for m in pl.due(now):
            self._send_clock(m.log_time_ns)
            self._publish(m)
        wait = min(pl.seconds_to_next(now), MAX_SLEEP_S)
        if self._publish_clock is not None:
            if now - self._last_clock >= self.clock_period_s:
                self._last_clock = now
                self._send_clock(pl.bag_time_ns(now))
            wait = min(wait, self._last_clock + self.clock_period_s - now)
        if self.progress_period_s > 0 and now - self._last_progress >= self.progress_period_s:
            self._last_progress = now
            self._log("info", self.progress(now))
        if pl.done:
            if self._done_at is None:
                self._done_at = now
                self._log("info", f"replay done: {pl.sent} messages published")
            if now - self._done_at >= DRAIN_S:
                self.finished = True
                return math.inf
            wait = min(wait, self._done_at + DRAIN_S - now)
        return max(wait, 0.0)

    def progress(self, now: float) -> str:
        """The progress line at wall time ``now``."""
        pl = self.player
        return (f"replay {100 * pl.fraction:5.1f} % (bag t="
                f"{(pl.bag_time_ns(now) - pl.b0) * 1e-9:.1f}/{(pl.b_end - pl.b0) * 1e-9:.1f}"
                f" s, {pl.sent} messages{f', cycle {pl.cycle + 1}' if pl.loop else ''})")
