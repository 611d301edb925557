"""
Matching each state estimate with the measurement of the same stamp.

The MPC's output-disturbance filter (:mod:`microflu_mpc.disturbance`)
compares the measured flows (``flow_rates``) with the estimate the filter
made from them (``state_estimate``, stamped like its measurement).  The two
arrive on different topics, in either order.  :class:`EstimateMatcher`
keeps the last measurements by stamp and, while the filter is on and a
measurement publisher exists, holds an estimate back until the measurement of
its stamp is in, so that the filter sees every sample whatever order the
executor delivers them in:

* an estimate whose measurement is already in goes on at once;
* an estimate without it waits; a newer estimate releases the one waiting
  (it goes on first, without its measurement), so estimates always go on in
  the order they came;
* the measurement of the waiting estimate's stamp releases it;
* after ``wait_s`` (wall) the waiting estimate goes on without it;
* an estimate whose measurement the filter *rejected* (its
  ``header.frame_id`` is :data:`REJECTED_FRAME_ID`: the filter's gate,
  :mod:`microflu_estimator.gate`, predicted over the sample) never waits and
  is never matched: the measurement of its stamp is forgotten, and one that
  arrives later is not kept, so the offset filter never sees a rejected
  reading (counted in :attr:`EstimateMatcher.rejected`).

Items are opaque (the node passes its messages); stamps are integer
nanoseconds.  This module is rclpy-free.

Examples
--------
>>> m = EstimateMatcher()
>>> m.on_estimate(100, "est@100", wall_s=0.0, hold=True)     # measurement not in yet
[]
>>> m.on_measurement(100, [1.0e-9], wall_s=0.1)               # releases it
['est@100']
>>> m.measurement(100)
[1e-09]

"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any

from microflu_common.topics import REJECTED_FRAME_ID

#: measurements kept to match estimates by stamp
CACHE_SIZE = 50
#: wall seconds an estimate waits for the measurement of its stamp (the
#: executor may hand us the estimate first); then the step goes on without it
WAIT_S = 0.5


def measurement_rejected(item) -> bool:
    """
    Whether the estimate ``item`` (a JointState) says its measurement was
    rejected (``header.frame_id``); items without a header never are.
    """
    return getattr(getattr(item, "header", None), "frame_id", "") == REJECTED_FRAME_ID


class EstimateMatcher:
    """
    Estimates held back until the measurement of their stamp arrives.

    Parameters
    ----------
    cache_size : int
        Measurements kept (oldest dropped first).
    wait_s : float
        Wall seconds an estimate waits for its measurement.

    Attributes
    ----------
    unmatched : int
        Steps that found measurements but none of their estimate's stamp.
    rejected : int
        Estimates whose measurement the filter rejected (never matched).

    """

    def __init__(self, cache_size: int = CACHE_SIZE, wait_s: float = WAIT_S):
        self.cache_size = cache_size
        self.wait_s = wait_s
        self._measurements: OrderedDict[int, Any] = OrderedDict()
        self._deferred: tuple[int, Any, float] | None = None   # (stamp, item, wall s)
        self.unmatched = 0
        self.rejected = 0
        self._rejected_stamps: OrderedDict[int, None] = OrderedDict()

    @property
    def waiting(self) -> bool:
        """True while an estimate is held back."""
        return self._deferred is not None

    def on_estimate(self, stamp_ns: int, item, wall_s: float, hold: bool) -> list:
        """
        An estimate stamped ``stamp_ns`` arrived; the items to process now,
        in order.  ``hold``: the filter is on and a measurement publisher
        exists (otherwise nothing is ever held).
        """
        out = [] if self._deferred is None else self._release()
        if measurement_rejected(item):
            self.rejected += 1
            self._measurements.pop(stamp_ns, None)
            self._rejected_stamps[stamp_ns] = None
            while len(self._rejected_stamps) > self.cache_size:
                self._rejected_stamps.popitem(last=False)
            return out + [item]
        if hold and stamp_ns not in self._measurements:
            self._deferred = (stamp_ns, item, wall_s)
            return out
        return out + [item]

    def on_measurement(self, stamp_ns: int, y, wall_s: float) -> list:
        """
        A valid measurement ``y`` stamped ``stamp_ns`` arrived; the items
        to process now (the estimate it was waiting for, if any).  A
        measurement whose estimate said it was rejected is not kept.
        """
        if stamp_ns in self._rejected_stamps:
            return []
        self._measurements[stamp_ns] = y
        while len(self._measurements) > self.cache_size:
            self._measurements.popitem(last=False)
        if self._deferred is not None and self._deferred[0] == stamp_ns:
            return self._release()
        return []

    def release_due(self, wall_s: float) -> list:
        """The waiting estimate, if it has waited more than ``wait_s``."""
        if self._deferred is not None and wall_s - self._deferred[2] > self.wait_s:
            return self._release()
        return []

    def _release(self) -> list:
        item, self._deferred = self._deferred[1], None
        return [item]

    def measurement(self, stamp_ns: int | None):
        """
        The measurement stamped ``stamp_ns`` (None if not in); a miss while
        measurements are kept counts as :attr:`unmatched`.
        """
        y = self._measurements.get(stamp_ns)
        if y is None and self._measurements and stamp_ns not in self._rejected_stamps:
            self.unmatched += 1
        return y

    def clear(self) -> None:
        """Forget the measurements (inputs resumed after a stale period)."""
        self._measurements.clear()
        self._rejected_stamps.clear()
