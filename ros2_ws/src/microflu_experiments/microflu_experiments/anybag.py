"""Open any bag: the project's MCAP bags with :class:`.bag.BagReader` (crash
recovery included), everything else the `rosbags <https://pypi.org/project/rosbags/>`_
library reads -- rosbag2 ``sqlite3`` bags (any metadata version) and ROS 1
``.bag`` files -- behind the same interface (``topics``, ``messages()``,
``custom_data``, ``describe()``, ``decoder()``), so ``analyze``, ``bag2csv``
and ``replay`` take either.

* **rosbags is optional**: the MCAP path needs none of it; a sqlite3 or ROS 1
  bag without it is refused with the ``pip install`` line (it has no rosdep
  key, and a rig PC that only records MCAP should not need it).
* **ROS 1 messages** are converted on reading to the CDR of the ROS 2
  Jazzy type of the same name (fields matched by name:
  ``std_msgs/Header.seq`` is dropped), so a replay publishes ROS 2 messages
  and the analysis decodes one format; a type Jazzy does not have is refused
  when its topic is read.
* **Times**: such bags store one time per message, the receive time: it is
  both the log and the publish time.  Latched ROS 1 topics are offered as
  reliable / transient local, the others reliable / volatile.

No rclpy here.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterable, Iterator

import yaml

from .bag import (MCAP_MAGIC, STORAGE_ID, BagError, BagMessage, BagReader, TopicInfo,
                  describe_bag, qos_profile_dict)

#: what to install to read bags other than MCAP
ROSBAGS_HINT = "pip install rosbags==0.11.9"
_KEEP_LAST, _RELIABLE, _TRANSIENT_LOCAL, _VOLATILE = 1, 1, 1, 2


def _is_mcap(path: Path) -> bool:
    """Whether ``path`` is for :class:`BagReader` (an MCAP file, a bag whose
    storage is mcap, or a directory without metadata.yaml: a crashed
    recording, or nothing, which BagReader explains)."""
    if path.is_file():
        with open(path, "rb") as f:
            return f.read(len(MCAP_MAGIC)) == MCAP_MAGIC or path.suffix == ".mcap"
    meta = path / "metadata.yaml"
    if not meta.exists():
        return not any(path.glob("*.db3"))
    try:
        doc = yaml.safe_load(meta.read_text())
        return doc["rosbag2_bagfile_information"].get("storage_identifier") == STORAGE_ID
    except (yaml.YAMLError, KeyError, TypeError, AttributeError):
        return True                  # BagReader says what is wrong with it


def open_bag(path):
    """The reader of the bag at ``path`` (see the module docstring).

    Raises
    ------
    BagError
        The path does not exist, the bag cannot be read, or it needs rosbags
        and rosbags is not installed (the message says how to install it).
    """
    p = Path(os.path.expanduser(str(path)))
    if not p.exists():
        raise BagError(f"bag '{p}' does not exist")
    return BagReader(p) if _is_mcap(p) else RosbagsBag(p)


def _qos_dicts(ext) -> list[dict]:
    """Offered QoS of a rosbags connection as metadata-version-9 dicts."""
    profiles = getattr(ext, "offered_qos_profiles", None)
    if profiles is not None:
        return [qos_profile_dict(
            history=int(q.history), depth=int(q.depth), reliability=int(q.reliability),
            durability=int(q.durability),
            deadline_ns=q.deadline.sec * 10**9 + q.deadline.nsec,
            lifespan_ns=q.lifespan.sec * 10**9 + q.lifespan.nsec,
            liveliness=int(q.liveliness),
            liveliness_lease_duration_ns=(q.liveliness_lease_duration.sec * 10**9
                                          + q.liveliness_lease_duration.nsec),
            avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions))
            for q in profiles]
    latched = bool(getattr(ext, "latching", 0))
    return [qos_profile_dict(history=_KEEP_LAST, depth=1 if latched else 100,
                             reliability=_RELIABLE,
                             durability=_TRANSIENT_LOCAL if latched else _VOLATILE)]


def _rosbags():
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        return None
    return AnyReader, get_typestore(Stores.ROS2_JAZZY)


def _to_ros2(value, store):
    """A rosbags message of a ROS 1 type store as the ROS 2 type of the same
    name in ``store``: fields matched by name (``Header.seq`` has none)."""
    msgtype = getattr(value, "__msgtype__", None)
    if msgtype is not None:
        cls = store.types[msgtype]
        return cls(**{f: _to_ros2(getattr(value, f), store)
                      for f in cls.__dataclass_fields__ if f != "__msgtype__"})
    if isinstance(value, list):
        return [_to_ros2(v, store) for v in value]
    return value


class RosbagsBag:
    """A sqlite3 rosbag2 bag or a ROS 1 bag, read with rosbags; the
    attributes of :class:`~.bag.BagReader` (``recovery`` is empty: rosbags
    reads only complete bags).

    Raises
    ------
    BagError
        rosbags is missing, or it cannot read the bag (its reason).
    """

    complete = True
    recovery: list = []

    def __init__(self, path: Path):
        self.path = path
        kind = "a ROS 1 bag" if path.suffix == ".bag" else "a sqlite3 rosbag2 bag"
        found = _rosbags()
        if found is None:
            raise BagError(f"'{path}' is {kind}: reading it needs the rosbags package "
                           f"({ROSBAGS_HINT}); MCAP bags need nothing more")
        self._any_reader, self._default_types = found
        self.kind = kind
        self.metadata: dict = {}
        meta = path / "metadata.yaml" if path.is_dir() else None
        if meta is not None and meta.exists():
            doc = yaml.safe_load(meta.read_text()) or {}
            self.metadata = doc.get("rosbag2_bagfile_information", {}) or {}
        self.custom_data = dict(self.metadata.get("custom_data") or {})
        with self._open() as r:
            self.ros1 = not r.is2
            self.typestore = r.typestore
            self.start_ns, self.end_ns = (r.start_time, r.end_time) if r.message_count \
                else (0, 0)
            self._connections = {}
            self.topics: dict[str, TopicInfo] = {}
            for c in r.connections:
                self._connections.setdefault(c.topic, []).append(c)
                info = self.topics.get(c.topic)
                if info is None:
                    fmt = getattr(c.msgdef.format, "name", "NONE")
                    info = self.topics[c.topic] = TopicInfo(
                        c.topic, c.msgtype, c.msgdef.data or "", _qos_dicts(c.ext),
                        "" if self.ros1 else (c.digest or ""), "cdr",
                        {"MSG": "ros1msg" if self.ros1 else "ros2msg",
                         "IDL": "ros2idl"}.get(fmt, ""))
                info.message_count += c.msgcount

    @contextmanager
    def _open(self):
        """The open rosbags reader; its errors as a BagError naming the bag."""
        try:
            reader = self._any_reader([self.path], default_typestore=self._default_types)
            reader.open()
        except Exception as exc:  # noqa: BLE001 - rosbags' own errors, named
            raise BagError(f"rosbags cannot read '{self.path}': {exc}") from None
        try:
            yield reader
        finally:
            reader.close()

    @property
    def message_count(self) -> int:
        return sum(t.message_count for t in self.topics.values())

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9

    def messages(self, topics: Iterable[str] | None = None, *, start_ns: int | None = None,
                 end_ns: int | None = None,
                 progress: Callable[[float], None] | None = None) -> Iterator[BagMessage]:
        """As :meth:`.bag.BagReader.messages`; data are CDR (ROS 1 converted)."""
        wanted = None if topics is None else set(topics)
        total = max(self.message_count, 1)
        seq: dict[str, int] = {}
        with self._open() as r:
            conns = [c for c in r.connections if wanted is None or c.topic in wanted]
            if not conns:
                return
            stop = None if end_ns is None else end_ns + 1
            for k, (c, t, raw) in enumerate(r.messages(conns, start=start_ns, stop=stop)):
                data = self._ros1_to_cdr(raw, c.msgtype) if self.ros1 else bytes(raw)
                n = seq[c.topic] = seq.get(c.topic, -1) + 1
                yield BagMessage(c.topic, int(t), int(t), data, n)
                if progress is not None and k % 1000 == 999:
                    progress(min((k + 1) / total, 1.0))
        if progress is not None:
            progress(1.0)

    def _ros1_to_cdr(self, raw: bytes, msgtype: str) -> bytes:
        """A ROS 1 message as the CDR of the ROS 2 Jazzy type of that name."""
        if msgtype not in self._default_types.types:
            raise BagError(f"'{self.path}': ROS 1 type {msgtype} has no ROS 2 Jazzy "
                           "equivalent; leave its topic out")
        msg = _to_ros2(self.typestore.deserialize_ros1(raw, msgtype), self._default_types)
        return bytes(self._default_types.serialize_cdr(msg, msgtype))

    def decoder(self, topic: str) -> Callable[[bytes], object]:
        """CDR bytes of ``topic`` -> message object (rosbags' types: the bag's
        definitions, else Jazzy's; Jazzy's for a converted ROS 1 message)."""
        msgtype = self.topics[topic].type
        store = self._default_types if self.ros1 else self.typestore
        return lambda data: store.deserialize_cdr(data, msgtype)

    def describe(self) -> str:
        return describe_bag(self, f"{self.kind}, read with rosbags")
