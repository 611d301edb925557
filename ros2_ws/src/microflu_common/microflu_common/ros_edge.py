"""
The rclpy edge every microflu node imports: QoS profiles, JointState <->
array conversion, diagnostics, parameter descriptors and the Jazzy ``main()``.

This is the one node-layer module of :mod:`microflu_common` (it imports
rclpy); cores never import it.  The topic names live in
:mod:`microflu_common.topics` and the units in :mod:`microflu_common.units`;
both are re-exported here so that a node needs one import.
"""

from __future__ import annotations

import difflib
import math
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np
import rclpy
import rclpy.exceptions
from builtin_interfaces.msg import Time
from rclpy.duration import Duration
from rclpy.event_handler import SubscriptionEventCallbacks, UnsupportedEventTypeError
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import (QoSDurabilityPolicy, QoSHistoryPolicy, QoSLivelinessPolicy, QoSProfile,
                       QoSReliabilityPolicy, qos_profile_sensor_data)
from sensor_msgs.msg import JointState
from std_msgs.msg import Empty, Float64MultiArray, MultiArrayDimension, MultiArrayLayout

from . import diagnostics as diag
from . import liveliness
from . import regulator_model
from .param_file import Spec, plan_load, read_params_file
from .params import Param, ParamTable
from .topics import (CLOCK, DIAGNOSTICS, FLOW_ESTIMATE, FLOW_RATES,  # noqa: F401 (re-export)
                     FLOW_SETPOINTS, PLANT_STATE, PRESSURE_COMMANDS, REFERENCE_ACK,
                     SETPOINT_PREVIEW, STATE_ESTIMATE)
from .units import M3_S_PER_UL_S, UL_S_PER_M3_S  # noqa: F401 (re-export)

#: measurement streams, both ends: the sensor-data profile (best effort,
#: volatile), with a history of 50 instead of 5 so that a consumer that is
#: descheduled for a moment (a 10x replay delivers 100 samples/s) takes the
#: burst from its queue instead of dropping it
SENSOR_QOS = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=50,
                        reliability=qos_profile_sensor_data.reliability,
                        durability=qos_profile_sensor_data.durability)
#: commands and anything that must not be dropped
COMMAND_QOS = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=10,
                         reliability=QoSReliabilityPolicy.RELIABLE,
                         durability=QoSDurabilityPolicy.VOLATILE)

#: /clock from the simulated plant: reliable and latched (transient local, the
#: last value), so a late-joining observer still sees where time stopped; the
#: best-effort /clock subscription of rclpy's TimeSource matches it too
CLOCK_QOS = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=1,
                       reliability=QoSReliabilityPolicy.RELIABLE,
                       durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
#: latched state (``regulator_model``): reliable, transient local, the last one
LATCHED_QOS = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=1,
                         reliability=QoSReliabilityPolicy.RELIABLE,
                         durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)

#: every node's liveliness beacon (``~/_alive``) and its watchers: DDS asserts
#: it (AUTOMATIC) while the process lives; see :mod:`microflu_common.liveliness`
ALIVE_QOS = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=1,
                       reliability=QoSReliabilityPolicy.RELIABLE,
                       durability=QoSDurabilityPolicy.VOLATILE,
                       liveliness=QoSLivelinessPolicy.AUTOMATIC,
                       liveliness_lease_duration=Duration(seconds=liveliness.ALIVE_LEASE_S))

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE


