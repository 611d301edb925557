"""
Loading a ROS params file into a running node, all or nothing (rclpy-free core).

``ros2 param load`` has two problems on Jazzy: it re-parses ``str(value)`` of
every value, so ``2.0e-07``, ``1.0e-20`` and ``.inf`` reach the node as the
strings ``'2e-07'``, ``'1e-20'`` and ``'inf'`` (whatever their spelling in
the file), and it sets the parameters one by one, so a file with one bad
value is applied up to that value.  ``microflu_common.param_load_node``
(``ros2 run microflu_common param_load /mpc file.yaml``) reads the file with
PyYAML, checks every value against the node's descriptors *first*
(:func:`plan_load`: name, read-only, type, range) and only then sends them
in one ``set_parameters_atomically`` call, which the node's own checks accept
or refuse whole.

The descriptors come in as :class:`Spec` (the fields of a
``rcl_interfaces/ParameterDescriptor`` that matter here); types are the
``rcl_interfaces/ParameterType`` codes.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import yaml

#: rcl_interfaces/msg/ParameterType codes
BOOL, INTEGER, DOUBLE, STRING = 1, 2, 3, 4
BYTE_ARRAY, BOOL_ARRAY, INTEGER_ARRAY, DOUBLE_ARRAY, STRING_ARRAY = 5, 6, 7, 8, 9
TYPE_NAMES = {BOOL: "boolean", INTEGER: "integer", DOUBLE: "double", STRING: "string",
              BYTE_ARRAY: "byte array", BOOL_ARRAY: "boolean array",
              INTEGER_ARRAY: "integer array", DOUBLE_ARRAY: "double array",
              STRING_ARRAY: "string array"}
_ELEMENT = {BOOL_ARRAY: BOOL, INTEGER_ARRAY: INTEGER, DOUBLE_ARRAY: DOUBLE,
            STRING_ARRAY: STRING}


@dataclass(frozen=True)
class Spec:
    """What a node's descriptor says about one parameter."""

    type: int
    read_only: bool = False
    float_range: tuple[float, float] | None = None
    int_range: tuple[int, int] | None = None


def read_params_file(path: str | Path, node_fqn: str) -> dict[str, Any]:
    """
    The parameters a params file gives ``node_fqn``: the ``/**`` section,
    then the node's own (``/mpc`` or ``mpc``), nested names joined with ``.``.

    Raises
    ------
    ValueError
        Unreadable file, not the ``<node>: ros__parameters:`` layout, or no
        section for this node.

    """
    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"cannot read params file {path}: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected '<node or /**>: ros__parameters: ...' at the top")
    keys = [k for k in ("/**", node_fqn, node_fqn.lstrip("/")) if k in data]
    if not keys:
        raise ValueError(f"{path} has no section for {node_fqn} (sections: {sorted(data)})")
    out: dict[str, Any] = {}
    for key in keys:
        section = data[key]
        if not isinstance(section, dict) or "ros__parameters" not in section:
            raise ValueError(f"{path}: section '{key}' has no 'ros__parameters'")
        _flatten(section["ros__parameters"] or {}, "", out)
    return out


def _flatten(d: Mapping, prefix: str, out: dict) -> None:
    for k, v in d.items():
        if isinstance(v, dict):
            _flatten(v, f"{prefix}{k}.", out)
        else:
            out[f"{prefix}{k}"] = v


def plan_load(values: Mapping[str, Any], specs: Mapping[str, Spec]
              ) -> tuple[list[tuple[str, int, Any]], list[str]]:
    """
    Check every value before anything is sent.

    Returns ``(plan, problems)``: ``plan`` is ``(name, type, value)`` with
    the value converted to the declared type (an integer for a double, ``[]``
    or an unset value for any array); ``problems`` names each refused value,
    what was received and what is expected.  Load only if it is empty.
    """
    plan, problems = [], []
    for name, value in values.items():
        spec = specs.get(name)
        if spec is None:
            close = difflib.get_close_matches(name, sorted(specs), n=2, cutoff=0.6)
            hint = f" (did you mean {' or '.join(map(repr, close))}?)" if close else ""
            problems.append(f"'{name}': the node has no such parameter{hint}")
            continue
        if spec.read_only:
            problems.append(f"'{name}': read-only (set it at start-up with --params-file)")
            continue
        try:
            plan.append((name, spec.type, _typed(name, value, spec)))
        except ValueError as exc:
            problems.append(str(exc))
    return plan, problems


def _typed(name: str, value, spec: Spec):
    want = TYPE_NAMES.get(spec.type, f"type {spec.type}")
    if spec.type in _ELEMENT:
        if value is None:
            value = []
        if not isinstance(value, list):
            raise ValueError(f"'{name}': expected a {want}, got {value!r}")
        return [_scalar(f"'{name}' entry", v, _ELEMENT[spec.type], spec) for v in value]
    return _scalar(f"'{name}'", value, spec.type, spec)


def _scalar(what: str, v, kind: int, spec: Spec):
    if kind == DOUBLE and isinstance(v, int) and not isinstance(v, bool):
        v = float(v)
    if kind == INTEGER and isinstance(v, float) and v.is_integer():
        v = int(v)
    ok = {BOOL: lambda x: isinstance(x, bool), STRING: lambda x: isinstance(x, str),
          INTEGER: lambda x: isinstance(x, int) and not isinstance(x, bool),
          DOUBLE: lambda x: isinstance(x, float)}.get(kind, lambda x: False)
    if not ok(v):
        raise ValueError(f"{what}: expected {TYPE_NAMES.get(kind, kind)}, got {v!r}")
    rng = spec.float_range if kind == DOUBLE else spec.int_range if kind == INTEGER else None
    if rng is not None and not (math.isnan(v) or rng[0] <= v <= rng[1]):
        raise ValueError(f"{what}: {v!r} is out of range [{rng[0]}, {rng[1]}]")
    return v
