"""
The driver's configuration from its parameter values, with the rules that
tie several parameters together (rclpy-free).

:data:`microflu_fluigent_driver.fluigent_params.TABLE` checks each value on its
own (type, range, one value per line); :class:`DriverConfig` adds what needs
more than one value: distinct, non-negative channel indices, the simulated
instrument specs, ``pressure_min_pa < pressure_max_pa`` with the safe pressure
between them, and the envelope and back-off built from them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Mapping, Sequence

from .safety import Backoff, EnvelopeLimits

SIMULATED_FORMAT = ("expected 'TYPE:SERIAL:VERSION:c1,c2,...' (TYPE a fgt_INSTRUMENT_TYPE name "
                    "such as LineUP or MFCS_EZ, integers elsewhere; config as in the vendor "
                    "manual)")


@dataclass(frozen=True)
class SimulatedInstrument:
    """An instrument the SDK is asked to simulate (``fgt_create_simulated_instr``)."""

    type_name: str
    serial: int
    version: int
    config: tuple[int, ...]


def parse_simulated_instrument(spec: str) -> tuple[str, int, int, list[int]]:
    """
    ``'TYPE:SERIAL:VERSION:c1,c2,...'`` -> (type name, serial, version, config).

    Raises
    ------
    ValueError
        Naming the malformed part and the expected format.

    Examples
    --------
    >>> parse_simulated_instrument("MFCS_EZ:12:0:4,0")
    ('MFCS_EZ', 12, 0, [4, 0])

    """
    parts = str(spec).split(":")
    if len(parts) != 4 or not parts[0]:
        raise ValueError(f"simulated instrument '{spec}': {SIMULATED_FORMAT}")
    try:
        serial, version = int(parts[1]), int(parts[2])
        config = [int(c) for c in parts[3].split(",") if c.strip()] if parts[3].strip() else []
    except ValueError:
        raise ValueError(f"simulated instrument '{spec}': {SIMULATED_FORMAT}") from None
    if not 0 < serial < 65536 or not 0 <= version < 65536:
        raise ValueError(f"simulated instrument '{spec}': serial must be in [1, 65535] and "
                         f"version in [0, 65535]")
    return parts[0], serial, version, config


def check_channels(name: str, values: Sequence[int], lines: Sequence[str]) -> tuple[int, ...]:
    """
    One distinct, non-negative SDK channel index per line.

    Raises
    ------
    ValueError
        Naming the parameter, what it holds and what is expected.

    """
    vals = list(values)
    if len(vals) != len(lines):
        raise ValueError(f"parameter '{name}' has {len(vals)} entries, expected {len(lines)} "
                         f"(one SDK channel index per line {list(lines)})")
    if any(int(v) < 0 for v in vals):
        raise ValueError(f"parameter '{name}' has negative channel indices {vals}")
    if len(set(vals)) != len(vals):
        raise ValueError(f"parameter '{name}' lists a channel twice: {vals}")
    return tuple(int(v) for v in vals)


@dataclass(frozen=True)
class DriverConfig:
    """
    Everything the driver core needs, checked.

    Attributes
    ----------
    line_names : tuple of str
        The bench's lines, in order.
    pressure_channels, sensor_channels : tuple of int
        SDK channel index per line.
    instrument_serials : tuple of int
        Instruments to initialise, in this order (empty: every one found).
    simulated : tuple of SimulatedInstrument
    sensor_rate_hz : float
    limits : EnvelopeLimits
        The envelope asked for; the instruments' own ranges may narrow it.
    reconnect_initial_s, reconnect_max_s : float
        Back-off between reconnect attempts (``max`` at least ``initial``).

    """

    line_names: tuple[str, ...]
    pressure_channels: tuple[int, ...]
    sensor_channels: tuple[int, ...]
    instrument_serials: tuple[int, ...]
    simulated: tuple[SimulatedInstrument, ...]
    sensor_rate_hz: float
    limits: EnvelopeLimits
    reconnect_initial_s: float
    reconnect_max_s: float

    @classmethod
    def from_values(cls, values: Mapping, line_names: Sequence[str]) -> "DriverConfig":
        """
        Build from the table's checked values (``TABLE.check`` output).

        Raises
        ------
        ValueError
            A rule across parameters is broken; the message names them.

        """
        lines = tuple(line_names)
        pressure = check_channels("pressure_channels", values["pressure_channels"], lines)
        sensor = check_channels("sensor_channels", values["sensor_channels"], lines)
        simulated = tuple(SimulatedInstrument(t, s, v, tuple(c)) for t, s, v, c in
                          map(parse_simulated_instrument, values["simulated_instruments"]))
        lo, hi = values["pressure_min_pa"], values["pressure_max_pa"]
        safe = values["safe_pressure_pa"]
        if lo >= hi:
            raise ValueError(f"pressure_min_pa ({lo}) must be below pressure_max_pa ({hi})")
        if not lo <= safe <= hi:
            raise ValueError(f"safe_pressure_pa ({safe}) must lie in [pressure_min_pa, "
                             f"pressure_max_pa] = [{lo}, {hi}]")
        rate_hz = values["sensor_rate_hz"]
        limits = EnvelopeLimits(lo, hi, values["pressure_rate_max_pa_s"], safe,
                                values["watchdog_timeout_s"],
                                max_step_s=max(0.25, 2.5 / rate_hz))
        initial = values["reconnect_initial_s"]
        return cls(lines, pressure, sensor, tuple(int(s) for s in values["instrument_serials"]),
                   simulated, rate_hz, limits, initial,
                   max(values["reconnect_max_s"], initial))

    @property
    def n_lines(self) -> int:
        return len(self.line_names)

    @property
    def safe_pressure_pa(self) -> float:
        return self.limits.safe_pressure_pa

    def backoff(self) -> Backoff:
        """A fresh reconnect back-off."""
        return Backoff(self.reconnect_initial_s, self.reconnect_max_s)


def with_tuning(limits: EnvelopeLimits, values: Mapping, n: int) -> EnvelopeLimits:
    """
    ``limits`` with the live-settable parameters of ``values`` applied
    (``pressure_rate_max_pa_s``, ``watchdog_timeout_s``; others are ignored),
    checked for ``n`` channels.

    Raises
    ------
    ValueError
        The envelope refuses the result (see :meth:`EnvelopeLimits.check`).

    """
    if "pressure_rate_max_pa_s" in values:
        limits = replace(limits, rate_max_pa_s=float(values["pressure_rate_max_pa_s"]))
    if "watchdog_timeout_s" in values:
        limits = replace(limits, watchdog_timeout_s=float(values["watchdog_timeout_s"]))
    return limits.check(n)
