"""
rosbag2-layout MCAP bags: a writer, a reader that also recovers crashed
recordings, and a repair command.

Layout (what ``ros2 bag record -s mcap`` writes in Jazzy)::

    <bag>/metadata.yaml       rosbag2 metadata, version 9
    <bag>/<bag>_0.mcap        MCAP, profile ``ros2``

In the MCAP file every message type is a ``ros2msg`` schema holding the full
concatenated definition text (:mod:`.msgdefs`), every topic a ``cdr``
channel whose metadata holds ``offered_qos_profiles`` (YAML) and
``topic_type_hash`` (``RIHS01_...``); messages carry log time = receive time
and publish time = the send time (see :mod:`.recording`).  Data are
chunked; at :meth:`BagWriter.close` a ``rosbag2`` metadata record (the
serialized bag metadata), the summary (schemas, channels, statistics, chunk
and metadata indexes) and the footer are written, so the lone ``.mcap`` also
opens in every tool.

Crash safety: the writer closes the current chunk and flushes the file at
least every ``flush_period_s``, so a killed recorder loses at most the
messages of that period.  :class:`BagReader` reads a file without a footer
(or with a torn last record) up to the last complete chunk and says so in
:attr:`BagReader.recovery`; :func:`repair_bag` rewrites such a bag into a
complete one that every tool opens.

No rclpy here: the recorder node hands serialized bytes to :class:`BagWriter`.
"""

from __future__ import annotations

import heapq
import io
import itertools
import os
import struct
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Iterator, NamedTuple, Sequence

import yaml
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Metadata, Schema, Statistics
from mcap.stream_reader import CRCValidationError, breakup_chunk
from mcap.writer import CompressionType, Writer

METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
STORAGE_ID = "mcap"
MCAP_MAGIC = b"\x89MCAP0\r\n"
DEFAULT_CHUNK_SIZE = 768 * 1024        # bytes, rosbag2's MCAP default
DEFAULT_FLUSH_PERIOD_S = 0.5
INFINITE_NS = 2**63 - 1
LIBRARY = "microflu_experiments.bag (mcap python)"

COMPRESSIONS = {"none": CompressionType.NONE, "lz4": CompressionType.LZ4,
                "zstd": CompressionType.ZSTD}

# rmw enum values -> the names rosbag2 (metadata version 9) writes
HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown",
               4: "best_available"}
DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown",
              4: "best_available"}
LIVELINESS = {0: "system_default", 1: "automatic", 3: "manual_by_topic", 4: "unknown",
              5: "best_available"}


class BagError(Exception):
    """A bag that cannot be written or read; the message says why and what to do."""


class BagWriteError(BagError):
    """
    Writing failed (disk full, file removed, I/O error); the bag stays
    readable up to the last flushed chunk.
    """


# ------------------------------------------------------------------- QoS
def _duration(ns: int) -> dict:
    ns = int(min(max(ns, 0), INFINITE_NS))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_profile_dict(*, history: int, depth: int, reliability: int, durability: int,
                     deadline_ns: int = INFINITE_NS, lifespan_ns: int = INFINITE_NS,
                     liveliness: int = 1, liveliness_lease_duration_ns: int = INFINITE_NS,
                     avoid_ros_namespace_conventions: bool = False) -> dict:
    """
    One offered QoS profile as rosbag2 metadata version 9 writes it (enum
    names, durations as sec/nsec, infinite = 9223372036 s 854775807 ns).
    """
    return {
        "history": HISTORY.get(int(history), "unknown"),
        "depth": int(depth),
        "reliability": RELIABILITY.get(int(reliability), "unknown"),
        "durability": DURABILITY.get(int(durability), "unknown"),
        "deadline": _duration(deadline_ns),
        "lifespan": _duration(lifespan_ns),
        "liveliness": LIVELINESS.get(int(liveliness), "unknown"),
        "liveliness_lease_duration": _duration(liveliness_lease_duration_ns),
        "avoid_ros_namespace_conventions": bool(avoid_ros_namespace_conventions),
    }


