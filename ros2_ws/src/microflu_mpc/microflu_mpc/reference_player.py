"""
What ``reference_node`` decides, without ROS: when a profile starts, which
setpoints fall due, which requests are pending, and which lockstep
acknowledgements wait for an answer.

* :class:`ReferencePlayer`: profile time 0 is ``start_time_s`` on the node
  clock, or the moment the controller's parameter service is found if that is
  later.  Values are evaluated at the scheduled profile times
  (``profile.update_times(ramp_update_period_s)``), not at the instant a
  callback happens to run, so a run is reproducible; if several updates fell
  due at once only the latest is sent.  The profile has finished once its
  last update is sent and its duration has passed.  In lockstep (see
  :mod:`microflu_common.lockstep`) the setpoints of the controller's next step
  are those due at ``stamp + sample_time_s``.
* :class:`RequestBook`: requests sent to the controller's ``set_parameters``
  and not answered yet, their time-outs, the failures, and the
  ``reference_ack`` stamps held until the request they wait for is answered.

Times are node-clock seconds (profile and schedule) or wall seconds
(time-outs); stamps are integer nanoseconds.  This module is rclpy-free.

Examples
--------
>>> from microflu_mpc.profiles import profile_from_dict
>>> profile = profile_from_dict("p", {"kind": "steps", "duration": 2.0,
...                                   "lines": [[[0.0, 1.0], [1.0, 2.0]]]})
>>> player = ReferencePlayer(profile, ramp_period_s=0.1, start_time_s=0.0,
...                          sample_time_s=0.1)
>>> player.start(found_s=0.5)                 # the service appeared at 0.5 s
0.0
>>> player.due(player.profile_time_s(0.5))
(0.0, [1.0])
>>> player.due(player.profile_time_s(1.2)), player.state
(None, 'playing')
>>> player.due(player.profile_time_s(1.5)), player.state
((1.0, [2.0]), 'playing')
>>> player.due(player.profile_time_s(2.5)), player.state
(None, 'finished')

"""

from __future__ import annotations

from typing import Any

import numpy as np
from microflu_common.units import M3_S_PER_UL_S, ns_to_s

from . import preview
from .profiles import Profile
from .supervisor import ERROR, OK, WARN

#: slack (s) on profile times: a value due at t is due at t - 1e-9 too
TIME_EPS_S = 1e-9

WAITING, PLAYING, FINISHED = "waiting", "playing", "finished"


