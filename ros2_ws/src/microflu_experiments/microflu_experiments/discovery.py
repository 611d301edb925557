"""Which topics the recorder subscribes, with which QoS, and what it does when
publishers appear (the recorder's discovery, rclpy-free).

A topic is subscribed once a publisher is discovered; its type, type hash
(RIHS01) and every publisher's offered QoS come from the graph and go into
the bag.  The request follows the offers like rosbag2's
``adapt_request_to_offers``: reliable only if every publisher is reliable,
transient-local only if every publisher is, so that best-effort sensor
streams are taken best effort; a later publisher that needs a weaker request
makes the recorder re-subscribe.  A topic whose type is not installed is
reported once and never retried.

The node turns each ``TopicEndpointInfo`` into an :class:`Offer` and carries
out the :meth:`Discovery.plan` it gets back.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Sequence

from .bag import TopicInfo, qos_profile_dict
from .msgdefs import DefinitionError, full_definition, message_class, starts_with_stamp


def taps_node_name(recorder_name: str) -> str:
    """Name of the helper node that holds a recorder's non-wake subscriptions
    (hidden: a leading underscore); ``ros2 topic info -v`` shows it."""
    return f"_{recorder_name}_taps"


class Offer(NamedTuple):
    """One publisher of a topic, as the graph reports it."""

    type: str               # "sensor_msgs/msg/JointState"
    type_hash: str          # "RIHS01_..."
    reliable: bool
    latched: bool           # durability transient local
    profile: dict           # the offered QoS in rosbag2's form (bag.qos_profile_dict)


#: rmw enum values of RELIABLE and TRANSIENT_LOCAL (rclpy's policies are IntEnums)
RELIABLE = 1
TRANSIENT_LOCAL = 1


def offer(info) -> Offer:
    """A graph endpoint (rclpy's ``TopicEndpointInfo``: ``topic_type``,
    ``topic_type_hash``, ``qos_profile``) as an :class:`Offer`."""
    q = info.qos_profile
    return Offer(info.topic_type, str(info.topic_type_hash),
                 int(q.reliability) == RELIABLE, int(q.durability) == TRANSIENT_LOCAL,
                 qos_profile_dict(
                     history=int(q.history), depth=int(q.depth),
                     reliability=int(q.reliability), durability=int(q.durability),
                     deadline_ns=q.deadline.nanoseconds, lifespan_ns=q.lifespan.nanoseconds,
                     liveliness=int(q.liveliness),
                     liveliness_lease_duration_ns=q.liveliness_lease_duration.nanoseconds,
                     avoid_ros_namespace_conventions=bool(
                         q.avoid_ros_namespace_conventions)))


class Request(NamedTuple):
    """The QoS a recording subscription asks for (history keep-last)."""

    reliable: bool
    latched: bool


def request_for_offers(offers: Sequence[Offer]) -> Request:
    """rosbag2's adapt_request_to_offers: reliable / transient-local only if
    every publisher offers it."""
    return Request(reliable=all(o.reliable for o in offers),
                   latched=all(o.latched for o in offers))


def weaker(current: Request, wanted: Request) -> bool:
    """Whether ``wanted`` drops a guarantee that ``current`` asks for (a
    subscription asking for more than a publisher offers never matches it)."""
    return ((current.reliable and not wanted.reliable)
            or (current.latched and not wanted.latched))


class Subscribed(NamedTuple):
    request: Request
    msg_cls: Any            # the generated message class
    stamped: bool           # the CDR starts with a stamp (counted for gaps)


class Subscribe(NamedTuple):
    """Register ``info`` in the bag and subscribe with ``request``."""

    topic: str
    info: TopicInfo
    subscribed: Subscribed
    warning: str = ""


class Resubscribe(NamedTuple):
    """A new publisher offers less: take what is queued, then subscribe anew."""

    topic: str
    request: Request


class Unrecordable(NamedTuple):
    """The type cannot be recorded (not installed); never retried."""

    topic: str
    reason: str
    warning: str = ""


class Discovery:
    """The recorded topics and the state of their subscriptions.

    Parameters
    ----------
    topics : sequence of str
        Fully qualified names, in subscription order.
    wake_topics : iterable of str
        The subset whose messages start a batch (checked by
        :class:`~microflu_experiments.recording.RecorderConfig`).
    """

    def __init__(self, topics: Sequence[str], wake_topics=()):
        self.topics = list(topics)
        self.wake_topics = set(wake_topics)
        self.subscribed: dict[str, Subscribed] = {}
        self.unrecordable: dict[str, str] = {}

    def candidates(self) -> list[str]:
        """Topics to look up in the graph (all but the unrecordable)."""
        return [t for t in self.topics if t not in self.unrecordable]

    @property
    def waiting(self) -> list[str]:
        """Topics without a publisher yet."""
        return [t for t in self.topics if t not in self.subscribed
                and t not in self.unrecordable]

    def plan(self, topic: str, offers: Sequence[Offer]):
        """What to do about ``topic`` now that the graph shows ``offers``:
        None (nothing), :class:`Subscribe`, :class:`Resubscribe` or
        :class:`Unrecordable` (recorded here at once)."""
        if not offers:
            return None
        current = self.subscribed.get(topic)
        if current is not None:
            want = request_for_offers(offers)
            return Resubscribe(topic, want) if weaker(current.request, want) else None
        msgtype = offers[0].type
        others = sorted({o.type for o in offers} - {msgtype})
        warning = ""
        if others:
            warning = (f"{topic} has publishers of several types {[msgtype] + others}; "
                       f"recording {msgtype}")
            offers = [o for o in offers if o.type == msgtype]
        try:
            msg_cls = message_class(msgtype)
            definition = full_definition(msgtype)
        except DefinitionError as exc:
            self.unrecordable[topic] = str(exc)
            return Unrecordable(topic, str(exc), warning)
        info = TopicInfo(name=topic, type=msgtype, definition=definition,
                         offered_qos_profiles=[o.profile for o in offers],
                         type_description_hash=offers[0].type_hash)
        return Subscribe(topic, info, Subscribed(request_for_offers(offers), msg_cls,
                                                 starts_with_stamp(msgtype, definition)),
                         warning)

    def done(self, topic: str, subscribed: Subscribed) -> None:
        """The node subscribed ``topic`` as ``subscribed``."""
        self.subscribed[topic] = subscribed