#: yaml.safe_dump's dumper, LibYAML's C one where PyYAML has it: the same text
#: (block style, keys in order; ``test_bag`` compares the two on a bag's metadata),
#: about five times faster (a bag's metadata took 7 ms to write with the Python one)
_SAFE_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


def safe_yaml(doc) -> str:
    """``yaml.safe_dump(doc, default_flow_style=False, sort_keys=False)``, faster."""
    return yaml.dump(doc, Dumper=_SAFE_DUMPER, default_flow_style=False, sort_keys=False)


def qos_yaml(profiles: Sequence[dict]) -> str:
    """The ``offered_qos_profiles`` channel metadata string (a YAML sequence)."""
    return safe_yaml(list(profiles))


def parse_qos_yaml(text: str) -> list[dict]:
    """Inverse of :func:`qos_yaml`; also reads older bags (integer enums)."""
    if not text or not text.strip():
        return []
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise BagError(f"offered_qos_profiles is not valid YAML: {exc}") from None
    if data is None:
        return []
    if not isinstance(data, list):
        raise BagError(f"offered_qos_profiles must be a YAML sequence, got {data!r}")
    return data


# ------------------------------------------------------------------- topics
@dataclass
class TopicInfo:
    """A recorded topic: everything a reader needs to decode and replay it."""

    name: str                          # fully qualified, e.g. "/flow_rates"
    type: str                          # "sensor_msgs/msg/JointState"
    definition: str                    # full concatenated ros2msg text
    offered_qos_profiles: list[dict] = field(default_factory=list)
    type_description_hash: str = ""    # "RIHS01_..."
    serialization_format: str = "cdr"
    definition_encoding: str = "ros2msg"
    message_count: int = 0

    def metadata_entry(self, count: int) -> dict:
        return {"topic_metadata": {
            "name": self.name, "type": self.type,
            "serialization_format": self.serialization_format,
            "offered_qos_profiles": list(self.offered_qos_profiles),
            "type_description_hash": self.type_description_hash},
            "message_count": int(count)}


class BagMessage(NamedTuple):
    topic: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    sequence: int