class ReferencePlayer:
    """
    The schedule of one profile and where playing it has got to.

    Parameters
    ----------
    profile : Profile
    ramp_period_s : float
        ``ramp`` profiles: time between two updates (s).
    start_time_s : float
        Node-clock time of profile time 0, unless the service appears later.
    sample_time_s : float
        The controller's sample time (s): the lockstep preview of one step.

    Attributes
    ----------
    schedule : ndarray
        Profile times of the updates (s).
    state : str
        ``waiting`` (for the service), ``playing`` or ``finished``.
    t0_s : float or None
        Node-clock time of profile time 0, once started.
    next_index : int
        Index of the first update of ``schedule`` not sent yet.
    last_setpoints_ul_s : list of float

    """

    def __init__(self, profile: Profile, ramp_period_s: float, start_time_s: float,
                 sample_time_s: float):
        self.profile = profile
        self.start_time_s = start_time_s
        self.sample_time_s = sample_time_s
        self.schedule = profile.update_times(ramp_period_s)
        self.state = WAITING
        self.t0_s: float | None = None
        self.next_index = 0
        self.last_setpoints_ul_s: list[float] = []
        self._next_preview_s = -np.inf

    def start(self, found_s: float) -> float:
        """
        The service was found at node-clock ``found_s``: the profile starts.
        Returns how late it starts after ``start_time_s`` (s, 0 if not late).
        """
        self.t0_s = max(self.start_time_s, found_s)
        self.state = PLAYING
        if self.start_time_s > 0 and found_s > self.start_time_s + TIME_EPS_S:
            return found_s - self.start_time_s
        return 0.0

    def profile_time_s(self, now_s: float) -> float | None:
        """Profile time at node-clock ``now_s`` (None before the start)."""
        return None if self.t0_s is None else now_s - self.t0_s

    def step_time_s(self, stamp_ns: int) -> float:
        """
        lockstep: the profile time of the controller's step after the one
        stamped ``stamp_ns``.
        """
        return ns_to_s(stamp_ns) + self.sample_time_s - self.t0_s

    def due(self, t: float) -> tuple[float, list[float]] | None:
        """
        The update due at profile time ``t`` if it was not sent yet:
        ``(scheduled time, setpoints in uL/s)``, else None.  Sets
        :attr:`state` to ``finished`` once the last update is out and the
        duration has passed.
        """
        out = None
        due = int(np.searchsorted(self.schedule, t + TIME_EPS_S, side="right"))
        if due > self.next_index:
            t_update = float(self.schedule[due - 1])
            values = [float(v) for v in self.profile.setpoints_ul_s(t_update)]
            self.last_setpoints_ul_s = values
            out = (t_update, values)
            self.next_index = due
        if self.next_index >= len(self.schedule) and t >= self.profile.duration_s - TIME_EPS_S:
            self.state = FINISHED
        return out

    def preview(self, now_s: float, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """
        The setpoints this player will set at the controller steps
        ``now_s + T, .., now_s + steps T`` (node clock), as :meth:`due` would
        evaluate them: ``(node-clock times (steps,), setpoints (steps, n) uL/s)``
        (the message of :mod:`microflu_mpc.preview`).  Started players only.
        """
        times = now_s + self.sample_time_s * np.arange(1, steps + 1)
        idx = np.searchsorted(self.schedule, times - self.t0_s + TIME_EPS_S, side="right") - 1
        at = self.schedule[np.clip(idx, 0, len(self.schedule) - 1)]
        return times, np.array([self.profile.setpoints_ul_s(float(t)) for t in at], dtype=float)

    def preview_due(self, now_s: float, steps: int, line_names):
        """
        The ``setpoint_preview`` message parts ``(dims, data)``
        (:func:`microflu_mpc.preview.layout`, m^3/s) of the steps after
        ``now_s`` if a sample has passed since the last one, else None (also
        with ``steps`` = 0, or before the start).
        """
        if steps <= 0 or self.state != PLAYING or now_s < self._next_preview_s:
            return None
        self._next_preview_s = now_s + (1.0 - 1e-3) * self.sample_time_s
        times, values = self.preview(now_s, steps)
        return preview.layout(times, values * M3_S_PER_UL_S, line_names)


class RequestBook:
    """
    Requests in flight, failures and the acknowledgements they hold.

    Attributes
    ----------
    sent, failures : int
    last_failure : str

    """

    def __init__(self):
        self.sent = 0
        self.failures = 0
        self.last_failure = ""
        self._pending: dict[int, tuple[Any, float, str]] = {}
        self._acks: dict[int, Any] = {}       # request id -> stamp to acknowledge
        self._next_id = 0

    def __len__(self) -> int:
        return len(self._pending)

    def count(self) -> None:
        """A request is about to be sent (counted even if it cannot be)."""
        self.sent += 1

    def add(self, handle, wall_s: float, what: str) -> int:
        """A request went out at ``wall_s``; its id."""
        self._next_id += 1
        self._pending[self._next_id] = (handle, wall_s, what)
        return self._next_id

    def answered(self, rid: int) -> str | None:
        """
        The answer to ``rid`` came: what it asked for, or None if it had
        already timed out.
        """
        entry = self._pending.pop(rid, None)
        return None if entry is None else entry[2]

    def expired(self, wall_s: float, timeout_s: float) -> list[tuple[int, Any, str]]:
        """
        Requests older than ``timeout_s`` at ``wall_s``, removed:
        ``(id, handle, what)``.
        """
        out = [(rid, handle, what) for rid, (handle, sent, what) in self._pending.items()
               if wall_s - sent > timeout_s]
        for rid, _, _ in out:
            del self._pending[rid]
        return out

    def fail(self, what: str, reason: str) -> None:
        self.failures += 1
        self.last_failure = f"{what}: {reason}"

    def hold_ack(self, rid: int, stamp) -> None:
        """lockstep: acknowledge ``stamp`` once ``rid`` is answered (or timed out)."""
        self._acks[rid] = stamp

    def pop_ack(self, rid: int):
        """The stamp ``rid`` held (None if none)."""
        return self._acks.pop(rid, None)


def reference_status(player: ReferencePlayer, book: RequestBook, *, profile_name: str,
                     service_name: str, now_s: float) -> tuple[int, str, dict]:
    """
    (level, message, key-values) of ``reference_node``'s diagnostics:
    ERROR after any failed request, WARN while waiting for the service.
    """
    if book.failures:
        level, message = ERROR, f"{book.failures} requests failed; last: {book.last_failure}"
    elif player.state == WAITING:
        level, message = WARN, f"waiting for {service_name}"
    else:
        level, message = OK, player.state
    t = player.profile_time_s(now_s)
    return level, message, {
        "state": player.state,
        "profile": profile_name,
        "kind": player.profile.kind,
        "controller_service": service_name,
        "profile_time_s": "" if t is None else float(t),
        "duration_s": float(player.profile.duration_s),
        "requests_sent": book.sent,
        "requests_pending": len(book),
        "failures": book.failures,
        "last_failure": book.last_failure,
        "last_setpoints_ul_s": player.last_setpoints_ul_s,
    }
