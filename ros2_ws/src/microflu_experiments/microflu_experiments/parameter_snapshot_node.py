"""
The parameters of every node the recorder discovers, as ``/parameter_events``.

``/parameter_events`` is volatile: a node declares its parameters when it
starts, usually before the recorder's subscription has matched, so the
declarations (the controller's limits) never reach the bag.  Instead the
recorder asks each node it discovers for its parameters (``list_parameters``
then ``get_parameters``, the services ``ros2 param dump`` uses) and writes
them as one synthetic ``ParameterEvent`` (``new_parameters``, stamped with the
recorder's clock, i.e. the simulated time under ``use_sim_time``) -- whether
the runner started the recorder first or a lab engineer started it by hand
into a running graph.  Later changes arrive as real events.

The service clients live on a helper node with an executor of its own, spun
only while an answer is outstanding: the recorder's executor (and so the
control loop) never waits on them.
"""

from __future__ import annotations

import time
from functools import lru_cache
from typing import Callable

import numpy as np
import rclpy
from rcl_interfaces.msg import Parameter, ParameterEvent
from rclpy.client import Client
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter_client import AsyncParameterClient

#: wall seconds a discovered node's parameter services may take to answer
SNAPSHOT_TIMEOUT_S = 30.0


@lru_cache(maxsize=1)
def _store():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def event_cdr(event: ParameterEvent) -> bytes:
    """
    ``event`` serialized as CDR of exactly its size (rclpy's
    ``serialize_message`` leaves 8 trailing bytes that strict readers such as
    rosbags refuse), through the rosbags type store.
    """
    types = _store().types
    ptype = "rcl_interfaces/msg/ParameterEvent"

    def value(v):
        return types["rcl_interfaces/msg/ParameterValue"](
            type=v.type, bool_value=bool(v.bool_value), integer_value=int(v.integer_value),
            double_value=float(v.double_value), string_value=v.string_value,
            byte_array_value=np.frombuffer(b"".join(v.byte_array_value), dtype=np.uint8),
            bool_array_value=np.array(v.bool_array_value, dtype=bool),
            integer_array_value=np.array(v.integer_array_value, dtype=np.int64),
            double_array_value=np.array(v.double_array_value, dtype=np.float64),
            string_array_value=list(v.string_array_value))

    msg = types[ptype](
        stamp=types["builtin_interfaces/msg/Time"](sec=event.stamp.sec,
                                                   nanosec=event.stamp.nanosec),
        node=event.node, changed_parameters=[], deleted_parameters=[],
        new_parameters=[types["rcl_interfaces/msg/Parameter"](name=p.name, value=value(p.value))
                        for p in event.new_parameters])
    return bytes(_store().serialize_cdr(msg, ptype))


class _Pending:
    def __init__(self, client: AsyncParameterClient):
        self.client = client
        self.started = time.monotonic()
        self.listing = None
        self.getting = None
        self.names: list[str] = []


class ParameterSnapshots:
    """
    Fetch the parameters of newly discovered nodes (see the module).

    Parameters
    ----------
    parent : rclpy.node.Node
        The recorder (its context, namespace and name).
    stamp : callable
        The stamp of an event (a ``builtin_interfaces/Time``): the recorder's clock.

    """

    def __init__(self, parent, stamp: Callable):
        self._parent_name = parent.get_fully_qualified_name()
        self.node = rclpy.create_node(f"_{parent.get_name()}_params",
                                      namespace=parent.get_namespace(),
                                      context=parent.context, start_parameter_services=False,
                                      enable_rosout=False)
        self.executor = SingleThreadedExecutor(context=parent.context)
        self.executor.add_node(self.node)
        self._stamp = stamp
        self.seen: set[str] = set()
        self.pending: dict[str, _Pending] = {}
        self.ready: list[ParameterEvent] = []
        self.failed: list[str] = []

    def discover(self, names_and_namespaces) -> None:
        """
        Start fetching the parameters of every node not seen before (hidden
        nodes, whose names start with '_', and the recorder aside).
        """
        for name, ns in names_and_namespaces:
            fqn = (ns.rstrip("/") + "/" + name) if ns else "/" + name
            if name.startswith("_") or fqn == self._parent_name or fqn in self.seen:
                continue
            self.seen.add(fqn)
            self.pending[fqn] = _Pending(AsyncParameterClient(self.node, fqn))

    def poll(self) -> None:
        """Handle the answers that came in; move finished snapshots to :attr:`ready`."""
        if not self.pending:
            return
        for _ in range(4 * len(self.pending)):        # the answers that are in
            self.executor.spin_once(timeout_sec=0.0)
        for fqn, p in list(self.pending.items()):
            event = self._advance(fqn, p)
            if event is not None or time.monotonic() - p.started > SNAPSHOT_TIMEOUT_S:
                del self.pending[fqn]
                for client in [v for v in vars(p.client).values() if isinstance(v, Client)]:
                    self.node.destroy_client(client)
                if event is None:
                    self.failed.append(fqn)
                else:
                    self.ready.append(event)

    def _advance(self, fqn: str, p: _Pending):
        if p.listing is None:
            if p.client.services_are_ready():
                p.listing = p.client.list_parameters([], 0)
            return None
        if p.getting is None:
            if not p.listing.done():
                return None
            p.names = list(p.listing.result().result.names)
            p.getting = p.client.get_parameters(p.names)
            return None
        if not p.getting.done():
            return None
        values = p.getting.result().values
        return ParameterEvent(stamp=self._stamp(), node=fqn, new_parameters=[
            Parameter(name=n, value=v) for n, v in zip(p.names, values)])

    def take(self) -> list[ParameterEvent]:
        """The finished snapshots (each once)."""
        out, self.ready = self.ready, []
        return out

    def destroy(self) -> None:
        self.executor.shutdown(timeout_sec=0.0)
        self.node.destroy_node()
