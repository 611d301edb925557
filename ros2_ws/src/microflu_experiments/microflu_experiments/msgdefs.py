"""
ROS 2 message definitions as rosbag2 stores them in an MCAP schema.

rosbag2's MCAP storage writes, for each message type, a ``ros2msg`` schema
whose text is the type's ``.msg`` file followed by the ``.msg`` file of every
type it depends on, each introduced by a line of 80 ``=`` and a line
``MSG: pkg/Type``; dependencies are found with rosbag2's own field-type
pattern, visited depth first in sorted order, each type once::

    <text of sensor_msgs/msg/JointState>
    ================================================================================
    MSG: std_msgs/Header
    <text of std_msgs/Header>
    ================================================================================
    MSG: builtin_interfaces/Time
    <text of builtin_interfaces/Time>

:func:`full_definition` reproduces that text from the ``.msg`` files installed
under ``share/<pkg>/msg/`` of the ament prefixes, so a bag written here carries
the same schema as one written by ``ros2 bag record`` and any reader (rosbags,
mcap-ros2-support, Foxglove, PlotJuggler) can decode it without the packages.

:func:`message_class` finds a type's generated Python class, which the
recorder and the replay hand to their raw subscriptions and publishers.  No
rclpy here.
"""

from __future__ import annotations

import importlib
import os
import re
from functools import lru_cache
from pathlib import Path

SEPARATOR = "=" * 80
#: rosbag2_storage_mcap's pattern for the field types of a .msg text
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_TYPE_NAME = re.compile(r"^([a-zA-Z][a-zA-Z0-9_]*)/(?:(msg)/)?([a-zA-Z][a-zA-Z0-9_]*)$")
PRIMITIVE_TYPES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8",
                             "int16", "uint16", "int32", "uint32", "int64", "uint64",
                             "string"})
MAX_DEPTH = 50


class DefinitionError(LookupError):
    """A message type whose definition cannot be found or understood."""


def split_type(msgtype: str) -> tuple[str, str]:
    """
    ``'sensor_msgs/msg/JointState'`` or ``'sensor_msgs/JointState'`` ->
    ``('sensor_msgs', 'JointState')``.

    Raises
    ------
    DefinitionError
        If the name is not ``pkg/Type`` or ``pkg/msg/Type``.

    """
    m = _TYPE_NAME.match(msgtype)
    if not m:
        raise DefinitionError(f"message type '{msgtype}' is not of the form pkg/msg/Type")
    return m.group(1), m.group(3)


def message_class(msgtype: str):
    """
    The Python class of ``pkg/msg/Type`` (imports the generated ``pkg.msg``
    module; no rclpy).

    Raises
    ------
    DefinitionError
        If the name is malformed or the package / type is not installed.

    """
    pkg, name = split_type(msgtype)
    try:
        return getattr(importlib.import_module(f"{pkg}.msg"), name)
    except (ImportError, AttributeError) as exc:
        raise DefinitionError(f"message type '{msgtype}' is not importable: {exc}") from None


def _prefixes() -> list[Path]:
    return [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]


@lru_cache(maxsize=None)
def msg_file(msgtype: str) -> Path:
    """
    Path of the installed ``.msg`` file of ``msgtype``.

    Raises
    ------
    DefinitionError
        If no prefix on ``AMENT_PREFIX_PATH`` has ``share/<pkg>/msg/<Type>.msg``.

    """
    pkg, name = split_type(msgtype)
    prefixes = _prefixes()
    for prefix in prefixes:
        path = prefix / "share" / pkg / "msg" / f"{name}.msg"
        if path.is_file():
            return path
    raise DefinitionError(
        f"no definition of '{msgtype}': share/{pkg}/msg/{name}.msg is not under any "
        f"AMENT_PREFIX_PATH prefix ({[str(p) for p in prefixes]}); source the workspace "
        "(scripts/env.sh)")


def dependencies(text: str, package: str) -> list[str]:
    """
    Non-primitive field types of a ``.msg`` text, as ``pkg/Type``, sorted.

    A type without a package is taken from ``package`` (the type's own).
    """
    deps = set()
    for m in _FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in PRIMITIVE_TYPES:
            continue
        deps.add(t if "/" in t else f"{package}/{t}")
    return sorted(deps)


@lru_cache(maxsize=None)
def full_definition(msgtype: str) -> str:
    """
    The concatenated definition text of ``msgtype`` exactly as rosbag2 writes
    it into an MCAP ``ros2msg`` schema (see the module docstring).

    Raises
    ------
    DefinitionError
        If the type or one of its dependencies is not installed.

    """
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise DefinitionError(f"definition of '{msgtype}' nests deeper than {MAX_DEPTH}")
        text = msg_file(name).read_text(encoding="utf-8")
        out = text
        for dep in dependencies(text, split_type(name)[0]):
            if dep not in seen:
                seen.add(dep)
                out += "\n" + SEPARATOR + "\nMSG: " + dep + "\n" + append(dep, depth - 1)
        return out

    return append(msgtype, MAX_DEPTH)


def first_field_type(text: str, package: str) -> str | None:
    """
    Type (``pkg/Type``) of the first field of the first definition in
    ``text``, or None if it has no non-constant field.
    """
    for raw in text.split("\n"):
        if raw.startswith(SEPARATOR):
            break
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) < 2 or "=" in parts[1] or (len(parts) > 2 and parts[2].startswith("=")):
            continue  # a constant (TYPE NAME=VALUE)
        t = re.sub(r"\[[^\]]*\]$", "", parts[0])
        if t in PRIMITIVE_TYPES:
            return t
        return t if "/" in t else f"{package}/{t}"
    return None


def starts_with_stamp(msgtype: str, text: str | None = None) -> bool:
    """
    True if the message's first field is a ``std_msgs/Header`` or a
    ``builtin_interfaces/Time``: its CDR bytes then hold the stamp right after
    the 4-byte encapsulation header (int32 sec, uint32 nanosec).
    """
    pkg, _ = split_type(msgtype)
    if text is None:
        text = full_definition(msgtype)
    first = first_field_type(text, pkg)
    return first in ("std_msgs/Header", "std_msgs/msg/Header", "builtin_interfaces/Time",
                     "builtin_interfaces/msg/Time")


def cdr_stamp_ns(data: bytes) -> int | None:
    """
    The leading stamp of a CDR message (see :func:`starts_with_stamp`) in ns,
    or None if the buffer is too short, big-endian data is not supported or the
    stamp is negative.
    """
    if len(data) < 12:
        return None
    little = data[1] & 1
    order = "little" if little else "big"
    sec = int.from_bytes(data[4:8], order, signed=True)
    nsec = int.from_bytes(data[8:12], order, signed=False)
    if sec < 0 or nsec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nsec