# ----------------------------------------------------------------- time
def stamp_to_seconds(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def stamp_to_ns(stamp: Time) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def ns_to_stamp(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


# ----------------------------------------------------------------- messages
def joint_state(stamp: Time, names: Sequence[str], *, position: Iterable[float] = (),
                velocity: Iterable[float] = (), effort: Iterable[float] = ()) -> JointState:
    """Build a JointState; empty fields stay empty."""
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(names)
    msg.position = [float(v) for v in position]
    msg.velocity = [float(v) for v in velocity]
    msg.effort = [float(v) for v in effort]
    return msg


def joint_state_field(msg: JointState, field: str, expected_names: Sequence[str]) -> np.ndarray:
    """
    Read ``field`` of ``msg`` as an array ordered like ``expected_names``.

    A message whose ``name`` is empty is taken in ``expected_names`` order;
    otherwise the names must be exactly the expected set (any order).

    Raises
    ------
    ValueError
        Wrong length, unknown or missing names, or non-finite values; the
        message says what was received and what is expected.

    """
    values = list(getattr(msg, field))
    n = len(expected_names)
    if len(values) != n:
        raise ValueError(f"'{field}' has {len(values)} values, expected {n} "
                         f"(one per line: {list(expected_names)})")
    if msg.name:
        if len(msg.name) != n or set(msg.name) != set(expected_names):
            raise ValueError(f"names {list(msg.name)} do not match the bench lines "
                             f"{list(expected_names)}")
        order = {name: k for k, name in enumerate(msg.name)}
        values = [values[order[name]] for name in expected_names]
    arr = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"'{field}' has non-finite values {arr.tolist()}")
    return arr


def multiarray(dims: Sequence[tuple[str, int, int]], data: Sequence[float]) -> Float64MultiArray:
    """A Float64MultiArray of ``dims`` (label, size, stride) and ``data``."""
    layout = MultiArrayLayout(dim=[MultiArrayDimension(label=label, size=int(size),
                                                       stride=int(stride))
                                   for label, size, stride in dims])
    return Float64MultiArray(layout=layout, data=[float(v) for v in data])


def multiarray_parts(msg: Float64MultiArray) -> tuple[list[tuple[str, int, int]], list[float]]:
    """``(dims, data)`` of a Float64MultiArray, the inverse of :func:`multiarray`."""
    return ([(d.label, int(d.size), int(d.stride)) for d in msg.layout.dim],
            list(msg.data)[msg.layout.data_offset:])


def regulator_model_msg(line_names: Sequence[str], models) -> Float64MultiArray:
    """``std_msgs/Float64MultiArray`` of :func:`microflu_common.regulator_model.encode`."""
    return multiarray(*regulator_model.encode(line_names, models))


def regulator_model_from_msg(msg: Float64MultiArray, line_names: Sequence[str]) -> list:
    """:func:`microflu_common.regulator_model.decode` of a received message (ValueError)."""
    return regulator_model.decode(*multiarray_parts(msg), line_names)


# ----------------------------------------------------------------- parameters
def describe(description: str, *, read_only: bool = False,
             float_range: tuple[float, float] | None = None,
             int_range: tuple[int, int] | None = None,
             additional_constraints: str = "") -> ParameterDescriptor:
    """A ParameterDescriptor; put the unit in ``description``."""
    d = ParameterDescriptor(description=description, read_only=read_only,
                            additional_constraints=additional_constraints)
    if float_range is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(float_range[0]),
                                                     to_value=float(float_range[1]), step=0.0)]
    if int_range is not None:
        d.integer_range = [IntegerRange(from_value=int(int_range[0]),
                                        to_value=int(int_range[1]), step=1)]
    return d


#: the ROS parameter type of each table type
ROS_TYPES = {"float": Parameter.Type.DOUBLE, "int": Parameter.Type.INTEGER,
             "bool": Parameter.Type.BOOL, "str": Parameter.Type.STRING,
             "floats": Parameter.Type.DOUBLE_ARRAY, "ints": Parameter.Type.INTEGER_ARRAY,
             "strs": Parameter.Type.STRING_ARRAY}


