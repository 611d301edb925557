"""The bag of an in-process run (:mod:`microflu_experiments.inprocess`): the
same layout as the recorder's bag of the node graph -- rosbag2 MCAP, the
loop's JointState topics (``/flow_rates``, ``/plant_state``,
``/state_estimate``, ``/flow_estimate``, ``/pressure_commands``,
``/flow_setpoints``) with the ``ros2msg`` schemas of the installed message
definitions, and ``/parameter_events`` for the controller's parameters (the
analysis reads the pressure limits in force from them).

Messages are CDR-encoded with mcap-ros2-support's dynamic encoder from the
same definitions, so readers decode them exactly like the recorder's
(the bytes differ only in CDR padding, which rclpy leaves uninitialised).
Log time = publish time = the header stamp (simulated time).  No rclpy here.
"""

from __future__ import annotations

import struct
from typing import Sequence

import numpy as np
from mcap_ros2._dynamic import serialize_dynamic

from microflu_common.topics import PARAMETER_EVENTS

from .bag import BagWriter, TopicInfo, qos_profile_dict
from .msgdefs import full_definition

JOINT_STATE = "sensor_msgs/msg/JointState"
PARAMETER_EVENT = "rcl_interfaces/msg/ParameterEvent"
#: rmw enums of the offered QoS (history keep last, reliable / best effort, volatile)
_KEEP_LAST, _RELIABLE, _BEST_EFFORT, _VOLATILE = 1, 1, 2, 2
#: rcl_interfaces/ParameterType
_TYPE_BOOL, _TYPE_INTEGER, _TYPE_DOUBLE, _TYPE_STRING = 1, 2, 3, 4
_TYPE_DOUBLE_ARRAY = 8


def _encoder(msgtype: str):
    return serialize_dynamic(msgtype, full_definition(msgtype))[msgtype]


def _cdr_string(text: str, offset: int) -> tuple[bytes, int]:
    """A CDR string at byte ``offset`` (of the body): padding to 4, uint32
    length with the NUL, the bytes, the NUL; (bytes, new offset)."""
    pad = b"\0" * (-offset % 4)
    raw = text.encode("utf-8") + b"\0"
    out = pad + struct.pack("<I", len(raw)) + raw
    return out, offset + len(out)


def _cdr_doubles(values: np.ndarray, offset: int) -> tuple[bytes, int]:
    """A CDR float64 sequence at byte ``offset``: padding to 4, uint32 count,
    padding to 8 (if not empty), the doubles; (bytes, new offset)."""
    pad = b"\0" * (-offset % 4)
    offset += len(pad) + 4
    out = [pad, struct.pack("<I", len(values))]
    if len(values):
        out.append(b"\0" * (-offset % 8))
        offset += -offset % 8
        out.append(np.asarray(values, dtype="<f8").tobytes())
        offset += 8 * len(values)
    return b"".join(out), offset


