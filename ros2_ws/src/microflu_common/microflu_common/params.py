"""Parameter tables: one source of truth per node for every ROS parameter.

A node's :class:`ParamTable` lists each parameter once -- name, type, default,
unit, range, read-only, description -- and everything else is derived from it:

* the ``ParameterDescriptor`` s the node declares
  (:func:`microflu_common.ros_edge.declare_table`);
* the per-value checks (:meth:`ParamTable.check`: type, finiteness, range,
  one value per line) with errors that name the key and the expected value;
  cross-parameter rules stay in the node's core and run in the on-set
  callback;
* the README's parameter section (:meth:`ParamTable.markdown`) and the
  commented YAML params file (:meth:`ParamTable.yaml`); ``tests`` fail when
  either drifts from the table.

Defaults that depend on the rig are written as :class:`PerLine` (one value
repeated for each bench line) or :class:`FromBench` (read from the bench
file's physics or hard limits); both are resolved by
:meth:`ParamTable.defaults`.  This module is rclpy-free.

Example
-------
>>> t = ParamTable("demo", "A demo node.", [
...     Param("gain", "float", 2.0, "Pa/s", "Loop gain", range=(0.0, 10.0)),
...     Param("setpoints_ul_s", "floats", PerLine(0.0), "uL/s", "Setpoint per line",
...           per_line=True)])
>>> t.defaults(n_lines=2)
{'gain': 2.0, 'setpoints_ul_s': [0.0, 0.0]}
>>> t.check({"gain": 3, "setpoints_ul_s": [1, 2]}, n_lines=2)
{'gain': 3.0, 'setpoints_ul_s': [1.0, 2.0]}
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from collections.abc import Iterable
from typing import Any, Callable, Mapping, Sequence

import numpy as np

TYPES = ("float", "int", "bool", "str", "floats", "ints", "strs")


@dataclass(frozen=True)
class PerLine:
    """Default: ``value`` once per bench line."""
    value: Any

    def text(self) -> str:
        return f"{_fmt(self.value)} per line"


@dataclass(frozen=True)
class FromBench:
    """Default read from the bench (physics or hard limits): ``get(bench)``;
    ``source`` names the bench key for the documentation."""
    get: Callable[[Any], Any]
    source: str

    def text(self) -> str:
        return f"bench `{self.source}`"


@dataclass(frozen=True)
class Param:
    """One ROS parameter.

    ``unit`` is the unit of the value (``"-"`` when it has none); it also goes
    into the descriptor's description.  ``range`` is inclusive and applies to
    every element of a list.  ``per_line`` lists have one value per bench
    line.  ``allow_inf`` lets a float (or floats) be +-inf (never NaN).
    ``yaml_comment`` is the short comment written next to the value in the
    YAML params file (default: the unit).  ``in_yaml = False`` keeps a
    parameter out of the file's active keys (it is listed commented out).
    """

    name: str
    type: str
    default: Any
    unit: str
    description: str
    range: tuple[float, float] | None = None
    read_only: bool = False
    allow_inf: bool = False
    per_line: bool = False
    choices: tuple[str, ...] = ()
    yaml_comment: str = ""
    in_yaml: bool = True

    def __post_init__(self):
        if self.type not in TYPES:
            raise ValueError(f"parameter '{self.name}': type must be one of {TYPES}, "
                             f"got {self.type!r}")
        if not self.unit:
            raise ValueError(f"parameter '{self.name}' needs a unit ('-' for none)")
        if self.per_line and self.type not in ("floats", "ints", "strs"):
            raise ValueError(f"parameter '{self.name}': per_line needs a list type")

    @property
    def is_list(self) -> bool:
        return self.type in ("floats", "ints", "strs")

    def summary(self) -> str:
        """The description with the unit, as the descriptor carries it."""
        unit = "" if self.unit == "-" else f" [{self.unit}]"
        return f"{self.description}{unit}"

    def check(self, value, n_lines: int | None = None):
        """``value`` as this parameter's Python type, or ValueError naming the
        key, what was received and what is expected.  Integers are accepted
        where a float is expected (and returned as floats)."""
        if self.is_list:
            if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
                raise ValueError(f"'{self.name}' must be a list of {self._expected()}, got "
                                 f"{value!r}")
            out = [self._scalar(v, f"'{self.name}' entry") for v in value]
            if self.per_line and n_lines is not None and len(out) != n_lines:
                raise ValueError(f"'{self.name}' has {len(out)} values, expected {n_lines} "
                                 f"(one per line, {self.unit})")
            return out
        return self._scalar(value, f"'{self.name}'")

    def _expected(self, entry: bool = False) -> str:
        kind = {"float": "number", "floats": "number", "int": "integer", "ints": "integer",
                "bool": "true/false", "str": "string", "strs": "string"}[self.type]
        unit = "" if self.unit == "-" else f" in {self.unit}"
        rng = "" if self.range is None else f" in [{_fmt(self.range[0])}, {_fmt(self.range[1])}]"
        if self.choices:
            rng = f" one of {list(self.choices)}"
        if self.is_list and not entry:
            return f"{kind}s{unit}{rng}"
        return f"{'an' if kind[0] in 'aeiou' else 'a'} {kind}{unit}{rng}"

    def _scalar(self, v, what: str):
        base = self.type.rstrip("s") if self.is_list else self.type
        given = v

        def bad() -> ValueError:       # the message is built only when it is raised
            return ValueError(f"{what} must be {self._expected(entry=self.is_list)}, "
                              f"got {given!r}")

        if base == "bool":
            if not isinstance(v, bool):
                raise bad()
            return v
        if base == "str":
            if not isinstance(v, str) or (self.choices and v not in self.choices):
                raise bad()
            return v
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise bad()
        if base == "int":
            if isinstance(v, float) and not v.is_integer():
                raise bad()
            v = int(v)
        else:
            v = float(v)
            if math.isnan(v) or (math.isinf(v) and not self.allow_inf):
                raise bad()
        if self.range is not None and not self.range[0] <= v <= self.range[1]:
            raise bad()
        return v


class ParamTable:
    """The parameters of one node, in declaration order.

    Parameters
    ----------
    node : str
        Default node name (the README heading and the YAML file's purpose).
    doc : str
        One paragraph: what the node does, for the README and the YAML header.
    params : sequence of Param
    """

    def __init__(self, node: str, doc: str, params: Sequence[Param]):
        self.node = node
        self.doc = doc
        self.params = tuple(params)
        names = [p.name for p in self.params]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"parameter table '{node}' lists {dup} twice")
        self._by_name = {p.name: p for p in self.params}

    def __iter__(self):
        return iter(self.params)

    def __contains__(self, name: str) -> bool:
        return name in self._by_name

    def __getitem__(self, name: str) -> Param:
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(self.unknown_message(name)) from None

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.params]

    def __add__(self, other: "ParamTable") -> "ParamTable":
        return ParamTable(other.node, other.doc, self.params + other.params)

    def unknown_message(self, name: str) -> str:
        close = [n for n in self.names if _close(n, name)]
        hint = f" (did you mean {close}?)" if close else ""
        return f"unknown parameter '{name}' for {self.node}{hint}; known: {self.names}"

    def defaults(self, bench=None, n_lines: int | None = None) -> dict:
        """Every default, with :class:`PerLine` and :class:`FromBench` resolved
        (``n_lines`` defaults to ``bench.n_lines``)."""
        if n_lines is None and bench is not None:
            n_lines = bench.n_lines
        return {p.name: resolve_default(p, bench, n_lines) for p in self.params}

    def check(self, values: Mapping[str, Any], n_lines: int | None = None) -> dict:
        """Check every value of ``values`` (names of this table only).

        Raises
        ------
        ValueError
            An unknown name (with the close names) or a bad value.
        """
        return {name: self[name].check(v, n_lines) if name in self
                else _raise(self.unknown_message(name)) for name, v in values.items()}

    # ------------------------------------------------------------ documents
    def markdown(self, bench=None) -> str:
        """The README's table of this node's parameters."""
        rows = ["| parameter | type | default | unit | range | description |",
                "| --- | --- | --- | --- | --- | --- |"]
        for p in self.params:
            rng = "" if p.range is None else f"{_fmt(p.range[0])} … {_fmt(p.range[1])}"
            if p.choices:
                rng = " \\| ".join(p.choices)
            flags = " (read-only)" if p.read_only else ""
            rows.append(f"| `{p.name}` | {p.type}{' per line' if p.per_line else ''} | "
                        f"{_default_text(p)} | {p.unit} | {rng} | {p.description}{flags} |")
        return "\n".join(rows)

    def yaml(self, values: Mapping[str, Any] | None = None, *, bench=None, header: str = "",
             n_lines: int | None = None) -> str:
        """A commented ROS params file (``/**: ros__parameters:``).

        Parameters with ``in_yaml`` are written with ``values[name]`` (or the
        default resolved on ``bench``); per-line parameters without a value
        and those without ``in_yaml`` are written commented out, so that the
        file still names them.
        """
        values = dict(values or {})
        if n_lines is None and bench is not None:
            n_lines = bench.n_lines
        lines = [f"# {t}" if t else "#" for t in (header or self.doc).splitlines()]
        lines += ["/**:", "  ros__parameters:"]
        for p in self.params:
            active = p.name in values or (p.in_yaml and not (p.per_line and n_lines is None))
            value = values[p.name] if p.name in values else resolve_default(p, bench, n_lines)
            comment = p.yaml_comment or ("" if p.unit == "-" else p.unit)
            entry = f"{p.name}: {yaml_value(value)}"
            text = f"    {'' if active else '# '}{entry}"
            lines.append(f"{text:<40} # {comment}".rstrip() if comment else text)
        return "\n".join(lines) + "\n"


def resolve_default(p: Param, bench, n_lines):
    d = p.default
    if isinstance(d, FromBench):
        return d.get(bench) if bench is not None else None
    if isinstance(d, PerLine):
        return [d.value] * n_lines if n_lines is not None else [d.value]
    return list(d) if isinstance(d, (list, tuple)) else d


def yaml_value(v) -> str:
    """A value as a YAML 1.1 scalar that PyYAML and the ROS params parser read
    back as the same type (floats keep a dot and a signed exponent)."""
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(yaml_value(x) for x in v) + "]"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isinf(v):
            return ".inf" if v > 0 else "-.inf"
        if v == 0.0 or 1.0e-3 <= abs(v) < 1.0e6:
            return repr(v)
        # shortest digits that read back as the same float, with a dot and a
        # signed exponent: 5.0e+11, 1.0e-20 (PyYAML takes 5e11 for a string)
        mant, exp = np.format_float_scientific(v, unique=True, trim="0").split("e")
        return f"{mant}e{exp[0]}{exp[1:].lstrip('0') or '0'}"
    if isinstance(v, str):
        return repr(v) if v == "" or any(c in v for c in ":#[]{},'\"") else v
    return str(v)


def _fmt(v) -> str:
    if isinstance(v, float):
        return yaml_value(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return repr(v) if isinstance(v, str) else str(v)


def _default_text(p: Param) -> str:
    d = p.default
    if isinstance(d, (PerLine, FromBench)):
        return d.text()
    return f"`{_fmt(d)}`" if d != "" else "''"


def _close(a: str, b: str) -> bool:
    """Names one edit apart, or one containing the other (a typo hint)."""
    if a in b or b in a:
        return True
    if abs(len(a) - len(b)) > 1:
        return False
    import difflib
    return difflib.SequenceMatcher(None, a, b).ratio() > 0.85


def _raise(message: str):
    raise ValueError(message)
