"""The rclpy side of the parameter tables of the recorder and the replay.

:func:`microflu_common.ros_edge.declare_table` declares every parameter with
its default, and rclpy infers a parameter's type from that default: for a
string list whose default is empty (``custom_data``, the replay's ``topics``
and ``wait_for_topics``) it infers a byte array and then refuses
``-p topics:="['/a']"``.  :func:`declare_params` declares those dynamically
typed and lets the table check their type; everything else goes through
``declare_table``.  Meant to move into ``ros_edge`` (then both nodes call
``declare_table`` directly).
"""

from __future__ import annotations

from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.node import Node

from microflu_common import ros_edge as rc
from microflu_common.params import ParamTable


def declare_params(node: Node, table: ParamTable) -> dict:
    """:func:`microflu_common.ros_edge.declare_table`, except that a string list
    with an empty default is declared dynamically typed (rclpy would infer a
    byte array from ``[]`` and refuse ``-p topics:="['/a']"``; the table
    checks the type instead)."""
    for p in table:
        if p.type != "strs" or p.default:
            rc.declare_table(node, ParamTable(table.node, table.doc, [p]))
            continue
        descriptor = rc.describe_param(p)
        descriptor.dynamic_typing = True
        try:
            node.declare_parameter(p.name, [], descriptor)
        except ParameterException as exc:
            raise ValueError(f"parameter '{p.name}': {exc}") from None
    return rc.table_values(node, table)


def refuse_invalid(node: Node, table: ParamTable, params) -> SetParametersResult:
    """On-set callback: a change that ``table`` refuses is refused with its reason."""
    try:
        rc.table_values(node, table, params)
    except ValueError as exc:
        return SetParametersResult(successful=False, reason=str(exc))
    return SetParametersResult(successful=True)
