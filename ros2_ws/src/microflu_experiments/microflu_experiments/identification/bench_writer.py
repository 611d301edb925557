"""
The identified bench file: the previous bench's mapping with the fitted
values put into the same schema, and its YAML text with comments.

How the fitted numbers enter the schema (no new key):

* regulators: ``regulators[i]`` is the fitted ``[c1, ..., cn]`` (the order
  may change);
* the lumped resistance ``R_i`` of line ``i`` (tubing + flow meter + chip
  inlet, what the simplified model uses): every resistive element of the
  line is scaled by ``s_i = R_i / R_i^prev``: the tubing's length, the chip
  inlet's length and, when present, ``flowmeter_resistance``; with them the
  inertances (``flowmeter_inertance`` too), so each line keeps the previous
  file's split between tubing and chip and its time constant ``I/R``, which
  the data at 10 Hz cannot see (``hydraulics.dynamics_identifiability``);
* the outlet resistance: the outlet channel's length is scaled by
  ``R_out / R_out^prev``.

Resistances are linear in length, so ``load_bench`` + ``lumped_elements``
give back the fitted ``R_i`` and ``R_out`` to rounding (tested to 1e-12).
The lengths are *effective* lengths: a change of viscosity or a partly
blocked tube looks the same to the fit and is written the same way.
Sections the bench loader does not read (tuning) are dropped.
"""

from __future__ import annotations

import copy
from typing import Any, Mapping

from microflu_common.params import yaml_value
from microflu_plant.bench import TUNING_SECTIONS, bench_from_dict
from microflu_plant.hydraulics import lumped_elements

_LINE_SCALED = ("length", "flowmeter_resistance", "flowmeter_inertance")


def identified_dict(previous: Mapping[str, Any], regulators, r_line, r_out: float
                    ) -> dict:
    """
    The previous bench mapping with fitted regulators and resistances
    (see the module doc for where they go).

    Parameters
    ----------
    previous : mapping
        A parsed bench file (``bench_from_dict`` must accept it).
    regulators : sequence of sequence of float
        Per line ``[c1..cn]``.
    r_line : sequence of float
        Lumped line + chip-inlet resistance per line (Pa s/m^3).
    r_out : float
        Outlet resistance (Pa s/m^3).

    """
    lb = lumped_elements(bench_from_dict(previous, "<previous bench>"))
    new = {k: copy.deepcopy(v) for k, v in previous.items() if k not in TUNING_SECTIONS}
    new["regulators"] = [[float(c) for c in coeffs] for coeffs in regulators]
    for i, (line, inlet) in enumerate(zip(new["lines"], new["chip"]["inlets"])):
        s = float(r_line[i]) / lb.r_total[i]
        for key in _LINE_SCALED:
            if key in line:
                line[key] = float(line[key]) * s
        inlet["length"] = float(inlet["length"]) * s
    new["chip"]["outlet"]["length"] = float(new["chip"]["outlet"]["length"]) * (
        float(r_out) / lb.r_out)
    return new


def _flow(value: Any) -> str:
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{k}: {_flow(v)}" for k, v in value.items()) + "}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_flow(v) for v in value) + "]"
    return yaml_value(value)


def _with_comment(text: str, comment: str | None) -> str:
    return f"{text}  # {comment}" if comment else text


def _section(key: str, value: Any, comments: Mapping[str, str], indent: str = "") -> list[str]:
    if isinstance(value, Mapping):
        out = [_with_comment(f"{indent}{key}:", comments.get(key))]
        for sub, v in value.items():
            path = f"{key}.{sub}"
            if isinstance(v, list):
                out.append(_with_comment(f"{indent}  {sub}:", comments.get(path)))
                out += [_with_comment(f"{indent}    - {_flow(x)}", comments.get(f"{path}[{j}]"))
                        for j, x in enumerate(v)]
            else:
                out.append(_with_comment(f"{indent}  {sub}: {_flow(v)}", comments.get(path)))
        return out
    if isinstance(value, list):
        out = [_with_comment(f"{indent}{key}:", comments.get(key))]
        out += [_with_comment(f"{indent}  - {_flow(x)}", comments.get(f"{key}[{j}]"))
                for j, x in enumerate(value)]
        return out
    return [_with_comment(f"{indent}{key}: {_flow(value)}", comments.get(key))]


def bench_yaml(doc: Mapping[str, Any], header: list[str], comments: Mapping[str, str]) -> str:
    """
    YAML text of a bench mapping (YAML 1.1-safe floats, ``2.5e+9``) with
    ``header`` lines first and ``comments[path]`` after the line of ``path``
    (``'lines[0]'``, ``'chip.outlet'``, ``'regulators[2]'``, ``'fluid'``...).
    """
    lines = [f"# {h}" if h else "#" for h in header]
    for key, value in doc.items():
        lines += _section(key, value, comments)
    return "\n".join(lines) + "\n"
