"""
The recorder's DDS plumbing (rclpy): the QoS of a recording subscription,
taking a whole queue without an executor, and polling the middleware's count
of lost samples.  Used by :mod:`.recorder_node` (and ``qos_for`` by replay).
"""

from __future__ import annotations

from rclpy.event_handler import (QoSSubscriptionEventType, SubscriptionEventCallbacks,
                                 UnsupportedEventTypeError)
from rclpy.exceptions import InvalidHandle
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

from microflu_common.topics import CLOCK


def qos_for(request, depth: int) -> QoSProfile:
    """The keep-last QoS of a :class:`~.discovery.Request` (recorder and replay)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=(ReliabilityPolicy.RELIABLE if request.reliable
                                   else ReliabilityPolicy.BEST_EFFORT),
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if request.latched
                                  else DurabilityPolicy.VOLATILE))


def take_all(sub, raw: bool) -> list:
    """Every message queued on ``sub``, as (message, info) pairs."""
    out = []
    try:
        while True:
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, raw)
            if taken is None:
                return out
            out.append(taken)
    except InvalidHandle:          # destroyed meanwhile (shutdown)
        return out


def events() -> SubscriptionEventCallbacks:
    # no QoS-event waitables (they made every executor round ~3x dearer): the
    # recorder adapts to the offers itself and polls message_lost (LostPoll)
    return SubscriptionEventCallbacks(use_default_callbacks=False)


class LostPoll:
    """
    The rmw's running count of samples lost on one subscription, polled
    (an event handle on no wait set: it costs nothing between polls); None
    where the rmw does not report it.
    """

    def __init__(self, sub):
        try:
            with sub.handle:
                self._handle = _rclpy.EventHandle(
                    sub.handle, QoSSubscriptionEventType.RCL_SUBSCRIPTION_MESSAGE_LOST)
        except (UnsupportedEventTypeError, RuntimeError):
            self._handle = None

    def total(self) -> int | None:
        if self._handle is None:
            return None
        try:
            with self._handle:
                return int(self._handle.take_event().total_count)
        except (InvalidHandle, RuntimeError, AttributeError):
            return None


def clock_subscription(taps, depth: int, reliable: bool):
    """The recorder's ``/clock`` subscription on ``taps`` (taken with each batch)."""
    return taps.create_subscription(
        ClockMsg, CLOCK, lambda msg: None,
        QoSProfile(depth=depth, reliability=(ReliabilityPolicy.RELIABLE if reliable
                                             else ReliabilityPolicy.BEST_EFFORT)),
        event_callbacks=events())


def poll_lost(polls: dict, loss) -> None:
    """
    Each subscription's lost-sample total (``{topic: LostPoll}``) into ``loss``
    (a :class:`~.loss.LossCounters`).
    """
    for topic, poll in polls.items():
        total = poll.total()
        if total is not None:
            loss.sample_lost(topic, total)