def describe_param(p: Param) -> ParameterDescriptor:
    """
    The descriptor of a table entry: description with the unit, range,
    read-only, and the table's type, statically (``ros2 param describe``
    shows it; a value of another type is converted by :func:`typed_parameter`
    or refused).
    """
    extra = []
    if p.per_line:
        extra.append("one value per bench line")
    if p.allow_inf:
        extra.append(".inf allowed")
    if p.choices:
        extra.append("one of " + ", ".join(p.choices))
    if p.type in ("float", "floats"):
        extra.append("integers accepted")
    rng = p.range
    d = describe(p.summary(), read_only=p.read_only,
                 float_range=rng if rng is not None and p.type in ("float", "floats")
                 and all(math.isfinite(x) for x in rng) else None,
                 int_range=rng if rng is not None and p.type in ("int", "ints") else None,
                 additional_constraints="; ".join(extra))
    d.type = ROS_TYPES[p.type].value
    d.dynamic_typing = False
    return d


def typed_parameter(p: Param, param: Parameter) -> Parameter:
    """
    ``param`` with its value converted to the table's type
    (:meth:`Param.coerce`: an integer for a double, ``[]`` of any type, a
    number that ``ros2 param load`` turned into a string), or ``param`` as it
    is when no conversion applies: its descriptor or the table refuses it.
    """
    want = ROS_TYPES[p.type]
    if param.type_ == want:
        return param
    value = p.coerce(param.value)
    return Parameter(param.name, want, value) if want.check(value) else param


def declare_table(node: Node, table: ParamTable, *, bench=None,
                  n_lines: int | None = None) -> dict:
    """
    Declare every parameter of ``table`` on ``node`` and return the checked
    values (overrides from the command line or a params file included).

    Every parameter is statically typed; integers for doubles, empty lists
    and numbers written as strings are converted at start-up and in every
    later set (a pre-set callback), then checked against the range.

    Raises
    ------
    ValueError
        A value refused by its descriptor or by :meth:`Param.check`; the
        message names the key and the expected value.

    """
    defaults = table.defaults(bench, n_lines)
    for p in table:
        try:
            _declare(node, p, defaults[p.name])
        except rclpy.exceptions.ParameterException as exc:
            raise ValueError(f"parameter '{p.name}': {exc}") from None
    _convert_on_set(node, table)
    check_overrides(node)
    return table.check({p.name: node.get_parameter(p.name).value for p in table},
                       n_lines if n_lines is not None else
                       (bench.n_lines if bench is not None else None))


def _convert_on_set(node: Node, table: ParamTable) -> None:
    """
    Register (once per node) the pre-set callback that converts what
    clients send to the declared types, for every table declared on it.
    """
    tables = getattr(node, "_microflu_tables", None)
    if tables is None:
        tables = node._microflu_tables = []

        def convert(params: list[Parameter]) -> list[Parameter]:
            out = []
            for param in params:
                entry = next((t[param.name] for t in tables if param.name in t), None)
                out.append(param if entry is None else typed_parameter(entry, param))
            return out
        node.add_pre_set_parameters_callback(convert)
    tables.append(table)


#: parameters every rclpy node has, or that rclpy reads itself
_ROS_PARAMETERS = ("use_sim_time", "start_type_description_service")


def check_overrides(node: Node) -> None:
    """
    Refuse a parameter given to ``node`` (params file or ``-p``) that it
    does not declare: a misspelt key would otherwise be ignored and the node
    would run on its default.

    Raises
    ------
    ValueError
        Names the unknown key, the closest declared names and the file's
        purpose; the node has not started.

    """
    declared = set(node._parameters) | set(_ROS_PARAMETERS)
    unknown = sorted(k for k in node._parameter_overrides
                     if k not in declared and not k.startswith("qos_overrides."))
    if not unknown:
        return
    hints = []
    for key in unknown:
        close = difflib.get_close_matches(key, sorted(declared), n=2, cutoff=0.6)
        hints.append(f"'{key}'" + (f" (did you mean {' or '.join(map(repr, close))}?)"
                                   if close else ""))
    raise ValueError(f"{node.get_fully_qualified_name()} has no parameter "
                     f"{', '.join(hints)}; it declares {sorted(node._parameters)}")