# ------------------------------------------------------------------- writer
class BagWriter:
    """
    Write a rosbag2-layout MCAP bag (see the module docstring).

    Parameters
    ----------
    path : path-like
        Bag directory; must not exist (or be an empty directory).  The MCAP
        file is ``<path>/<name>_0.mcap``.
    chunk_size_bytes : int
        A chunk is closed when its uncompressed size exceeds this.
    compression : {'none', 'lz4', 'zstd'}
        Chunk compression (rosbag2's default is none).
    flush_period_s : float
        Longest time (``clock`` seconds) a written message waits before its
        chunk is closed and flushed to the file; what a crash can lose.
    fsync : bool
        Also ``fsync`` at every flush (survives a power cut, costs latency).
    custom_data : dict of str
        The metadata's ``custom_data`` (e.g. experiment and controller).

    Raises
    ------
    BagError
        The directory exists and is not empty, cannot be created, or the file
        cannot be opened; the message names the path and the OS reason.

    """

    def __init__(self, path, *, chunk_size_bytes: int = DEFAULT_CHUNK_SIZE,
                 compression: str = "none", flush_period_s: float = DEFAULT_FLUSH_PERIOD_S,
                 fsync: bool = False, custom_data: dict | None = None,
                 clock: Callable[[], float] = time.monotonic):
        if compression not in COMPRESSIONS:
            raise BagError(f"compression must be one of {sorted(COMPRESSIONS)}, "
                           f"got '{compression}'")
        if not chunk_size_bytes > 0:
            raise BagError(f"chunk_size_bytes must be > 0, got {chunk_size_bytes}")
        if not flush_period_s > 0:
            raise BagError(f"flush_period_s must be > 0, got {flush_period_s}")
        self.path = Path(os.path.expanduser(str(path))).absolute()
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise BagError(f"bag path '{self.path}' already exists and is not an empty "
                           "directory; a bag is never overwritten: choose a new path")
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            self.mcap_path = self.path / f"{self.path.name}_0.mcap"
            self._file = open(self.mcap_path, "xb")
        except OSError as exc:
            raise BagError(f"cannot create the bag at '{self.path}': "
                           f"{exc.strerror or exc}") from None
        self.flush_period_s = float(flush_period_s)
        self.fsync = bool(fsync)
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._clock = clock
        self._writer = Writer(self._file, chunk_size=int(chunk_size_bytes),
                              compression=COMPRESSIONS[compression], enable_crcs=True)
        self.topics: dict[str, TopicInfo] = {}
        self._channel_ids: dict[str, int] = {}
        self._schema_ids: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self.message_count = 0
        self.t_min_ns: int | None = None
        self.t_max_ns: int | None = None
        self.unflushed = 0
        self.flushes = 0
        self._last_flush = clock()
        self.closed = False
        self.failed: str | None = None
        self._guard(lambda: (self._writer.start(profile="ros2",
                                                library=LIBRARY),
                             self._file.flush()))

    # -------------------------------------------------------------- helpers
    def _guard(self, action):
        if self.failed:
            raise BagWriteError(self.failed)
        if self.closed:
            raise BagError(f"bag '{self.path}' is closed")
        try:
            return action()
        except OSError as exc:
            self.failed = (f"writing '{self.mcap_path}' failed: "
                           f"[Errno {exc.errno}] {exc.strerror or exc}")
            self.abort()
            raise BagWriteError(self.failed) from None

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        if not self.closed:
            if self.failed:
                self.abort()
            else:
                self.close()

    # -------------------------------------------------------------- writing
    def add_topic(self, info: TopicInfo) -> None:
        """
        Register a topic (its schema once per type, then its channel).

        Raises
        ------
        BagError
            The topic is already registered with another type, or the
            definition is empty.

        """
        old = self.topics.get(info.name)
        if old is not None:
            if old.type != info.type:
                raise BagError(f"topic '{info.name}' is already recorded as {old.type}, "
                               f"cannot add it as {info.type}")
            return
        if not info.definition:
            raise BagError(f"topic '{info.name}' ({info.type}) has no message definition")

        def register():
            sid = self._schema_ids.get(info.type)
            if sid is None:
                sid = self._writer.register_schema(info.type, info.definition_encoding,
                                                   info.definition.encode("utf-8"))
                self._schema_ids[info.type] = sid
            cid = self._writer.register_channel(
                info.name, info.serialization_format, sid,
                {"offered_qos_profiles": qos_yaml(info.offered_qos_profiles),
                 "topic_type_hash": info.type_description_hash})
            return cid

        self._channel_ids[info.name] = self._guard(register)
        self.topics[info.name] = info
        self.counts[info.name] = 0

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """
        Append one serialized message; flushes when the flush period is due.

        Raises
        ------
        BagError
            Unknown topic (call :meth:`add_topic` first) or a negative time.
        BagWriteError
            The file could not be written (the bag is then closed for writing).

        """
        cid = self._channel_ids.get(topic)
        if cid is None:
            raise BagError(f"topic '{topic}' is not registered: call add_topic() first")
        if log_time_ns < 0:
            raise BagError(f"log time must be >= 0 ns, got {log_time_ns}")
        pub = log_time_ns if publish_time_ns is None else max(int(publish_time_ns), 0)
        seq = self.counts[topic]
        self._guard(lambda: self._writer.add_message(cid, int(log_time_ns), data, pub,
                                                     seq & 0xFFFFFFFF))
        self.counts[topic] = seq + 1
        self.message_count += 1
        self.unflushed += 1
        self.t_min_ns = log_time_ns if self.t_min_ns is None else min(self.t_min_ns,
                                                                      log_time_ns)
        self.t_max_ns = log_time_ns if self.t_max_ns is None else max(self.t_max_ns,
                                                                      log_time_ns)
        self.maybe_flush()

    def maybe_flush(self) -> bool:
        """Flush if messages wait and the flush period has passed; True if flushed."""
        if self.unflushed and self._clock() - self._last_flush >= self.flush_period_s:
            self.flush()
            return True
        return False

    def flush(self) -> None:
        """
        Close the current chunk and push everything to the file (and disk
        with ``fsync``).
        """
        def do():
            self._writer.flush()
            if self.fsync:
                os.fsync(self._file.fileno())
        self._guard(do)
        self.unflushed = 0
        self.flushes += 1
        self._last_flush = self._clock()

    @property
    def bytes_written(self) -> int:
        try:
            return self._file.tell()
        except (OSError, ValueError):
            return 0

    # -------------------------------------------------------------- metadata
    def metadata(self) -> dict:
        """The bag's ``rosbag2_bagfile_information`` mapping."""
        start = self.t_min_ns or 0
        duration = (self.t_max_ns - self.t_min_ns) if self.message_count else 0
        name = self.mcap_path.name
        return {
            "version": METADATA_VERSION,
            "storage_identifier": STORAGE_ID,
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": self.message_count,
            "topics_with_message_count": [t.metadata_entry(self.counts[n])
                                          for n, t in self.topics.items()],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [name],
            "files": [{"path": name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration},
                       "message_count": self.message_count}],
            "custom_data": dict(self.custom_data) or None,
            "ros_distro": ROS_DISTRO,
        }

    def close(self) -> dict:
        """
        Finish the MCAP file (rosbag2 metadata record, summary, footer) and
        write ``metadata.yaml``.  Returns the metadata.  Idempotent.

        Raises
        ------
        BagWriteError
            If the file cannot be finished (it stays readable up to the last
            flushed chunk).

        """
        if self.closed:
            return self.metadata()
        meta = self.metadata()
        serialized = safe_yaml(meta)

        def finish():
            self._writer.flush()
            self._writer.add_metadata("rosbag2", {"serialized_metadata": serialized,
                                                  "ROS_DISTRO": ROS_DISTRO})
            self._writer.finish()
            self._file.flush()
            if self.fsync:
                os.fsync(self._file.fileno())
            self._file.close()
            tmp = self.path / "metadata.yaml.tmp"
            tmp.write_text(safe_yaml({"rosbag2_bagfile_information": meta}))
            tmp.replace(self.path / "metadata.yaml")

        self._guard(finish)
        self.closed = True
        self.unflushed = 0
        return meta

    def abort(self) -> None:
        """
        Stop writing after an error: close the file without a summary (the
        reader recovers it up to the last complete chunk).
        """
        self.closed = True
        try:
            self._file.close()
        except (OSError, ValueError):
            pass


