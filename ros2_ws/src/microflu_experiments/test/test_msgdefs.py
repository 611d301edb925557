"""
Message definitions as rosbag2 writes them: layout, and the hash check the
readers do (rosbags parses the text and recomputes RIHS01, compared with the
hash rosidl generated for the installed type).
"""

import json
import os
from pathlib import Path

import numpy as np
import pytest
from mcap_ros2._dynamic import generate_dynamic
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from microflu_experiments.msgdefs import (SEPARATOR, DefinitionError, cdr_stamp_ns,
                                          dependencies, first_field_type, full_definition,
                                          msg_file, split_type, starts_with_stamp)

CONTRACT_TYPES = ["sensor_msgs/msg/JointState", "diagnostic_msgs/msg/DiagnosticArray",
                  "rcl_interfaces/msg/Log", "rcl_interfaces/msg/ParameterEvent",
                  "rosgraph_msgs/msg/Clock"]


def installed_hash(msgtype: str) -> str:
    """The RIHS01 hash rosidl_generator_type_description wrote for the type."""
    pkg, name = split_type(msgtype)
    doc = json.loads(msg_file(msgtype).with_suffix(".json").read_text())
    return next(h["hash_string"] for h in doc["type_hashes"] if h["type_name"] == msgtype)


@pytest.mark.parametrize("msgtype", CONTRACT_TYPES)
def test_definition_text_reproduces_the_type_hash(msgtype):
    text = full_definition(msgtype)
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(text, msgtype))
    assert store.hash_rihs01(msgtype) == installed_hash(msgtype)
    assert msgtype in generate_dynamic(msgtype, text)   # mcap-ros2-support parses it


def test_joint_state_layout_is_rosbag2s():
    text = full_definition("sensor_msgs/msg/JointState")
    parts = text.split("\n" + SEPARATOR + "\n")
    assert parts[0] == msg_file("sensor_msgs/msg/JointState").read_text()
    assert parts[1] == "MSG: std_msgs/Header\n" + msg_file("std_msgs/msg/Header").read_text()
    assert parts[2] == ("MSG: builtin_interfaces/Time\n"
                        + msg_file("builtin_interfaces/msg/Time").read_text())
    assert len(parts) == 3


def test_each_dependency_appears_once():
    text = full_definition("diagnostic_msgs/msg/DiagnosticArray")
    headers = [line for line in text.split("\n") if line.startswith("MSG: ")]
    assert sorted(headers) == sorted(set(headers))
    assert set(headers) == {"MSG: std_msgs/Header", "MSG: builtin_interfaces/Time",
                            "MSG: diagnostic_msgs/DiagnosticStatus",
                            "MSG: diagnostic_msgs/KeyValue"}


def test_dependencies_ignore_comments_constants_and_primitives():
    text = ("# a comment mentioning foo/Bar\nuint8 OK=0\nstring name\n"
            "Header header\nfloat64[] values\ngeometry_msgs/Point[3] points\n")
    assert dependencies(text, "std_msgs") == ["geometry_msgs/Point", "std_msgs/Header"]


@pytest.mark.parametrize("msgtype,expected", [
    ("sensor_msgs/msg/JointState", True), ("rcl_interfaces/msg/Log", True),
    ("rcl_interfaces/msg/ParameterEvent", True), ("std_msgs/msg/String", False),
    ("diagnostic_msgs/msg/KeyValue", False)])
def test_stamp_detection(msgtype, expected):
    assert starts_with_stamp(msgtype) is expected


def test_first_field_skips_constants():
    assert first_field_type("# c\nuint8 DEBUG=10\nbyte X = 1\n\nstring name\n", "p") == "string"


@pytest.mark.parametrize("sec,nsec", [(0, 0), (12, 345678901), (2**31 - 1, 999999999)])
def test_cdr_stamp_read_from_serialized_bytes(sec, nsec):
    store = get_typestore(Stores.ROS2_JAZZY)
    js = store.types["sensor_msgs/msg/JointState"]
    hdr = store.types["std_msgs/msg/Header"]
    stamp = store.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
    msg = js(header=hdr(stamp=stamp, frame_id="x"), name=["a"], position=np.array([1.0]),
             velocity=np.array([]), effort=np.array([]))
    data = bytes(store.serialize_cdr(msg, "sensor_msgs/msg/JointState"))
    assert cdr_stamp_ns(data) == sec * 10**9 + nsec
    assert cdr_stamp_ns(data[:8]) is None


def test_unknown_type_says_where_it_looked(monkeypatch):
    with pytest.raises(DefinitionError, match=r"share/no_such_pkg/msg/Thing.msg"):
        full_definition("no_such_pkg/msg/Thing")
    with pytest.raises(DefinitionError, match=r"not of the form pkg/msg/Type"):
        split_type("JointState")
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(Path(os.devnull).parent / "nowhere"))
    msg_file.cache_clear()
    full_definition.cache_clear()
    try:
        with pytest.raises(DefinitionError, match="source the workspace"):
            full_definition("sensor_msgs/msg/JointState")
    finally:
        msg_file.cache_clear()
        full_definition.cache_clear()