def _declare(node: Node, p: Param, default) -> None:
    """
    Declare one entry, statically typed, on its override (converted) or
    its default.  An empty list has no type of its own in rclpy (it would be
    taken for a byte array, and the ROS params parser reads ``[]`` as unset):
    it is declared by type, then given its typed empty value, and made
    read-only afterwards if it is.
    """
    descriptor = describe_param(p)
    override = node._parameter_overrides.get(p.name)
    value = p.coerce(override.value if override is not None else default)
    want = ROS_TYPES[p.type]
    if not want.check(value):
        p.check(value)          # raises the clear message
        raise ValueError(f"parameter '{p.name}' must be {want.name.lower()}, got {value!r}")
    if value != [] or not p.is_list:
        node.declare_parameter(p.name, value, descriptor, ignore_override=True)
        return
    writable = describe_param(p)
    writable.read_only = False
    node.declare_parameter(p.name, want, writable, ignore_override=True)
    node.set_parameters([Parameter(p.name, want, [])])
    if p.read_only:
        node.set_descriptor(p.name, descriptor)


def table_values(node: Node, table: ParamTable, changes=(), n_lines: int | None = None) -> dict:
    """
    The checked values of ``table`` on ``node`` with the proposed
    ``changes`` (rclpy Parameters) applied: what an on-set callback validates.

    Raises
    ------
    ValueError
        A bad value; the message names the key and the expected value.

    """
    values = {p.name: node.get_parameter(p.name).value for p in table}
    values.update({c.name: c.value for c in changes if c.name in table})
    return table.check(values, n_lines)


def parameter_validator(node: Node, table: ParamTable, n_lines: int | None = None,
                        check: Callable[[dict, list], Any] | None = None):
    """
    An on-set-parameters callback for ``table``: every proposed value is
    checked by the table, then ``check(values, changes)`` (the node's
    cross-parameter rules; raises ValueError) sees the whole proposed set.
    A refusal carries the reason and nothing changes.  Changes that touch no
    table entry (``use_sim_time``) are accepted as they are.
    """
    def validate(changes) -> SetParametersResult:
        if not any(c.name in table for c in changes):
            return SetParametersResult(successful=True)
        try:
            values = table_values(node, table, changes, n_lines)
            if check is not None:
                check(values, changes)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)
    return validate


def load_params_file(node: Node, target: str, path: str, timeout_s: float = 10.0) -> int:
    """
    Set the parameters ``path`` gives node ``target``, all or nothing:
    every value is checked against ``target``'s descriptors first
    (:func:`microflu_common.param_file.plan_load`), then all are sent in one
    ``set_parameters_atomically`` call.  Returns how many were set.

    Raises
    ------
    ValueError
        An unreadable file, no such node, or refused values (every problem
        listed); nothing has changed on ``target``.

    """
    values = read_params_file(path, target)
    client = AsyncParameterClient(node, target)
    if not client.wait_for_services(timeout_sec=timeout_s):
        raise ValueError(f"no parameter services for {target} within {timeout_s:g} s "
                         f"(is the node running, in this namespace and ROS domain?)")

    def call(future):
        rclpy.spin_until_future_complete(node, future, timeout_sec=timeout_s)
        if not future.done() or future.result() is None:
            raise ValueError(f"{target} did not answer within {timeout_s:g} s")
        return future.result()
    names = list(call(client.list_parameters()).result.names)
    specs = {}
    for d in call(client.describe_parameters(names)).descriptors:
        fr, ir = d.floating_point_range, d.integer_range
        specs[d.name] = Spec(d.type, d.read_only,
                             (fr[0].from_value, fr[0].to_value) if fr else None,
                             (ir[0].from_value, ir[0].to_value) if ir else None)
    plan, problems = plan_load(values, specs)
    if problems:
        raise ValueError(f"{path}: nothing set on {target}: " + "; ".join(problems))
    msgs = [ParameterMsg(name=name, value=Parameter(name, Parameter.Type(kind), value)
                         .get_parameter_value()) for name, kind, value in plan]
    result = call(client.set_parameters_atomically(msgs)).result
    if not result.successful:
        raise ValueError(f"{path}: {target} refused the set, nothing changed: {result.reason}")
    return len(msgs)