# ------------------------------------------------------------------- reader
@dataclass
class FileRecovery:
    """How much of one MCAP file could be read."""

    path: Path
    size: int
    complete: bool                  # footer found: the file was closed cleanly
    readable_bytes: int             # bytes up to the last complete record
    problem: str = ""               # why reading stopped early ('' if complete)
    messages: int = 0


class _Entry(NamedTuple):
    """A top-level data record holding messages (a chunk, or one message)."""

    offset: int
    length: int
    start_ns: int
    end_ns: int
    is_chunk: bool


class _McapFile:
    """
    Pass 1 over one file: the top-level records, the summary if present,
    else (crashed file) the schemas, channels and counts from the chunks.
    """

    def __init__(self, path: Path):
        self.path = path
        self.size = path.stat().st_size
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.counts: dict[int, int] = {}
        self.entries: list[_Entry] = []
        self.metadata: dict[str, dict] = {}
        self.t_min = None
        self.t_max = None
        self.complete = False
        self.problem = ""
        self.readable = 0
        with open(path, "rb") as f:
            self._check_header(f)
            stats = self._scan_records(f)
        if stats is not None and self.complete and self.channels:
            self.counts = {int(k): int(v) for k, v in stats.channel_message_counts.items()}
            if stats.message_count:
                self.t_min, self.t_max = stats.message_start_time, stats.message_end_time
        else:
            self._scan_chunks()

    def _check_header(self, f) -> None:
        path = self.path
        if f.read(8) != MCAP_MAGIC:
            raise BagError(f"'{path}' is not an MCAP file (bad magic)")
        header = self._read_record(f)
        if header is None or header[0] != Opcode.HEADER:
            raise BagError(f"'{path}' has no MCAP header record")
        profile = ReadDataStream(io.BytesIO(header[1])).read_prefixed_string()
        if profile != "ros2":
            raise BagError(f"'{path}' has MCAP profile '{profile}', expected 'ros2'")
        self.readable = f.tell()

    def _scan_records(self, f):
        """
        The top-level records up to the footer, or up to where the file
        stops (crash: :attr:`problem` says where); returns the statistics
        record, if any.
        """
        stats = None
        while True:
            pos = f.tell()
            head = f.read(9)
            if not head:
                self.problem = (f"file ends at byte {pos} without a footer "
                                "(recorder killed or still writing)")
                break
            if len(head) < 9:
                self.problem = f"torn record header at byte {pos}"
                break
            opcode, length = struct.unpack("<BQ", head)
            if pos + 9 + length > self.size:
                self.problem = (f"last record at byte {pos} is incomplete "
                                f"({self.size - pos - 9} of {length} bytes)")
                break
            if opcode == Opcode.CHUNK:
                start, end = struct.unpack("<QQ", f.read(16))
                self.entries.append(_Entry(pos, length, start, end, True))
                f.seek(pos + 9 + length)
            elif opcode == Opcode.MESSAGE:
                body = f.read(length)
                cid, _, log_t = struct.unpack("<HIQ", body[:14])
                self.entries.append(_Entry(pos, length, log_t, log_t, False))
                self._count(cid, log_t)
            else:
                record = self._read_other(opcode, f.read(length))
                if opcode == Opcode.STATISTICS:
                    stats = record
                elif opcode == Opcode.FOOTER:
                    self.complete = True
                    self.readable = f.tell()
                    break
            self.readable = f.tell()
        return stats

    def _read_other(self, opcode: int, body: bytes):
        """Keep a schema, channel or metadata record; return a statistics one."""
        stream = ReadDataStream(io.BytesIO(body))
        if opcode == Opcode.SCHEMA:
            s = Schema.read(stream)
            self.schemas[s.id] = s
        elif opcode == Opcode.CHANNEL:
            c = Channel.read(stream)
            self.channels[c.id] = c
        elif opcode == Opcode.STATISTICS:
            return Statistics.read(stream)
        elif opcode == Opcode.METADATA:
            m = Metadata.read(stream)
            self.metadata[m.name] = dict(m.metadata)
        return None

    def _read_record(self, f):
        head = f.read(9)
        if len(head) < 9:
            return None
        opcode, length = struct.unpack("<BQ", head)
        body = f.read(length)
        if len(body) < length:
            return None
        return opcode, body

    def _count(self, cid: int, t: int) -> None:
        self.counts[cid] = self.counts.get(cid, 0) + 1
        self.t_min = t if self.t_min is None else min(self.t_min, t)
        self.t_max = t if self.t_max is None else max(self.t_max, t)

    def _scan_chunks(self) -> None:
        """
        No summary: read every chunk for schemas, channels and counts; stop
        at the first chunk that fails its CRC or does not decode.
        """
        self.counts = {}
        kept = []
        with open(self.path, "rb") as f:
            for e in self.entries:
                if not e.is_chunk:
                    kept.append(e)
                    f.seek(e.offset + 9)
                    cid, _, log_t = struct.unpack("<HIQ", f.read(14))
                    self._count(cid, log_t)
                    continue
                try:
                    records = read_chunk(f, e)
                except BagError as exc:
                    self.problem = str(exc)
                    self.readable = e.offset
                    break
                kept.append(e)
                for r in records:
                    if isinstance(r, Message):
                        self._count(r.channel_id, r.log_time)
                    elif isinstance(r, Schema):
                        self.schemas[r.id] = r
                    elif isinstance(r, Channel):
                        self.channels[r.id] = r
        self.entries = kept


