"""The peers' liveliness states (microflu_common.liveliness): lost, left, back."""

import doctest

from microflu_common import liveliness
from microflu_common.liveliness import ALIVE, LEFT, LOST, PeerWatch, peer_of


def test_module_examples():
    assert doctest.testmod(liveliness).failed == 0


def test_a_kill_is_a_loss_a_clean_stop_is_not_and_a_restart_clears_it():
    w = PeerWatch()
    assert not w.changed("/recorder", alive=1, not_alive_change=0)
    assert w.changed("/recorder", alive=0, not_alive_change=1)          # SIGKILL
    assert w.lost() == ["/recorder"] and w.losses == 1
    assert "/recorder lost" in w.problems()[0]
    # DDS drops the dead participant later (lease): still lost
    assert not w.changed("/recorder", alive=0, not_alive_change=-1)
    assert w.states["/recorder"] == LOST
    assert w.changed("/recorder", alive=1, not_alive_change=0)          # restarted
    assert w.problems() == [] and w.states["/recorder"] == ALIVE
    # the killed predecessor is still counted not alive when the new one stops cleanly
    assert not w.changed("/recorder", alive=0, not_alive_change=0)
    assert w.states["/recorder"] == LEFT and w.problems() == [] and w.losses == 1


def test_two_peers_lost_are_both_named_and_counted():
    w = PeerWatch()
    for peer in ("/recorder", "/live"):
        w.changed(peer, alive=1, not_alive_change=0)
        w.changed(peer, alive=0, not_alive_change=1)
    assert [p.split()[0] for p in w.problems()] == ["/live", "/recorder"]
    assert w.values() == {"peers_alive": "", "peers_lost": 2,
                          "peers_lost_now": "/live, /recorder"}


def test_an_event_before_the_peer_was_seen_alive_is_not_a_state():
    w = PeerWatch()
    assert not w.changed("/recorder", alive=0, not_alive_change=0)
    assert w.states == {}


def test_only_the_beacons_of_the_watchers_namespace_are_peers():
    assert peer_of("/recorder/_alive", "/") == "/recorder"
    assert peer_of("/bench_a/recorder/_alive", "/") is None
    assert peer_of("/bench_a/recorder/_alive", "/bench_a") == "/bench_a/recorder"
    assert peer_of("/bench_a/recorder/_alive", "/bench_a/") == "/bench_a/recorder"
    assert peer_of("/recorder/alive", "/") is None and peer_of("/_alive", "/") is None