def default_config_file(package: str, filename: str) -> str:
    """``share/<package>/config/<filename>``, or '' if the package is not installed."""
    try:
        from ament_index_python.packages import get_package_share_directory
        return str(Path(get_package_share_directory(package)) / "config" / filename)
    except Exception:  # noqa: BLE001 - not installed: the caller asks for a path
        return ""


def declare_bench_file(node: Node) -> str:
    """Declare the read-only ``bench_file`` parameter and return its value."""
    default = default_config_file("microflu_plant", "bench.yaml")
    value = node.declare_parameter(
        "bench_file", default,
        describe("Path of the bench YAML (SI units, gauge pressures) that lists the "
                 "lines; structural", read_only=True)).value
    if not value:
        raise ValueError("parameter 'bench_file' is empty and microflu_plant's "
                         "share/config/bench.yaml is not installed: pass "
                         "-p bench_file:=/path/to/bench.yaml")
    return os.path.expanduser(value)


# ----------------------------------------------------------------- diagnostics
class Diagnostics:
    """
    diagnostic_updater for a microflu node: the node's own status and its
    topic checks on ``/diagnostics``.

    Parameters
    ----------
    node : Node
    producer : callable
        ``() -> (level, message, key-values)``: the node's own status.
    task : str
        What the node does (``"flow controller"``); the status is named
        ``"<node name>: <task>"`` as diagnostic_updater names it.
    hardware_id : str
        The device's id (serial numbers, the bench file); ``"none"`` for a
        node that drives no device, as diagnostic_updater asks.
    now_ns : callable, optional
        The time of the statuses and of the topic checks, in ns (default: the
        node's clock; the plant in sim mode passes its simulation time).
    topics : dict, optional
        ``{topic: rate}`` of topics the node publishes or subscribes to, with
        ``rate`` the expected Hz (``(min_hz, max_hz)``, ``max_hz`` may be
        None): each gets diagnostic_updater's frequency and time-stamp checks
        (:class:`microflu_common.diagnostics.TopicStatus`).  The node's
        publishers and subscriptions on those topics (created before) count
        every message: the subscription's callback and the publisher's
        ``publish`` are wrapped, so the node code does not change.

    peers : bool
        Also watch the other nodes of this namespace by their liveliness
        beacons (:class:`PeerLiveliness`): a lost one raises the status to WARN
        naming it, published at once.  Every node has a beacon either way.

    ``update()`` (from the node's own ~1 Hz timer) publishes one
    DiagnosticArray: the node's status, then one ``"<topic> topic status"``
    per checked topic.

    """

    def __init__(self, node: Node, producer: Callable[[], tuple[int, str, dict]],
                 task: str, hardware_id: str = "none", *,
                 now_ns: Callable[[], int] | None = None, topics: dict | None = None,
                 peers: bool = False):
        self._node = node
        self._producer = producer
        self.name = diag.status_name(node.get_name(), task)
        self.hardware_id = hardware_id or "none"
        self._now_ns = now_ns or (lambda: node.get_clock().now().nanoseconds)
        self._pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS, 10)
        self._beacon = node.create_publisher(Empty, liveliness.ALIVE_TOPIC, ALIVE_QOS)
        self.peers = PeerLiveliness(node, self.update) if peers else None
        self.topics: dict[str, diag.TopicStatus] = {}
        self.last_level: int | None = None
        self._lock = threading.Lock()
        for topic, rate in (topics or {}).items():
            lo, hi = rate if isinstance(rate, tuple) else (rate, rate)
            self.watch(topic, lo, hi)

    def watch(self, topic: str, min_hz: float, max_hz: float | None = None, **kwargs) -> int:
        """
        Check ``topic`` (see ``topics``); returns how many of the node's
        publishers and subscriptions were found on it.

        Raises
        ------
        ValueError
            The node neither publishes nor subscribes to ``topic``.

        """
        name = self._node.resolve_topic_name(topic)
        found = 0
        for sub in self._node.subscriptions:
            if sub.topic_name == name:
                sub.callback = self._counting(name, sub.callback, sub._callback_type)
                found += 1
        for pub in self._node.publishers:
            if pub.topic_name == name:
                pub.publish = self._counting(name, pub.publish)
                found += 1
        if not found:
            raise ValueError(f"{self._node.get_name()} has no publisher or subscription on "
                             f"'{name}' to check")
        self.topic(name, min_hz, max_hz, **kwargs)
        return found

    def _counting(self, topic: str, fn, callback_type=None):
        if callback_type is not None and callback_type.name == "WithMessageInfo":
            def with_info(msg, info):
                self.tick(topic, msg)
                return fn(msg, info)
            return with_info

        def counted(msg):
            self.tick(topic, msg)
            return fn(msg)
        return counted

    def now_s(self) -> float:
        return self._now_ns() * 1e-9

    def topic(self, topic: str, min_hz: float, max_hz: float | None = None, *,
              stamped: bool = True, **kwargs) -> diag.TopicStatus:
        """
        Check the rate (and, if ``stamped``, the header stamps) of a topic
        the node publishes or consumes: call :meth:`tick` for each message.
        ``kwargs`` go to :class:`microflu_common.diagnostics.TopicStatus`.
        """
        self.topics[topic] = diag.TopicStatus(topic, min_hz, max_hz, stamped=stamped,
                                              now_s=self.now_s(), **kwargs)
        return self.topics[topic]

    def tick(self, topic: str, msg=None) -> None:
        """One message on ``topic`` (its ``header.stamp`` is checked)."""
        stamp = getattr(getattr(msg, "header", None), "stamp", None)
        with self._lock:        # publishers may run in a thread of their own (the plant's)
            self.topics[topic].tick(self.now_s(),
                                    stamp_to_seconds(stamp) if stamp is not None else None)

    def update(self) -> DiagnosticStatus:
        level, message, values = self._producer()
        if self.peers is not None:
            level, message, values = self.peers.merge(level, message, values)
        status = self._status(self.name, level, message, values)
        now_s = self.now_s()
        with self._lock:
            checks = [(t.task, t.run(now_s)) for t in self.topics.values()]
        statuses = [status] + [
            self._status(diag.status_name(self._node.get_name(), task), s.level, s.message,
                         s.values) for task, s in checks]
        arr = DiagnosticArray(status=statuses)
        arr.header.stamp = ns_to_stamp(self._now_ns())
        self._pub.publish(arr)
        self.last_level = int.from_bytes(level, "little") if isinstance(level, bytes) else level
        return status

    def _status(self, name, level, message, values) -> DiagnosticStatus:
        return DiagnosticStatus(level=level if isinstance(level, bytes) else bytes([level]),
                                name=name, message=message, hardware_id=self.hardware_id,
                                values=[KeyValue(key=str(k), value=_kv(v))
                                        for k, v in values.items()])


