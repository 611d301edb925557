"""Which ROS domains are in use on this host, and a free one to take.

Every DDS participant binds UDP ports in its domain's block: RTPS (the
specification every ROS 2 middleware follows, section 9.6.1.1) gives domain
``d`` the ports ``7400 + 250 d`` to ``7400 + 250 d + 249`` (discovery and user
traffic, multicast and unicast).  A port of that block bound on this host
means a participant of domain ``d`` runs here.  Reading the kernel's socket
tables (``/proc/net/udp``, ``udp6``) is enough to see it: no DDS needed, and
nothing is sent.

Used to give an experiment or a test session a domain of its own, so that
two graphs started on one machine never drive each other's plant.  Two
processes choosing at the same instant can still pick the same domain
before either binds; the candidates are tried from a per-process offset,
which makes that unlikely, not impossible.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable, Sequence

#: RTPS port mapping: PB (port base) and DG (domain gain)
PORT_BASE = 7400
DOMAIN_GAIN = 250
#: highest domain id whose ports fit below 65536 with the default mapping
MAX_DOMAIN_ID = 232
UDP_TABLES = ("/proc/net/udp", "/proc/net/udp6")


def bound_udp_ports(tables: Iterable[str | Path] = UDP_TABLES) -> set[int]:
    """Local ports of the UDP sockets in the kernel tables (missing tables skipped)."""
    ports: set[int] = set()
    for table in tables:
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if len(fields) > 1 and ":" in fields[1]:
                ports.add(int(fields[1].rsplit(":", 1)[1], 16))
    return ports


def domains_in_use(ports: Iterable[int]) -> set[int]:
    """Domain ids that ``ports`` (bound UDP ports) belong to.

    >>> sorted(domains_in_use([7400, 7410, 7661, 22, 65535]))
    [0, 1]
    """
    top = PORT_BASE + DOMAIN_GAIN * (MAX_DOMAIN_ID + 1)
    return {(p - PORT_BASE) // DOMAIN_GAIN for p in ports if PORT_BASE <= p < top}


def free_domain_id(candidates: Sequence[int], offset: int,
                   in_use: set[int] | None = None) -> int:
    """The first of ``candidates`` (from index ``offset``, wrapping) not in use here.

    If every candidate is in use, the one at ``offset`` (a busy machine still
    gets a domain; the caller's own checks, e.g. two publishers in a bag, then
    say so).
    """
    if not candidates:
        raise ValueError("no candidate ROS domain ids given")
    busy = domains_in_use(bound_udp_ports()) if in_use is None else in_use
    n = len(candidates)
    for k in range(n):
        d = candidates[(offset + k) % n]
        if d not in busy:
            return d
    return candidates[offset % n]
