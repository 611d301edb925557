"""
Simulated time at the moment a message was received.

The recorder takes messages in batches, after they were received, so the
time at which it happens to take a message is not its receive time.  DDS
stamps every sample on reception (``received_timestamp``, wall clock); with
``use_sim_time`` the log time wanted is the simulated time *then*: the value
of the last ``/clock`` message received before it.  :class:`ReceiptClock`
keeps the ``/clock`` receptions between two batches and answers that.
"""

from __future__ import annotations

from bisect import bisect_right

#: /clock and the samples its publisher sends right after it (the plant
#: publishes /clock t, then flow_rates t) reach the recorder through
#: separate readers, and their reception stamps can come out of order by a
#: few microseconds; a /clock received this soon after a message counts as
#: received before it.  A simulated step takes far longer (>= 1 ms).
CLOCK_RECEPTION_SLACK_NS = 1_000_000


#: /clock receptions kept (a message is taken at most a few batches after
#: it was received; 10 Hz simulated for 20 s of wall time, or 1000 steps)
HISTORY = 200


class ReceiptClock:
    """
    Maps wall-clock reception stamps to simulated time.

    ``sim(r) = c_j`` with ``j`` the last ``/clock`` reception at or before
    ``r + slack``; before the oldest one kept, the value before it.  Before
    the very first ``/clock`` (the recorder joined a running simulation and
    got, say, latched ``/rosout`` first) it is the first value: the time the
    recorder learnt, not 0, which would stretch the bag back to the start of
    the simulation.  The newest :data:`HISTORY` receptions are kept.

    Parameters
    ----------
    slack_ns : int
        See :data:`CLOCK_RECEPTION_SLACK_NS`; ``>= 0``.

    """

    def __init__(self, slack_ns: int = CLOCK_RECEPTION_SLACK_NS):
        if slack_ns < 0:
            raise ValueError(f"slack_ns must be >= 0, got {slack_ns}")
        self.slack_ns = int(slack_ns)
        self._received: list[int] = []
        self._sim: list[int] = []
        self.before_ns: int | None = None   # before the oldest kept reception

    @property
    def known(self) -> bool:
        """Whether any /clock has been received."""
        return bool(self._sim) or self.before_ns is not None

    @property
    def latest_ns(self) -> int:
        """The simulated time of the last /clock received."""
        return self._sim[-1] if self._sim else self._before()

    def _before(self) -> int:
        if self.before_ns is not None:
            return self.before_ns
        return self._sim[0] if self._sim else 0

    def add(self, received_ns: int, sim_ns: int) -> None:
        """
        A /clock message carrying ``sim_ns`` was received at ``received_ns``
        (wall ns; 0 when the middleware gives no reception stamp, and then it
        is simply the newest value).
        """
        if received_ns <= 0:
            self._received, self._sim, self.before_ns = [], [], int(sim_ns)
            return
        if self._received and received_ns < self._received[-1]:
            received_ns = self._received[-1]         # keep the stamps sorted
        self._received.append(int(received_ns))
        self._sim.append(int(sim_ns))
        if len(self._sim) > 2 * HISTORY:
            self.before_ns = self._sim[-HISTORY - 1]
            del self._received[:-HISTORY], self._sim[:-HISTORY]

    def sim_ns_at(self, received_ns: int) -> int:
        """
        Simulated time when a message stamped ``received_ns`` (wall ns) was
        received; the latest value if the stamp is missing (<= 0).
        """
        if received_ns <= 0:
            return self.latest_ns
        j = bisect_right(self._received, received_ns + self.slack_ns)
        return self._sim[j - 1] if j else self._before()
