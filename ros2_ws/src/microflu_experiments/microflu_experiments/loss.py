"""
What a recording may have lost, counted three independent ways (rclpy-free).

* **Sample lost** (``message_lost`` QoS events): samples the middleware knows
  it never delivered to a recording subscription (the node polls the
  rmw's count; :meth:`LossCounters.sample_lost` takes the running total).
* **Queue overflow**: a batch that took a full subscription queue
  (``qos_depth`` messages) may have lost the oldest ones -- keep-last
  history overwrites them silently, reliable or not.
* **Stamp gaps** on periodic topics: a stamped topic whose stamps advance in
  equal steps (a lockstep or fixed-rate publisher, and ``/clock``) that
  skips ``k`` steps lost ``k`` messages.  A topic counts as periodic once
  :data:`PERIODIC_MIN_SAMPLES` increments are in and at least
  :data:`PERIODIC_FRACTION` of them equal the smallest one (within
  :data:`PERIOD_TOLERANCE`); topics with several publishers
  (``/diagnostics``) or event-driven ones are not.

A lost ``/clock`` does not lose a message but misplaces the messages received
meanwhile on the bag's time axis (their log time is the simulated time of the
``/clock`` received before them): it is counted like the others.
"""

from __future__ import annotations

from dataclasses import dataclass, field

PERIODIC_MIN_SAMPLES = 20
PERIODIC_FRACTION = 0.9
PERIOD_TOLERANCE = 0.01


@dataclass
class StampGaps:
    """Stamp increments of one topic: its period and the steps it skipped."""

    last_ns: int | None = None
    period_ns: int = 0            # smallest positive increment seen
    increments: int = 0
    regular: int = 0              # increments equal to the period
    skipped: int = 0              # steps missing, summed over the gaps
    gaps: int = 0
    first_gap_ns: int | None = None

    def add(self, stamp_ns: int | None) -> None:
        """One received message stamped ``stamp_ns`` (None: unstamped)."""
        if stamp_ns is None:
            return
        last, self.last_ns = self.last_ns, stamp_ns
        if last is None:
            return
        inc = stamp_ns - last
        self.increments += 1
        if inc <= 0:
            return
        if self.period_ns == 0 or inc < self.period_ns * (1 - PERIOD_TOLERANCE):
            # a smaller step: what was counted against the old one is void
            self.period_ns, self.regular, self.skipped, self.gaps = inc, 0, 0, 0
            self.increments, self.first_gap_ns = 1, None
        steps = inc / self.period_ns
        if abs(steps - 1) <= PERIOD_TOLERANCE:
            self.regular += 1
        elif steps > 1.5 and abs(steps - round(steps)) <= PERIOD_TOLERANCE * steps:
            self.skipped += round(steps) - 1
            self.gaps += 1
            if self.first_gap_ns is None:
                self.first_gap_ns = last

    @property
    def periodic(self) -> bool:
        """Whether the topic's stamps advance in equal steps (see the module)."""
        return (self.increments >= PERIODIC_MIN_SAMPLES
                and self.regular >= PERIODIC_FRACTION * self.increments)

    @property
    def lost(self) -> int:
        """Messages missing between the stamps (0 unless periodic)."""
        return self.skipped if self.periodic else 0


@dataclass
class LossCounters:
    """Every way a recording may have lost messages, per topic."""

    qos_depth: int
    sample_lost_by_topic: dict = field(default_factory=dict)
    overflows_by_topic: dict = field(default_factory=dict)
    stamps: dict = field(default_factory=dict)

    def taken(self, topic: str, n: int) -> None:
        """A batch took ``n`` messages of ``topic`` from its queue."""
        if n >= self.qos_depth:
            self.overflows_by_topic[topic] = self.overflows_by_topic.get(topic, 0) + 1

    def stamp(self, topic: str, stamp_ns: int | None) -> None:
        """A message of ``topic`` stamped ``stamp_ns`` was received."""
        gaps = self.stamps.get(topic)
        if gaps is None:
            gaps = self.stamps[topic] = StampGaps()
        gaps.add(stamp_ns)

    def sample_lost(self, topic: str, total: int) -> None:
        """The middleware's running total of lost samples on ``topic``."""
        self.sample_lost_by_topic[topic] = max(int(total),
                                               self.sample_lost_by_topic.get(topic, 0))

    @property
    def stamp_gaps(self) -> dict[str, int]:
        """Messages missing from the stamps of each periodic topic that lost any."""
        return {t: g.lost for t, g in self.stamps.items() if g.lost}

    @property
    def periodic_topics(self) -> list[str]:
        return sorted(t for t, g in self.stamps.items() if g.periodic)

    @property
    def any(self) -> bool:
        """Whether anything may have been lost."""
        return bool(any(self.sample_lost_by_topic.values()) or self.overflows_by_topic
                    or self.stamp_gaps)

    def summary(self) -> dict[str, str]:
        """Flat ``key: value`` strings (diagnostics values, bag custom_data)."""
        def fmt(d: dict) -> str:
            return ", ".join(f"{t}={n}" for t, n in sorted(d.items()) if n) or "none"
        first = {t: g.first_gap_ns for t, g in self.stamps.items() if g.lost}
        return {"loss_sample_lost": fmt(self.sample_lost_by_topic),
                "loss_queue_overflows": fmt(self.overflows_by_topic),
                "loss_stamp_gaps": fmt(self.stamp_gaps),
                "loss_first_gap_after_s": fmt({t: f"{ns * 1e-9:.3f}"
                                               for t, ns in first.items()}),
                "loss_periodic_topics": ", ".join(self.periodic_topics) or "none"}

    def line(self) -> str:
        """One line for the log: what may have been lost, or ''."""
        if not self.any:
            return ""
        s = self.summary()
        return (f"possible message loss: sample lost {s['loss_sample_lost']}; full queues "
                f"(qos_depth {self.qos_depth}) {s['loss_queue_overflows']}; stamp gaps "
                f"{s['loss_stamp_gaps']}")