def read_chunk(f, entry: _Entry) -> list:
    """The records of one chunk (CRC checked when the writer stored one)."""
    f.seek(entry.offset + 9)
    body = f.read(entry.length)
    try:
        chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
        return breakup_chunk(chunk, validate_crc=True)
    except CRCValidationError:
        raise BagError(f"chunk at byte {entry.offset} fails its CRC (corrupt data)") from None
    except (McapError, struct.error, ValueError, EOFError) as exc:
        raise BagError(f"chunk at byte {entry.offset} cannot be decoded: {exc}") from None


def _entry_records(f, entry: _Entry) -> list:
    """The records of a chunk, or the one message of a top-level message record."""
    if entry.is_chunk:
        return read_chunk(f, entry)
    f.seek(entry.offset + 9)
    return [Message.read(ReadDataStream(io.BytesIO(f.read(entry.length))), entry.length)]


def _selected(records, chans: dict, wanted, start_ns, end_ns) -> Iterator[BagMessage]:
    """
    The messages of ``records`` on ``wanted`` topics (all if None) within
    ``[start_ns, end_ns]``; channel records met on the way join ``chans``.
    """
    for r in records:
        if isinstance(r, Message):
            ch = chans.get(r.channel_id)
            if ch is None:
                continue
            if wanted is not None and ch.topic not in wanted:
                continue
            if start_ns is not None and r.log_time < start_ns:
                continue
            if end_ns is not None and r.log_time > end_ns:
                continue
            yield BagMessage(ch.topic, r.log_time, r.publish_time, r.data, r.sequence)
        elif isinstance(r, Channel):
            chans[r.id] = r


