"""
Who is alive: every node's liveliness beacon and the watch of the others.

A node that only subscribes (the recorder, a live view) publishes nothing the
loop would miss, so its death shows nowhere until DDS drops its participant
(the participant lease: 20 s by default, 5 s with the experiments' discovery
profile).  Every microflu node therefore holds a writer on its private
hidden topic :data:`ALIVE_TOPIC` (``~/_alive``, ``std_msgs/Empty``, nothing is
ever published on it) with DDS liveliness ``AUTOMATIC`` and a lease of
:data:`ALIVE_LEASE_S`: the middleware's own threads assert it for as long as
the process lives, whatever its Python executor is busy with.  A watcher
(``rc.Diagnostics(..., peers=True)``: the plant, the driver) subscribes to
the beacons of the nodes of its own namespace with the same QoS (same lease:
compatible, so no QoS-incompatibility warnings, and nothing changes on
``/diagnostics``) and DDS tells it, per beacon, how many writers are alive and
how many are matched but not alive (``liveliness_changed``):

* a writer whose lease ended (``kill -9``, a frozen process, a host cut off)
  moves from alive to not alive (the not-alive count grows): the peer is
  **lost**, WARN naming it, within the lease (0.5 s; measured 0.48-0.49 s
  after a SIGKILL);
* a writer deleted cleanly (SIGINT/SIGTERM, the end of a run) leaves the
  alive count without becoming not alive: the peer **left**, no WARN (the
  change counts tell, not the totals: a killed predecessor stays counted
  not alive until DDS drops its participant);
* any alive writer on the beacon (the restarted node) clears it.

Standard ROS 2 QoS and events only (``rmw_fastrtps``, ``rmw_cyclonedds``);
no discovery-profile change is needed.  This module is rclpy-free: the node
side is :class:`microflu_common.ros_edge.Diagnostics`.

Examples
--------
>>> w = PeerWatch()
>>> w.changed("/recorder", alive=1, not_alive_change=0)   # discovered: nothing to report
False
>>> w.changed("/recorder", alive=0, not_alive_change=1)   # its lease ended
True
>>> w.problems()                                     # doctest: +ELLIPSIS
['/recorder lost: its liveliness (lease 0.5 s) ended without a clean stop (killed, ...)']
>>> w.changed("/recorder", alive=1, not_alive_change=0)   # restarted
True
>>> w.problems(), w.values()["peers_lost"]
([], 1)
>>> w.changed("/recorder", alive=0, not_alive_change=0)   # stopped cleanly: no problem
False
>>> w.states["/recorder"]
'left'

"""

from __future__ import annotations

#: each node's beacon: private, hidden (``ros2 topic list`` does not show it)
ALIVE_TOPIC = "~/_alive"
ALIVE_SUFFIX = "/_alive"
#: the beacon's liveliness lease (s): writer and watcher must use the same
#: (a watcher asking for a shorter lease than offered is QoS-incompatible)
ALIVE_LEASE_S = 0.5
#: peer states
ALIVE, LOST, LEFT = "alive", "lost", "left"


def peer_of(topic: str, namespace: str) -> str | None:
    """
    The node whose beacon ``topic`` is, if that node is in ``namespace``
    (``/``, ``/bench_a``); else None.

    >>> peer_of("/recorder/_alive", "/"), peer_of("/bench_a/recorder/_alive", "/")
    ('/recorder', None)
    >>> peer_of("/bench_a/recorder/_alive", "/bench_a"), peer_of("/flow_rates", "/")
    ('/bench_a/recorder', None)
    """
    if not topic.endswith(ALIVE_SUFFIX):
        return None
    node = topic[:-len(ALIVE_SUFFIX)]
    if not node.strip("/"):
        return None
    node_ns = node.rsplit("/", 1)[0] or "/"
    return node if node_ns == (namespace.rstrip("/") or "/") else None


class PeerWatch:
    """
    The peers' states from their beacons' liveliness counts (module doc).

    Attributes
    ----------
    states : dict
        ``{node: "alive" | "lost" | "left"}``.
    losses : int
        Times a peer was lost.

    """

    def __init__(self, lease_s: float = ALIVE_LEASE_S):
        self.lease_s = float(lease_s)
        self.states: dict[str, str] = {}
        self.losses = 0

    def changed(self, peer: str, alive: int, not_alive_change: int) -> bool:
        """
        The beacon of ``peer`` now has ``alive`` writers alive, and
        ``not_alive_change`` more writers matched but not alive than at the
        last change; True when the problems changed (report at once).
        """
        before = self.states.get(peer)
        if alive > 0:
            state = ALIVE
        elif not_alive_change > 0 or before == LOST:
            state = LOST        # stays lost when DDS drops the dead writer later
        else:
            state = LEFT if before is not None else None
        if state is None:
            return False
        self.states[peer] = state
        if state == LOST and before != LOST:
            self.losses += 1
        return (state == LOST) != (before == LOST)

    def lost(self) -> list[str]:
        return sorted(p for p, s in self.states.items() if s == LOST)

    def problems(self) -> list[str]:
        """One line per lost peer."""
        return [f"{p} lost: its liveliness (lease {self.lease_s:g} s) ended without a clean "
                "stop (killed, frozen or cut off)" for p in self.lost()]

    def values(self) -> dict:
        alive = sorted(p for p, s in self.states.items() if s == ALIVE)
        return {"peers_alive": ", ".join(alive),
                "peers_lost": self.losses,
                "peers_lost_now": ", ".join(self.lost())}
