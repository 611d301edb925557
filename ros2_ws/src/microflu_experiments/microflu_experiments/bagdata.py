"""Time series of a microflu bag, decoded from the bag itself.

Messages are decoded with the bag's own ``ros2msg`` schemas
(mcap-ros2-support's dynamic decoder), so a bag opens on a machine without
the message packages and bags written by any rosbag2 writer are read the
same way; sqlite3 and ROS 1 bags are read through rosbags (:mod:`.anybag`).
No rclpy here.

* JointState topics of the contract (``flow_rates``, ``pressure_commands``,
  ``plant_state``, ``state_estimate``, ``flow_estimate``, ``flow_setpoints``)
  become :class:`JointSeries`: time = the header stamp (the sample time on the
  publisher's clock), one column per name, in the order of the first message
  with names (later messages may list them in any order).
* ``/diagnostics`` becomes :class:`DiagnosticSample` rows and
  ``/parameter_events`` :class:`ParameterSample` rows (new and changed
  parameters), both timed by the log time (the recorder's receive time),
  because a node's first events are stamped before it follows ``/clock``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from microflu_common.topics import DIAGNOSTICS, JOINT_TOPICS, PARAMETER_EVENTS
from microflu_common.units import ns_to_s

from .anybag import open_bag
from .bag import BagError, BagReader

_FIELDS = ("position", "velocity", "effort")


@dataclass
class JointSeries:
    """One JointState topic: ``t`` (s, header stamps), ``log_t`` (s), and per
    field an ``(N, n)`` array over ``names`` (NaN where a message left the
    field empty)."""

    topic: str
    names: list[str]
    t: np.ndarray
    log_t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    skipped: int = 0            # messages whose names did not match ``names``

    def field(self, name: str) -> np.ndarray:
        if name not in _FIELDS:
            raise ValueError(f"JointState field must be one of {_FIELDS}, got '{name}'")
        return getattr(self, name)

    def columns(self, field_name: str, names) -> np.ndarray:
        """``(N, len(names))`` array of ``field_name`` for the given names.

        Raises
        ------
        KeyError
            A name is not in the series (the message lists what it has).
        """
        idx = {n: i for i, n in enumerate(self.names)}
        missing = [n for n in names if n not in idx]
        if missing:
            raise KeyError(f"{self.topic} has no names {missing} (it has {self.names})")
        return self.field(field_name)[:, [idx[n] for n in names]]

    def __len__(self) -> int:
        return len(self.t)


@dataclass
class DiagnosticSample:
    log_t: float
    name: str
    level: int
    message: str
    values: dict


@dataclass
class ParameterSample:
    log_t: float
    node: str
    name: str
    value: object


@dataclass
class BagData:
    path: str
    complete: bool
    recovery_note: str
    duration_s: float
    joint: dict[str, JointSeries] = field(default_factory=dict)
    diagnostics: list[DiagnosticSample] = field(default_factory=list)
    parameters: list[ParameterSample] = field(default_factory=list)
    topics: dict[str, str] = field(default_factory=dict)     # base name -> bag topic
    custom_data: dict = field(default_factory=dict)

    def series(self, base: str) -> JointSeries | None:
        return self.joint.get(base)


class _JointBuilder:
    def __init__(self, topic: str):
        self.topic = topic
        self.names: list[str] | None = None
        self.rows: list[tuple] = []
        self.pending_unnamed: list = []
        self.skipped = 0

    def add(self, msg, log_t: float) -> None:
        t = msg.header.stamp.sec + ns_to_s(msg.header.stamp.nanosec)
        names = list(msg.name)
        fields = [list(getattr(msg, f)) for f in _FIELDS]
        if self.names is None:
            if not names:
                self.pending_unnamed.append((t, log_t, fields))
                return
            self.names = names
            for pt, pl, pf in self.pending_unnamed:
                self._append(pt, pl, pf, None)
            self.pending_unnamed = []
        self._append(t, log_t, fields, names)

    def _append(self, t, log_t, fields, names) -> None:
        n = len(self.names)
        if names and names != self.names:
            if len(names) != n or set(names) != set(self.names):
                self.skipped += 1
                return
            order = [names.index(x) for x in self.names]
            fields = [[f[i] for i in order] if len(f) == n else f for f in fields]
        row = []
        for f in fields:
            row.append(np.asarray(f, dtype=float) if len(f) == n else np.full(n, np.nan))
        self.rows.append((t, log_t, *row))

    def build(self) -> JointSeries | None:
        if self.names is None:
            if not self.pending_unnamed:
                return None
            width = max(max(len(f) for f in pf) for _, _, pf in self.pending_unnamed)
            self.names = [f"#{i}" for i in range(width)]
            for pt, pl, pf in self.pending_unnamed:
                self._append(pt, pl, pf, None)
        n = len(self.names)
        if not self.rows:
            empty = np.zeros((0, n))
            return JointSeries(self.topic, self.names, np.zeros(0), np.zeros(0), empty,
                               empty.copy(), empty.copy(), self.skipped)
        rows = sorted(self.rows, key=lambda r: (r[0], r[1]))
        t = np.array([r[0] for r in rows])
        log_t = np.array([r[1] for r in rows])
        arrays = [np.vstack([r[2 + k] for r in rows]) for k in range(3)]
        return JointSeries(self.topic, self.names, t, log_t, *arrays, skipped=self.skipped)


def _parameter_value(v):
    """rcl_interfaces/ParameterValue -> Python value (None if not set)."""
    return {1: lambda: bool(v.bool_value), 2: lambda: int(v.integer_value),
            3: lambda: float(v.double_value), 4: lambda: str(v.string_value),
            5: lambda: bytes(v.byte_array_value), 6: lambda: list(v.bool_array_value),
            7: lambda: list(v.integer_array_value), 8: lambda: list(v.double_array_value),
            9: lambda: list(v.string_array_value)}.get(int(v.type), lambda: None)()


def match_topics(reader: BagReader, namespace: str | None = None) -> dict[str, str]:
    """Map the contract's base names to the bag's topics.

    Without ``namespace`` a base name matches a topic whose last name part is
    that base (``/flow_rates``, ``/rig_a/flow_rates``).

    Raises
    ------
    BagError
        Several topics match one base name (pass ``namespace``).
    """
    out = {}
    ns = None if namespace is None else "/" + namespace.strip("/")
    for base in JOINT_TOPICS:
        if ns is not None:
            name = (ns.rstrip("/") + "/" + base) if ns != "/" else "/" + base
            if name in reader.topics:
                out[base] = name
            continue
        cands = [t for t in reader.topics if t.rsplit("/", 1)[-1] == base]
        if len(cands) > 1:
            raise BagError(f"several topics end in '{base}': {sorted(cands)}; pass the "
                           "namespace of the run to analyse")
        if cands:
            out[base] = cands[0]
    for name in (DIAGNOSTICS, PARAMETER_EVENTS):
        if name in reader.topics:
            out[name] = name
    return out


def load_bag(path, *, namespace: str | None = None,
             progress: Callable[[float], None] | None = None) -> BagData:
    """Read and decode the contract topics of a bag (see the module docstring).

    Raises
    ------
    BagError
        The bag cannot be opened, or a topic has no ``ros2msg`` schema.
    """
    reader = open_bag(path)
    topics = match_topics(reader, namespace)
    decoders = {name: reader.decoder(name) for name in topics.values()}
    base_of = {v: k for k, v in topics.items()}
    builders = {name: _JointBuilder(name) for base, name in topics.items()
                if base in JOINT_TOPICS}
    note = "; ".join(f"{r.path.name}: {r.problem}" for r in reader.recovery if not r.complete)
    data = BagData(path=str(reader.path), complete=reader.complete, recovery_note=note,
                   duration_s=reader.duration_s, topics=dict(topics),
                   custom_data=dict(reader.custom_data))
    for m in reader.messages(list(topics.values()), progress=progress):
        msg = decoders[m.topic](m.data)
        log_t = ns_to_s(m.log_time_ns)
        base = base_of[m.topic]
        if base in JOINT_TOPICS:
            builders[m.topic].add(msg, log_t)
        elif base == DIAGNOSTICS:
            for st in msg.status:
                level = st.level if isinstance(st.level, int) else int.from_bytes(
                    bytes(st.level), "little")
                data.diagnostics.append(DiagnosticSample(
                    log_t, st.name, level, st.message, {kv.key: kv.value for kv in st.values}))
        elif base == PARAMETER_EVENTS:
            for p in list(msg.new_parameters) + list(msg.changed_parameters):
                data.parameters.append(ParameterSample(log_t, msg.node, p.name,
                                                       _parameter_value(p.value)))
    for name, b in builders.items():
        series = b.build()
        if series is not None:
            data.joint[base_of[name]] = series
    return data