class BagReader:
    """
    Read a bag directory (``metadata.yaml`` + ``.mcap`` files), a directory
    left without ``metadata.yaml`` by a crashed recorder, or a lone ``.mcap``.

    Attributes
    ----------
    topics : dict of str to TopicInfo
        Every topic with a channel, with its message count.
    recovery : list of FileRecovery
        Per file: complete or up to where it could be read and why.
    start_ns, end_ns : int
        First and last log time (0, 0 for an empty bag).
    custom_data : dict
        ``custom_data`` of the bag metadata, if any.

    Raises
    ------
    BagError
        The path does not exist, is not MCAP (:func:`.anybag.open_bag` reads
        sqlite3 and ROS 1 bags too), or a listed file is missing.

    """

    def __init__(self, path):
        self.path = Path(os.path.expanduser(str(path)))
        self.metadata: dict = {}
        if self.path.is_dir():
            meta_file = self.path / "metadata.yaml"
            if meta_file.exists():
                try:
                    doc = yaml.safe_load(meta_file.read_text())
                    self.metadata = doc["rosbag2_bagfile_information"]
                    rel = self.metadata["relative_file_paths"]
                except (yaml.YAMLError, KeyError, TypeError) as exc:
                    raise BagError(f"'{meta_file}' is not rosbag2 metadata: {exc}") from None
                storage = self.metadata.get("storage_identifier", "")
                if storage != STORAGE_ID:
                    raise BagError(f"bag '{self.path}' uses storage '{storage}'; only mcap "
                                   "is read here (anybag.open_bag reads the others)")
                files = [self.path / Path(p).name for p in rel]
                missing = [str(p) for p in files if not p.exists()]
                if missing:
                    raise BagError(f"bag '{self.path}' lists files that are missing: {missing}")
            else:
                files = sorted(self.path.glob("*.mcap"))
                if not files:
                    raise BagError(f"'{self.path}' has neither metadata.yaml nor .mcap files")
        elif self.path.is_file():
            files = [self.path]
        else:
            raise BagError(f"bag '{self.path}' does not exist")
        self._files = [_McapFile(p) for p in files]
        self.recovery = [FileRecovery(m.path, m.size, m.complete, m.readable, m.problem,
                                      sum(m.counts.values())) for m in self._files]
        self.topics = self._collect_topics()
        times = [(m.t_min, m.t_max) for m in self._files if m.t_min is not None]
        self.start_ns = min(t[0] for t in times) if times else 0
        self.end_ns = max(t[1] for t in times) if times else 0
        custom = self.metadata.get("custom_data")
        if not custom:
            for m in self._files:
                ser = m.metadata.get("rosbag2", {}).get("serialized_metadata")
                if ser:
                    try:
                        custom = (yaml.safe_load(ser) or {}).get("custom_data")
                    except yaml.YAMLError:
                        custom = None
        self.custom_data = dict(custom or {})

    @property
    def complete(self) -> bool:
        return all(r.complete for r in self.recovery)

    @property
    def message_count(self) -> int:
        return sum(t.message_count for t in self.topics.values())

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9

    def _collect_topics(self) -> dict[str, TopicInfo]:
        listed = {}
        for entry in self.metadata.get("topics_with_message_count", []) or []:
            tm = entry.get("topic_metadata", {})
            listed[tm.get("name")] = tm
        topics: dict[str, TopicInfo] = {}
        for m in self._files:
            for cid, ch in m.channels.items():
                schema = m.schemas.get(ch.schema_id)
                info = topics.get(ch.topic)
                if info is None:
                    tm = listed.get(ch.topic, {})
                    qos = ch.metadata.get("offered_qos_profiles")
                    qos_list = (parse_qos_yaml(qos) if qos is not None
                                else tm.get("offered_qos_profiles") or [])
                    if isinstance(qos_list, str):
                        qos_list = parse_qos_yaml(qos_list)
                    info = TopicInfo(
                        name=ch.topic,
                        type=schema.name if schema else tm.get("type", ""),
                        definition=schema.data.decode("utf-8") if schema else "",
                        offered_qos_profiles=qos_list,
                        type_description_hash=(ch.metadata.get("topic_type_hash")
                                               or tm.get("type_description_hash", "")),
                        serialization_format=ch.message_encoding,
                        definition_encoding=schema.encoding if schema else "")
                    topics[ch.topic] = info
                info.message_count += m.counts.get(cid, 0)
        return topics

    def messages(self, topics: Iterable[str] | None = None, *, start_ns: int | None = None,
                 end_ns: int | None = None,
                 progress: Callable[[float], None] | None = None) -> Iterator[BagMessage]:
        """
        Messages in log-time order (file order among equal times).

        Parameters
        ----------
        topics : iterable of str, optional
            Only these topics (fully qualified names); all if None.
        start_ns, end_ns : int, optional
            Only messages with ``start_ns <= log time <= end_ns``.
        progress : callable, optional
            Called with the fraction of the data read (0..1) after each chunk.

        """
        wanted = None if topics is None else set(topics)
        plan = [(fi, e) for fi, m in enumerate(self._files) for e in m.entries]
        # suffix minimum of start times: a message earlier than every chunk
        # still to be read can be released
        suffix = [INFINITE_NS] * (len(plan) + 1)
        for i in range(len(plan) - 1, -1, -1):
            suffix[i] = min(suffix[i + 1], plan[i][1].start_ns)
        total = sum(e.length for _, e in plan) or 1
        done = 0
        heap: list = []
        counter = itertools.count()          # file order among equal log times
        handles = {}
        channels = [dict(m.channels) for m in self._files]
        try:
            for i, (fi, e) in enumerate(plan):
                f = handles.get(fi)
                if f is None:
                    f = handles[fi] = open(self._files[fi].path, "rb")
                for m in _selected(_entry_records(f, e), channels[fi], wanted, start_ns,
                                   end_ns):
                    heapq.heappush(heap, (m.log_time_ns, next(counter), m))
                limit = suffix[i + 1]
                while heap and heap[0][0] <= limit:
                    yield heapq.heappop(heap)[2]
                done += e.length
                if progress is not None:
                    progress(done / total)
            while heap:
                yield heapq.heappop(heap)[2]
        finally:
            for f in handles.values():
                f.close()

    def describe(self) -> str:
        """A ``ros2 bag info``-like summary."""
        return describe_bag(self, "MCAP")

    def decoder(self, topic: str) -> Callable[[bytes], object]:
        """
        CDR bytes of ``topic`` -> message object, decoded with the bag's own
        ``ros2msg`` schema (mcap-ros2-support), so no message package is needed.

        Raises
        ------
        BagError
            The topic has no ros2msg schema in the bag.

        """
        from mcap_ros2.decoder import DecoderFactory
        info = self.topics[topic]
        dec = None
        if info.definition_encoding == "ros2msg" and info.definition:
            dec = DecoderFactory().decoder_for("cdr", Schema(
                id=1, name=info.type, encoding="ros2msg", data=info.definition.encode("utf-8")))
        if dec is None:
            raise BagError(f"topic {topic} ({info.type}) has no ros2msg schema in the bag "
                           f"(encoding '{info.definition_encoding}'): cannot decode it")
        return dec


