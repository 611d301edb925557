"""
The recorder's discovery without DDS: which QoS a subscription asks for
given the publishers' offers (rosbag2's adaptation), when it re-subscribes,
what goes into the bag for a new topic, mixed and unknown types.
"""

from types import SimpleNamespace

import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, ReliabilityPolicy

from microflu_experiments.bag import qos_profile_dict
from microflu_experiments.discovery import (Discovery, Offer, Request, Resubscribe, Subscribe,
                                            Unrecordable, offer, request_for_offers,
                                            taps_node_name, weaker)
from microflu_experiments.msgdefs import full_definition

JS = "sensor_msgs/msg/JointState"
STRING = "std_msgs/msg/String"


def make_offer(reliable=True, latched=False, msgtype=JS, type_hash="RIHS01_js"):
    return Offer(msgtype, type_hash, reliable, latched,
                 {"reliability": "reliable" if reliable else "best_effort",
                  "durability": "transient_local" if latched else "volatile"})


@pytest.mark.parametrize("offers, want", [
    ([(True, False)], Request(True, False)),
    ([(True, True), (True, True)], Request(True, True)),
    ([(True, True), (False, False)], Request(False, False)),     # one best effort: all
    ([(False, True), (True, True)], Request(False, True)),
    ([(True, True), (True, False)], Request(True, False)),       # one volatile: volatile
])
def test_request_is_the_weakest_offer(offers, want):
    assert request_for_offers([make_offer(r, d) for r, d in offers]) == want


@pytest.mark.parametrize("current, wanted, expected", [
    (Request(True, True), Request(True, True), False),
    (Request(True, False), Request(False, False), True),
    (Request(False, True), Request(False, False), True),
    (Request(False, False), Request(True, True), False),   # a stronger offer: keep
])
def test_weaker_means_a_guarantee_is_dropped(current, wanted, expected):
    assert weaker(current, wanted) is expected


def _endpoint(reliability, durability):
    inf = SimpleNamespace(nanoseconds=2**63 - 1)
    q = SimpleNamespace(history=HistoryPolicy.KEEP_LAST, depth=7, reliability=reliability,
                        durability=durability, deadline=inf, lifespan=inf,
                        liveliness=LivelinessPolicy.AUTOMATIC,
                        liveliness_lease_duration=inf, avoid_ros_namespace_conventions=False)
    return SimpleNamespace(topic_type=JS, topic_type_hash="RIHS01_abc", qos_profile=q)


@pytest.mark.parametrize("reliability, durability", [
    (ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL),
    (ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE)])
def test_offer_reads_rclpys_policies(reliability, durability):
    o = offer(_endpoint(reliability, durability))
    assert o.reliable is (reliability == ReliabilityPolicy.RELIABLE)
    assert o.latched is (durability == DurabilityPolicy.TRANSIENT_LOCAL)
    assert (o.type, o.type_hash) == (JS, "RIHS01_abc")
    assert o.profile == qos_profile_dict(history=1, depth=7, reliability=int(reliability),
                                         durability=int(durability))


def test_a_new_topic_is_registered_with_every_offer_and_subscribed():
    d = Discovery(["/flow_rates", "/chat"], ["/flow_rates"])
    assert d.plan("/flow_rates", []) is None                  # no publisher yet
    offers = [make_offer(False), make_offer(True, type_hash="RIHS01_other")]
    plan = d.plan("/flow_rates", offers)
    assert isinstance(plan, Subscribe) and plan.warning == ""
    assert plan.info.name == "/flow_rates" and plan.info.type == JS
    assert plan.info.definition == full_definition(JS)
    assert plan.info.offered_qos_profiles == [o.profile for o in offers]
    assert plan.info.type_description_hash == "RIHS01_js"     # the first publisher's
    assert plan.subscribed.request == Request(False, False)
    assert plan.subscribed.stamped                             # JointState: header first
    assert plan.subscribed.msg_cls.__name__ == "JointState"
    assert d.waiting == ["/flow_rates", "/chat"]                # until the node subscribed
    d.done("/flow_rates", plan.subscribed)
    assert d.waiting == ["/chat"]
    chat = d.plan("/chat", [make_offer(msgtype=STRING)])
    assert not chat.subscribed.stamped                          # String: no stamp


def test_a_weaker_newcomer_makes_it_resubscribe_a_stronger_one_does_not():
    d = Discovery(["/pressure_commands"])
    first = d.plan("/pressure_commands", [make_offer(True)])
    d.done("/pressure_commands", first.subscribed)
    assert d.plan("/pressure_commands", [make_offer(True), make_offer(True, True)]) is None
    plan = d.plan("/pressure_commands", [make_offer(True), make_offer(False)])
    assert plan == Resubscribe("/pressure_commands", Request(False, False))


def test_publishers_of_several_types_record_the_first_type_with_a_warning():
    d = Discovery(["/mixed"])
    plan = d.plan("/mixed", [make_offer(msgtype=STRING), make_offer(False),
                             make_offer(msgtype=STRING, latched=True)])
    assert plan.warning == (f"/mixed has publishers of several types [{STRING!r}, {JS!r}]; "
                            f"recording {STRING}")
    assert plan.info.type == STRING
    assert len(plan.info.offered_qos_profiles) == 2           # the String publishers only
    assert plan.subscribed.request == Request(True, False)


def test_an_unknown_type_is_reported_once_and_not_retried():
    d = Discovery(["/odd", "/flow_rates"])
    plan = d.plan("/odd", [make_offer(msgtype="no_such_pkg/msg/Thing")])
    assert isinstance(plan, Unrecordable)
    assert "message type 'no_such_pkg/msg/Thing' is not importable" in plan.reason
    assert d.unrecordable == {"/odd": plan.reason}
    assert d.candidates() == ["/flow_rates"] and d.waiting == ["/flow_rates"]


def test_the_taps_node_is_hidden():
    assert taps_node_name("recorder") == "_recorder_taps"