class PeerLiveliness:
    """
    The liveliness of the other nodes of ``node``'s namespace, from their
    beacons (:mod:`microflu_common.liveliness`): the beacons are looked for
    at most once a second (from :meth:`merge`, i.e. the diagnostics tick),
    each subscribed with :data:`ALIVE_QOS` and a ``liveliness_changed``
    callback; a change of the problems calls ``on_news`` (publish now).
    Under an RMW without liveliness events it logs that once and watches
    nothing.
    """

    def __init__(self, node: Node, on_news: Callable[[], Any]):
        self._node, self._on_news = node, on_news
        self.watch = liveliness.PeerWatch()
        self._own = node.resolve_topic_name(liveliness.ALIVE_TOPIC)
        self._subs: dict[str, Any] = {}
        self._scan_s: float | None = None
        self.enabled = True

    def scan(self) -> None:
        """Subscribe to the beacons that appeared (once a second at most)."""
        now = time.monotonic()
        if not self.enabled or (self._scan_s is not None and now - self._scan_s < 1.0):
            return
        self._scan_s, ns = now, self._node.get_namespace()
        for topic, _types in self._node.get_topic_names_and_types():
            peer = liveliness.peer_of(topic, ns)
            if peer is None or topic == self._own or topic in self._subs:
                continue
            events = SubscriptionEventCallbacks(
                liveliness=lambda info, peer=peer: self._changed(peer, info))
            try:
                self._subs[topic] = self._node.create_subscription(
                    Empty, topic, lambda _msg: None, ALIVE_QOS, event_callbacks=events)
            except UnsupportedEventTypeError as exc:
                self.enabled = False
                self._node.get_logger().warning(f"peers not watched: this RMW has no "
                                                f"liveliness events ({exc})")
                return

    def _changed(self, peer: str, info) -> None:
        if self.watch.changed(peer, info.alive_count, info.not_alive_count_change):
            self._on_news()

    def merge(self, level, message: str, values: dict):
        """The node's ``(level, message, values)`` with the lost peers added."""
        self.scan()
        problems = self.watch.problems()
        if problems:         # an OK message ("running") gives way to the problems
            level = level if isinstance(level, bytes) else bytes([level])
            keep = [message] if message and level != OK else []
            level, message = max(level, WARN), "; ".join(keep + problems)
        return level, message, {**values, **self.watch.values()}