def describe_bag(reader, kind: str) -> str:
    """
    A ``ros2 bag info``-like summary of a reader (:class:`BagReader` or
    :class:`~.anybag.RosbagsBag`), its custom_data included.
    """
    lines = [f"bag:       {reader.path} ({kind})",
             f"duration:  {reader.duration_s:.3f} s",
             f"messages:  {reader.message_count}"]
    for r in reader.recovery:
        state = "complete" if r.complete else f"RECOVERED ({r.problem})"
        lines.append(f"file:      {r.path.name}: {r.size} bytes, {state}")
    for t in sorted(reader.topics.values(), key=lambda x: x.name):
        lines.append(f"topic:     {t.name} | {t.type} | {t.message_count} msgs")
    lines += [f"custom:    {k} = {v}" for k, v in reader.custom_data.items()]
    return "\n".join(lines)


def repair_bag(src, dst, *, compression: str = "none") -> BagReader:
    """
    Rewrite the readable part of ``src`` (e.g. a recording whose recorder
    was killed) into a complete bag at ``dst``; returns the reader of ``src``
    (its :attr:`BagReader.recovery` says what was lost).
    """
    reader = BagReader(src)
    with BagWriter(dst, compression=compression, custom_data=reader.custom_data,
                   flush_period_s=1.0e9) as out:
        for info in reader.topics.values():
            out.add_topic(TopicInfo(info.name, info.type, info.definition,
                                    list(info.offered_qos_profiles),
                                    info.type_description_hash, info.serialization_format,
                                    info.definition_encoding))
        for m in reader.messages():
            out.write(m.topic, m.data, m.log_time_ns, m.publish_time_ns)
    return reader


# ------------------------------------------------------------------- progress
class Progress:
    """
    Console progress for long runs: prints at most every ``period_s``
    (nothing at all for runs shorter than that).
    """

    def __init__(self, label: str, period_s: float = 2.0, stream=None,
                 clock: Callable[[], float] = time.monotonic):
        self.label = label
        self.period_s = period_s
        self.stream = stream if stream is not None else sys.stderr
        self._clock = clock
        self._t0 = clock()
        self._last = self._t0
        self.printed = 0

    def __call__(self, fraction: float, detail: str = "") -> None:
        now = self._clock()
        if self.period_s <= 0 or now - self._last < self.period_s:
            return
        self._last = now
        elapsed = now - self._t0
        eta = elapsed * (1 - fraction) / fraction if fraction > 0 else float("nan")
        extra = f", {detail}" if detail else ""
        print(f"[{self.label}] {100 * fraction:5.1f} % ({elapsed:.1f} s elapsed, "
              f"~{eta:.1f} s left{extra})", file=self.stream, flush=True)
        self.printed += 1