class JointStateEncoder:
    """CDR (little endian) of ``sensor_msgs/msg/JointState``, the name block
    and the sequence headers built once per list of names and field lengths:
    the same bytes as rosbag2's serialisation but with zero padding
    (:func:`mcap_ros2._dynamic.serialize_dynamic` gives the same, several
    times slower; the tests compare the two)."""

    def __init__(self):
        self._layouts: dict[tuple, tuple[bytes, ...]] = {}

    def _layout(self, frame_id: str, names: tuple[str, ...], lengths: tuple[int, ...]
                ) -> tuple[bytes, ...]:
        """(encapsulation header is the caller's) the name block with the
        first sequence header, then the header before each next sequence."""
        key = (frame_id, names, lengths)
        layout = self._layouts.get(key)
        if layout is None:
            frame, offset = _cdr_string(frame_id, 8)    # after the stamp
            parts = [frame, b"\0" * (-offset % 4), struct.pack("<I", len(names))]
            offset += -offset % 4 + 4
            for name in names:
                raw, offset = _cdr_string(name, offset)
                parts.append(raw)
            heads = []
            for n in lengths:                            # each sequence's header
                head, offset = _cdr_doubles(np.zeros(n), offset)
                heads.append(head[:len(head) - 8 * n])
            layout = self._layouts[key] = (b"".join(parts) + heads[0], *heads[1:])
        return layout

    def encode(self, t_ns: int, names, position=(), velocity=(), effort=(),
               frame_id: str = "") -> bytes:
        """The serialized message (4-byte encapsulation header included)."""
        fields = [np.asarray(v, dtype="<f8") for v in (position, velocity, effort)]
        first, second, third = self._layout(frame_id, tuple(names),
                                            tuple(len(f) for f in fields))
        return b"".join((b"\0\1\0\0", struct.pack("<iI", int(t_ns // 1_000_000_000),
                                                    int(t_ns % 1_000_000_000)),
                         first, fields[0].tobytes(), second, fields[1].tobytes(),
                         third, fields[2].tobytes()))


def _stamp(t_ns: int) -> dict:
    return {"sec": int(t_ns // 1_000_000_000), "nanosec": int(t_ns % 1_000_000_000)}


def parameter_value(value) -> dict:
    """A Python parameter value as an ``rcl_interfaces/ParameterValue`` dict.

    Raises
    ------
    TypeError
        A value that is not a bool, int, float, str or list of numbers.
    """
    if isinstance(value, bool):
        return {"type": _TYPE_BOOL, "bool_value": value}
    if isinstance(value, int):
        return {"type": _TYPE_INTEGER, "integer_value": value}
    if isinstance(value, float):
        return {"type": _TYPE_DOUBLE, "double_value": value}
    if isinstance(value, str):
        return {"type": _TYPE_STRING, "string_value": value}
    if isinstance(value, (list, tuple, np.ndarray)):
        return {"type": _TYPE_DOUBLE_ARRAY, "double_array_value": [float(v) for v in value]}
    raise TypeError(f"parameter value {value!r}: expected a bool, int, float, str or a "
                    "list of numbers")


class LoopBag:
    """Writes one in-process run to ``path`` (a new bag directory).

    Parameters
    ----------
    path : path-like
    joint_topics : sequence of str
        Absolute JointState topic names to register (``/flow_rates``, ...).
    best_effort : sequence of str
        Those offered with best-effort reliability (the sensor-data QoS of
        ``/flow_rates``); the others are reliable.
    custom_data : dict, optional
        The bag metadata's ``custom_data``.
    """

    def __init__(self, path, joint_topics: Sequence[str], best_effort: Sequence[str] = (),
                 custom_data: dict | None = None):
        self.writer = BagWriter(path, custom_data=custom_data)
        self._joint = JointStateEncoder()
        self._event = _encoder(PARAMETER_EVENT)
        for topic in joint_topics:
            rel = _BEST_EFFORT if topic in best_effort else _RELIABLE
            self.writer.add_topic(TopicInfo(topic, JOINT_STATE, full_definition(JOINT_STATE), [
                qos_profile_dict(history=_KEEP_LAST, depth=10, reliability=rel,
                                 durability=_VOLATILE)]))
        self.writer.add_topic(TopicInfo(PARAMETER_EVENTS, PARAMETER_EVENT,
                                        full_definition(PARAMETER_EVENT), [
            qos_profile_dict(history=_KEEP_LAST, depth=1000, reliability=_RELIABLE,
                             durability=_VOLATILE)]))

    def joint_state(self, topic: str, t_ns: int, names: Sequence[str], *, position=(),
                    velocity=(), effort=(), frame_id: str = "") -> None:
        """One JointState stamped ``t_ns`` (empty fields stay empty)."""
        data = self._joint.encode(t_ns, names, position, velocity, effort, frame_id)
        self.writer.write(topic, data, t_ns, t_ns)

    def parameters(self, t_ns: int, node: str, values: dict, *, new: bool = False) -> None:
        """A ``/parameter_events`` message of ``node`` (absolute name):
        ``values`` declared (``new``) or changed at ``t_ns``."""
        params = [{"name": k, "value": parameter_value(v)} for k, v in values.items()]
        data = self._event({"stamp": _stamp(t_ns), "node": node,
                            "new_parameters": params if new else [],
                            "changed_parameters": [] if new else params,
                            "deleted_parameters": []})
        self.writer.write(PARAMETER_EVENTS, data, t_ns, t_ns)

    def close(self) -> dict:
        return self.writer.close()

    def abort(self) -> None:
        self.writer.abort()