def startup_status(waited_s: float, what: str, grace_s: float = diag.STARTUP_GRACE_S
                   ) -> tuple[bytes, str]:
    """:func:`microflu_common.diagnostics.startup_status` with a message level."""
    level, message = diag.startup_status(waited_s, what, grace_s)
    return bytes([level]), message


def _kv(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}" if math.isfinite(v) else str(v)
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_kv(float(x)) if isinstance(x, (float, np.floating)) else str(x)
                               for x in v) + "]"
    return str(v)


# ----------------------------------------------------------------- main
def run_node(factory: Callable[[], Node], args=None) -> int:
    """
    The Jazzy ``main()``: init, build, spin, clean up whatever happens.

    A ``ValueError`` or a refused parameter while building the node (a bad
    bench file, a bad or unknown parameter, an unreadable ``--params-file``)
    is printed as one clear line and the process exits with status 2 before
    anything is published.
    """
    try:
        rclpy.init(args=args)
    except RuntimeError as exc:     # rclpy's RCLError: an unreadable --params-file ...
        print(f"[microflu] cannot start: {str(exc).splitlines()[0]}", flush=True)
        return 2
    node = None
    code = 0
    try:
        node = factory()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # a signal shut the context down while the executor was building its
        # wait set ("context is not valid"): that is a shutdown, not a failure
        if rclpy.ok():
            raise
    except (ValueError, rclpy.exceptions.ParameterException) as exc:
        if node is not None:
            raise
        print(f"[microflu] cannot start: {str(exc).splitlines()[0]}", flush=True)
        code = 2
    finally:
        # a second Ctrl-C (rclpy chains SIGINT to Python's KeyboardInterrupt)
        # must not cut the clean-up short: a bag being finished, hardware
        # going to its safe state
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if node is not None:
            shutdown_hook = getattr(node, "on_shutdown", None)
            if shutdown_hook is not None:
                shutdown_hook()
            node.destroy_node()
        rclpy.try_shutdown()
    return code
