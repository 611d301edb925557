"""
The bench file: physical description of a microfluidic rig.

The bench file (``config/bench.yaml``) lists the fluid, the air supply, one
entry per inlet line (reservoir -> tubing with flow meter -> chip inlet), the
chip's rectangular channels, one pressure-regulator model per line and the
operating limits.  Everything is SI, pressures are gauge unless the key says
absolute.  Nothing here assumes three lines: the number of lines is the length
of ``lines`` and every per-line list must have that length.

``load_bench`` validates the whole file before returning anything, and every
error names the offending key (``lines[1].radius``) and says what is expected,
so a bad file never starts a node half-way.

The bench file holds physics and hard limits only.  Tuning (the controller's
and the filter's, the PI gains) lives in the nodes' parameter tables and
params files; an older file's ``controller`` and ``pi_baseline`` sections are
not read, with a :class:`BenchWarning` that says where they went.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence


from microflu_common.checks import read_yaml, yaml_number


class BenchError(ValueError):
    """A bench file that cannot describe a rig; the message names the key."""


@dataclass(frozen=True)
class Fluid:
    density_kg_m3: float
    viscosity_pa_s: float
    bulk_modulus_pa: float


@dataclass(frozen=True)
class Air:
    gas_constant_j_kg_k: float
    temperature_k: float
    gamma: float
    p_atm_pa_abs: float
    duct_area_m2: float


@dataclass(frozen=True)
class Channel:
    """Rectangular chip channel, ``height <= width``."""

    height_m: float
    width_m: float
    length_m: float

    @property
    def volume_m3(self) -> float:
        return self.height_m * self.width_m * self.length_m

    @property
    def area_m2(self) -> float:
        return self.height_m * self.width_m


@dataclass(frozen=True)
class Line:
    """Circular tubing from a reservoir to a chip inlet, flow meter included."""

    name: str
    radius_m: float
    length_m: float
    flowmeter_volume_m3: float
    reservoir_air_volume_m3: float
    flowmeter_resistance_pa_s_m3: float = 0.0
    flowmeter_inertance_pa_s2_m3: float = 0.0

    @property
    def area_m2(self) -> float:
        return math.pi * self.radius_m**2

    @property
    def volume_m3(self) -> float:
        return self.area_m2 * self.length_m


@dataclass(frozen=True)
class Limits:
    pressure_max_pa: float
    pressure_min_pa: float
    pressure_rate_max_pa_s: float


#: sections an older bench file may carry that are tuning, not physics: they
#: are not read (one warning each); the parameters that replace them
TUNING_SECTIONS = {
    "controller": "the mpc_node / kalman_node parameters sample_time_s, horizon, alpha, "
                  "beta, r_diag_m6_s2 (config/mpc.yaml, config/kalman.yaml)",
    "pi_baseline": "the pi_node parameters kp_pa_s_m3 and ki_pa_m3 (config/pi.yaml)",
}


class BenchWarning(UserWarning):
    """A bench file section that is read no more (see ``TUNING_SECTIONS``)."""


@dataclass(frozen=True)
class Bench:
    """
    A validated bench.  ``regulators[i]`` are the coefficients
    ``(c1, ..., cn)`` of ``u = P + c1 P' + ... + cn P^(n)`` for line ``i``.
    """

    fluid: Fluid
    air: Air
    lines: tuple[Line, ...]
    inlets: tuple[Channel, ...]
    outlet: Channel
    regulators: tuple[tuple[float, ...], ...]
    flowmeter_noise_std_m3_s: float
    limits: Limits
    source: str = "<dict>"
    ignored_sections: tuple[str, ...] = ()
    #: std of the regulator pressure read-back (``flow_rates.effort``), Pa;
    #: optional section ``pressure_sensor: {noise_std: ...}``, 0 when absent
    pressure_noise_std_pa: float = 0.0

    @property
    def n_lines(self) -> int:
        return len(self.lines)

    @property
    def line_names(self) -> list[str]:
        return [line.name for line in self.lines]

    @property
    def regulator_orders(self) -> list[int]:
        return [len(c) for c in self.regulators]


def _number(node: Mapping[str, Any], key: str, where: str, *, positive: bool = True,
            allow_zero: bool = False, default: float | None = None) -> float:
    path = f"{where}.{key}" if where else key
    if key not in node:
        if default is not None:
            return float(default)
        raise BenchError(f"missing key '{path}' (expected a number)")
    value = yaml_number(node[key], path, error=BenchError)
    if positive:
        if value < 0 or (value == 0 and not allow_zero):
            want = ">= 0" if allow_zero else "> 0"
            raise BenchError(f"'{path}' must be {want}, got {value}")
    return value


def _mapping(node: Any, key: str, where: str = "") -> Mapping[str, Any]:
    path = f"{where}.{key}" if where else key
    if not isinstance(node, Mapping) or key not in node:
        raise BenchError(f"missing section '{path}'")
    value = node[key]
    if not isinstance(value, Mapping):
        raise BenchError(f"'{path}' must be a mapping, got {type(value).__name__}")
    return value


def _list(node: Mapping[str, Any], key: str, where: str = "") -> Sequence[Any]:
    path = f"{where}.{key}" if where else key
    if key not in node:
        raise BenchError(f"missing list '{path}'")
    value = node[key]
    if not isinstance(value, list) or not value:
        raise BenchError(f"'{path}' must be a non-empty list")
    return value


def _channel(node: Any, where: str) -> Channel:
    if not isinstance(node, Mapping):
        raise BenchError(f"'{where}' must be a mapping with height, width, length")
    ch = Channel(_number(node, "height", where), _number(node, "width", where),
                 _number(node, "length", where))
    if ch.height_m > ch.width_m:
        raise BenchError(
            f"'{where}': height {ch.height_m} > width {ch.width_m}; the rectangular "
            "resistance formula needs h <= w (swap them: the channel is the same)")
    return ch


def bench_from_dict(data: Any, source: str = "<dict>") -> Bench:
    """
    Validate a parsed bench document and build a :class:`Bench`.

    Raises
    ------
    BenchError
        On any missing, non-numeric, non-positive or inconsistent entry; the
        message names the key and what is expected.

    """
    try:
        return _bench_from_dict(data, source)
    except BenchError as exc:
        raise BenchError(f"{source}: {exc}") from None


def _bench_from_dict(data: Any, source: str) -> Bench:
    if not isinstance(data, Mapping):
        raise BenchError("the bench file must be a YAML mapping")
    f = _mapping(data, "fluid")
    fluid = Fluid(_number(f, "density", "fluid"), _number(f, "viscosity", "fluid"),
                  _number(f, "bulk_modulus", "fluid"))
    a = _mapping(data, "air")
    air = Air(_number(a, "gas_constant", "air"), _number(a, "temperature", "air"),
              _number(a, "gamma", "air"), _number(a, "p_atm", "air"),
              _number(a, "duct_area", "air"))
    if air.gamma <= 1.0:
        raise BenchError(f"'air.gamma' must be > 1 (adiabatic index), got {air.gamma}")
    lines = _lines(data)
    n = len(lines)
    chip = _mapping(data, "chip")
    inlet_nodes = _list(chip, "inlets", "chip")
    if len(inlet_nodes) != n:
        raise BenchError(f"'chip.inlets' has {len(inlet_nodes)} entries but 'lines' has "
                         f"{n}: one chip inlet per line is expected")
    inlets = tuple(_channel(c, f"chip.inlets[{i}]") for i, c in enumerate(inlet_nodes))
    if "outlet" not in chip:
        raise BenchError("missing section 'chip.outlet'")
    outlet = _channel(chip["outlet"], "chip.outlet")
    fm = _mapping(data, "flow_meter")
    noise = _number(fm, "noise_std", "flow_meter", allow_zero=True)
    p_noise = 0.0
    if "pressure_sensor" in data:
        p_noise = _number(_mapping(data, "pressure_sensor"), "noise_std", "pressure_sensor",
                          allow_zero=True)
    lim = _mapping(data, "limits")
    limits = Limits(_number(lim, "pressure_max", "limits"),
                    _number(lim, "pressure_min", "limits", allow_zero=True),
                    _number(lim, "pressure_rate_max", "limits"))
    if limits.pressure_min_pa >= limits.pressure_max_pa:
        raise BenchError(f"'limits.pressure_min' ({limits.pressure_min_pa}) must be below "
                         f"'limits.pressure_max' ({limits.pressure_max_pa})")
    ignored = tuple(k for k in TUNING_SECTIONS if k in data)
    for key in ignored:
        warnings.warn(BenchWarning(
            f"{source}: section '{key}' is tuning and is not read from the bench file "
            f"(it holds physics and hard limits only): set {TUNING_SECTIONS[key]}"),
            stacklevel=3)
    return Bench(fluid=fluid, air=air, lines=lines, inlets=inlets, outlet=outlet,
                 regulators=_regulators(data, n), flowmeter_noise_std_m3_s=noise,
                 limits=limits, source=source, ignored_sections=ignored,
                 pressure_noise_std_pa=p_noise)


def _lines(data: Mapping) -> tuple[Line, ...]:
    lines = []
    for i, node in enumerate(_list(data, "lines")):
        where = f"lines[{i}]"
        if not isinstance(node, Mapping):
            raise BenchError(f"'{where}' must be a mapping")
        name = node.get("name", f"line_{i + 1}")
        if not isinstance(name, str) or not name:
            raise BenchError(f"'{where}.name' must be a non-empty string")
        lines.append(Line(
            name=name,
            radius_m=_number(node, "radius", where),
            length_m=_number(node, "length", where),
            flowmeter_volume_m3=_number(node, "flowmeter_volume", where, allow_zero=True),
            reservoir_air_volume_m3=_number(node, "reservoir_air_volume", where),
            flowmeter_resistance_pa_s_m3=_number(
                node, "flowmeter_resistance", where, allow_zero=True, default=0.0),
            flowmeter_inertance_pa_s2_m3=_number(
                node, "flowmeter_inertance", where, allow_zero=True, default=0.0),
        ))
    names = [ln.name for ln in lines]
    if len(set(names)) != len(names):
        raise BenchError(f"'lines' names must be unique, got {names}")
    return tuple(lines)


def _regulators(data: Mapping, n: int) -> tuple[tuple[float, ...], ...]:
    reg_nodes = _list(data, "regulators")
    if len(reg_nodes) != n:
        raise BenchError(f"'regulators' has {len(reg_nodes)} entries but 'lines' has "
                         f"{n}: one regulator model per line is expected")
    regulators = []
    for i, coeffs in enumerate(reg_nodes):
        where = f"regulators[{i}]"
        if not isinstance(coeffs, list) or not coeffs:
            raise BenchError(f"'{where}' has no coefficients: expected a list "
                             "[c1, ..., cn] of u = P + c1 P' + ... + cn P^(n), n >= 1")
        vals = []
        for j, c in enumerate(coeffs):
            if (isinstance(c, bool) or not isinstance(c, (int, float))
                    or not math.isfinite(c) or c < 0):
                raise BenchError(f"'{where}[{j}]' must be a finite number >= 0 "
                                 f"(a coefficient in s^{j + 1}), got {c!r}")
            vals.append(float(c))
        if vals[-1] <= 0:
            raise BenchError(f"'{where}': the highest-order coefficient must be > 0, "
                             f"got {vals[-1]}")
        regulators.append(tuple(vals))
    return tuple(regulators)


def load_bench(path: str | Path) -> Bench:
    """
    Read and validate a bench YAML file.

    Raises
    ------
    BenchError
        If the file is missing, is not YAML, or fails validation.

    """
    return bench_from_dict(read_yaml(path, "bench", BenchError), str(path))
