"""The rclpy edge every microflu node imports: QoS profiles, JointState <->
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
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np
import rclpy
import rclpy.exceptions
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import (QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile,
                       QoSReliabilityPolicy, qos_profile_sensor_data)
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout

from . import regulator_model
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
    """Read ``field`` of ``msg`` as an array ordered like ``expected_names``.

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


def describe_param(p: Param) -> ParameterDescriptor:
    """The descriptor of a table entry: description with the unit, range,
    read-only; numbers are dynamically typed (``ros2 param set /mpc
    pressure_max_pa 9500`` is accepted) and checked by :meth:`Param.check`."""
    extra = []
    if p.per_line:
        extra.append("one value per bench line")
    if p.allow_inf:
        extra.append(".inf allowed")
    if p.choices:
        extra.append("one of " + ", ".join(p.choices))
    rng = p.range
    d = describe(p.summary(), read_only=p.read_only,
                 float_range=rng if rng is not None and p.type in ("float", "floats")
                 and all(math.isfinite(x) for x in rng) else None,
                 int_range=rng if rng is not None and p.type in ("int", "ints") else None,
                 additional_constraints="; ".join(extra))
    d.dynamic_typing = p.type in ("float", "floats")
    return d


def declare_table(node: Node, table: ParamTable, *, bench=None,
                  n_lines: int | None = None) -> dict:
    """Declare every parameter of ``table`` on ``node`` and return the checked
    values (overrides from the command line or a params file included).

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
    check_overrides(node)
    return table.check({p.name: node.get_parameter(p.name).value for p in table},
                       n_lines if n_lines is not None else
                       (bench.n_lines if bench is not None else None))


#: parameters every rclpy node has, or that rclpy reads itself
_ROS_PARAMETERS = ("use_sim_time", "start_type_description_service")


def check_overrides(node: Node) -> None:
    """Refuse a parameter given to ``node`` (params file or ``-p``) that it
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
    """Declare one entry.  An empty list has no type of its own (rclpy takes
    it for a byte array and would refuse ``-p topics:=[a, b]``, and ``ros2
    param set ... "[]"`` sends a bool array): it is dynamically typed, and
    :meth:`Param.check` enforces the table's type."""
    descriptor = describe_param(p)
    if p.is_list and default == []:
        descriptor.dynamic_typing = True
    node.declare_parameter(p.name, default, descriptor)


def table_values(node: Node, table: ParamTable, changes=(), n_lines: int | None = None) -> dict:
    """The checked values of ``table`` on ``node`` with the proposed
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
    """An on-set-parameters callback for ``table``: every proposed value is
    checked by the table, then ``check(values, changes)`` (the node's
    cross-parameter rules; raises ValueError) sees the whole proposed set.
    A refusal carries the reason and nothing changes.  Changes that touch no
    table entry (``use_sim_time``) are accepted as they are."""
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
    """A minimal diagnostic_updater: one status per node on ``/diagnostics``.

    ``update()`` (called by the node from its own ~1 Hz timer) publishes the
    level, message and key-values returned by ``producer``.
    """

    def __init__(self, node: Node, producer: Callable[[], tuple[int, str, dict]],
                 hardware_id: str = ""):
        self._node = node
        self._producer = producer
        self._hardware_id = hardware_id
        self._pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS, 10)
        self.last_level: int | None = None

    def update(self) -> DiagnosticStatus:
        level, message, values = self._producer()
        status = DiagnosticStatus(level=level, name=self._node.get_fully_qualified_name(),
                                  message=message, hardware_id=self._hardware_id,
                                  values=[KeyValue(key=str(k), value=_kv(v))
                                          for k, v in values.items()])
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self._node.get_clock().now().to_msg()
        self._pub.publish(arr)
        self.last_level = int.from_bytes(level, "little") if isinstance(level, bytes) else level
        return status


def _kv(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}" if math.isfinite(v) else str(v)
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_kv(float(x)) if isinstance(x, (float, np.floating)) else str(x)
                               for x in v) + "]"
    return str(v)


# ----------------------------------------------------------------- main
def run_node(factory: Callable[[], Node], args=None) -> int:
    """The Jazzy ``main()``: init, build, spin, clean up whatever happens.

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
