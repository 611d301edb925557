"""
Playback schedule of a bag: which recorded messages are due when (the core
of the ``replay`` node; no rclpy).

A message logged at bag time ``t`` is due at wall time
``w0 + (t - b0) / rate``, where ``b0`` = bag start + ``start_offset_s`` and
``w0`` is when playback started, so the original spacing is kept, scaled by
``rate``.  With ``loop`` the bag restarts from ``b0`` as soon as its last
message was sent (the next cycle's ``w0`` is that instant).  The bag time of
the current instant (for ``/clock``) advances at ``rate`` between messages and
never passes the next message's time.
"""

from __future__ import annotations

import math
import time
from typing import Callable, Iterable, Iterator

from .bag import BagError, BagMessage, BagReader


class Player:
    """
    Parameters
    ----------
    reader : BagReader
    topics : iterable of str, optional
        Only these bag topics (all if None or empty).
    rate : float
        Playback speed factor (> 0); 10 = ten times faster.
    start_offset_s : float
        Skip the first seconds of the bag (>= 0).
    loop : bool
        Restart at the end.
    clock : callable
        Monotonic wall clock in seconds.

    Raises
    ------
    BagError
        A requested topic is not in the bag, or the selection is empty.
    ValueError
        ``rate <= 0`` or a negative offset.

    """

    def __init__(self, reader: BagReader, topics: Iterable[str] | None = None, *,
                 rate: float = 1.0, start_offset_s: float = 0.0, loop: bool = False,
                 clock: Callable[[], float] = time.monotonic):
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"rate must be a finite number > 0, got {rate}")
        if not (math.isfinite(start_offset_s) and start_offset_s >= 0):
            raise ValueError(f"start_offset_s must be >= 0, got {start_offset_s}")
        self.reader = reader
        selected = list(topics or [])
        unknown = [t for t in selected if t not in reader.topics]
        if unknown:
            raise BagError(f"topics {unknown} are not in the bag (it has "
                           f"{sorted(reader.topics)})")
        self.topics = selected or sorted(reader.topics)
        self.rate = float(rate)
        self.loop = bool(loop)
        self._clock = clock
        self.b0 = reader.start_ns + int(round(start_offset_s * 1e9))
        self.b_end = reader.end_ns
        if reader.message_count == 0 or self.b0 > self.b_end:
            raise BagError(f"nothing to play: the bag has {reader.message_count} messages "
                           f"and {reader.duration_s:.3f} s, offset {start_offset_s} s")
        self.w0: float | None = None
        self.cycle = 0
        self.sent = 0
        self.done = False
        self._it: Iterator[BagMessage] | None = None
        self._next: BagMessage | None = None

    # ------------------------------------------------------------------
    def _open_cycle(self) -> None:
        self._it = self.reader.messages(self.topics, start_ns=self.b0)
        self._next = next(self._it, None)
        if self._next is None:
            raise BagError("the selected topics have no message after the start offset")

    def start(self) -> None:
        """Start playback now (wall time of bag time ``b0``)."""
        if self._it is None:
            self._open_cycle()
        self.w0 = self._clock()

    @property
    def started(self) -> bool:
        return self.w0 is not None

    def due_wall(self, log_time_ns: int) -> float:
        return self.w0 + (log_time_ns - self.b0) * 1e-9 / self.rate

    def due(self, now: float | None = None) -> list[BagMessage]:
        """Messages whose time has come (in order); advances the playback."""
        if not self.started or self.done:
            return []
        now = self._clock() if now is None else now
        out = []
        while self._next is not None and self.due_wall(self._next.log_time_ns) <= now:
            out.append(self._next)
            self.sent += 1
            self._next = next(self._it, None)
            if self._next is None:
                if self.loop:
                    self.cycle += 1
                    self.w0 = max(now, self.due_wall(out[-1].log_time_ns))
                    self._open_cycle()
                else:
                    self.done = True
        return out

    def seconds_to_next(self, now: float | None = None) -> float:
        """Wall seconds until the next message is due (inf when done)."""
        if self.done or self._next is None or not self.started:
            return math.inf
        now = self._clock() if now is None else now
        return max(self.due_wall(self._next.log_time_ns) - now, 0.0)

    def bag_time_ns(self, now: float | None = None) -> int:
        """Bag time at this instant (for ``/clock``)."""
        if not self.started:
            return self.b0
        now = self._clock() if now is None else now
        t = self.b0 + int((now - self.w0) * self.rate * 1e9)
        if self._next is not None:
            t = min(t, self._next.log_time_ns)
        return max(min(t, self.b_end), self.b0)

    @property
    def fraction(self) -> float:
        """Position in the current cycle, 0..1 of the played span."""
        if self._next is None:
            return 1.0
        span = max(self.b_end - self.b0, 1)
        return min(max((self._next.log_time_ns - self.b0) / span, 0.0), 1.0)
