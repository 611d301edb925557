"""
The in-process loop's recording kept in memory instead of a bag file.

:class:`MemoryBag` has :class:`~microflu_experiments.inprocess_bag.LoopBag`'s
methods (``joint_state``, ``parameters``, ``close``, ``abort``) and builds the
:class:`~microflu_experiments.bagdata.BagData` that
:func:`~microflu_experiments.bagdata.load_bag` would read back from the bag,
with the same builders, so ``analyze_bag(path, data=bag.data())`` gives the
bag's analysis without writing and decoding a file (tested against the bag).
For campaigns of many runs (the Monte Carlo), where only the metrics are
kept: ``Loop.bag_factory = MemoryBag``.  No rclpy.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Sequence

from microflu_common.topics import PARAMETER_EVENTS
from microflu_common.units import ns_to_s

from .bagdata import BagData, ParameterSample, _JointBuilder

_NS_PER_S = 1_000_000_000


class MemoryBag:
    """
    A recording of the loop's messages (see the module docstring); ``path``
    only names it.
    """

    def __init__(self, path, joint_topics: Sequence[str], best_effort: Sequence[str] = (),
                 custom_data: dict | None = None):
        self.path = str(path)
        self.custom_data = dict(custom_data or {})
        self._builders = {t: _JointBuilder(t) for t in joint_topics}
        self._parameters: list[ParameterSample] = []
        self._first_ns: int | None = None
        self._last_ns = 0
        self.closed = False

    def _stamp(self, t_ns: int) -> None:
        self._first_ns = t_ns if self._first_ns is None else min(self._first_ns, t_ns)
        self._last_ns = max(self._last_ns, t_ns)

    def joint_state(self, topic: str, t_ns: int, names: Sequence[str], *, position=(),
                    velocity=(), effort=(), frame_id: str = "") -> None:
        """One JointState stamped ``t_ns`` (empty fields stay empty)."""
        stamp = SimpleNamespace(sec=t_ns // _NS_PER_S, nanosec=t_ns % _NS_PER_S)
        msg = SimpleNamespace(header=SimpleNamespace(stamp=stamp, frame_id=frame_id),
                              name=list(names), position=list(position),
                              velocity=list(velocity), effort=list(effort))
        self._builders[topic].add(msg, ns_to_s(t_ns))
        self._stamp(t_ns)

    def parameters(self, t_ns: int, node: str, values: dict, *, new: bool = False) -> None:
        """``values`` of ``node`` declared or changed at ``t_ns``."""
        for name, value in values.items():
            self._parameters.append(ParameterSample(ns_to_s(t_ns), node, name, value))
        self._stamp(t_ns)

    def close(self) -> dict:
        self.closed = True
        return {}

    def abort(self) -> None:
        self.closed = True

    def data(self) -> BagData:
        """What :func:`~microflu_experiments.bagdata.load_bag` would return."""
        duration = 0.0 if self._first_ns is None else ns_to_s(self._last_ns - self._first_ns)
        data = BagData(path=self.path, complete=True, recovery_note="", duration_s=duration,
                       topics={t.lstrip("/"): t for t in self._builders},
                       custom_data=dict(self.custom_data))
        data.topics[PARAMETER_EVENTS] = PARAMETER_EVENTS
        data.parameters = list(self._parameters)
        for topic, builder in self._builders.items():
            series = builder.build()
            if series is not None:
                data.joint[topic.lstrip("/")] = series
        return data
