"""The one place that talks to the vendor's ``Fluigent.SDK`` (and the unit edge).

Everything above this module is SI (Pa gauge, m^3/s); everything below it is
the SDK's world: pressures in mbar, flows in ul/min, float32 values, error codes
returned (and logged by the SDK) instead of raised, NaN when a channel does not
answer, a 16-bit millisecond hardware counter.  The SDK is imported lazily by
:func:`load_sdk`, so tests substitute a fake ``Fluigent.SDK`` with the same
signatures by putting it first on ``sys.path``.

Real wrapper used as reference: GitHub Fluigent/fgt-SDK, ``Python/Fluigent/SDK``
(version 23.0.0): ``fgt_get_pressure(i, include_timestamp, get_error)`` and
``fgt_get_sensorValue(...)`` return ``(error, value, timestamp)`` with
``get_error=True, include_timestamp=True``; setters return an ``fgt_ERROR``;
``fgt_set_sensorRegulation(sensor_index, pressure_index, setpoint)`` starts
(or retargets) the instrument's own flow loop, setpoint in the sensor's unit
(ul/min), within the programmed ``fgt_set_pressureLimit``; an
``fgt_set_pressure`` on that pressure channel stops it.
"""

from __future__ import annotations

import importlib
import math
import sys
from dataclasses import dataclass
from typing import Any, NamedTuple, Sequence

# ----------------------------------------------------------------- units
#: 1 mbar = 100 Pa
PA_PER_MBAR = 100.0
#: 1 ul/min = 1e-9 m^3 / 60 s
from microflu_common.units import M3_S_PER_UL_MIN  # noqa: E402

#: the units the driver puts the session in (the SDK defaults)
PRESSURE_UNIT = "mbar"
FLOW_UNIT = "\u00b5l/min"


def pa_to_mbar(p_pa: float) -> float:
    """Pa (gauge) -> mbar (gauge)."""
    return p_pa / PA_PER_MBAR


def mbar_to_pa(p_mbar: float) -> float:
    """mbar (gauge) -> Pa (gauge)."""
    return p_mbar * PA_PER_MBAR


def ul_min_to_m3_s(q_ul_min: float) -> float:
    """ul/min -> m^3/s."""
    return q_ul_min * M3_S_PER_UL_MIN


def m3_s_to_ul_min(q_m3_s: float) -> float:
    """m^3/s -> ul/min."""
    return q_m3_s / M3_S_PER_UL_MIN


def _is_ul_min(unit: str) -> bool:
    u = unit.strip().lower().replace("\u00b5", "u").replace("\u03bc", "u")
    return u in ("ul/min", "microliter/minute", "ulpermin")


# ----------------------------------------------------------------- errors
#: fgt_ERROR codes the driver acts on (values of the SDK's enum)
OK = 0
USB_ERROR = 1
#: fgt_ERROR names by code, used when the SDK cannot name a code itself
ERROR_NAMES = ("OK", "USB_error", "Wrong_command", "No_module_at_index", "Wrong_module",
               "Module_is_sleep", "Master_error", "Failed_init_all_instr", "Wrong_parameter",
               "Overpressure", "Underpressure", "No_instr_found", "No_modules_found",
               "No_pressure_controller_found", "Calibrating", "Dll_dependency_error",
               "Processing")

INSTALL_HELP = (
    "the Fluigent SDK (Python package 'Fluigent.SDK') is not importable by {python}. "
    "It is not on PyPI (the 'fluigent-sdk' name there is an empty placeholder): download "
    "the Python package zip (fluigent_sdk-<version>.zip) from "
    "https://github.com/Fluigent/fgt-SDK/releases and install it into this environment with "
    "`{python} -m pip install 'setuptools<81' fluigent_sdk-<version>.zip` (version 23.0.0 "
    "imports pkg_resources, which setuptools 81 removed and Python 3.12 no longer ships). "
    "On Linux also install the udev rule for the instruments (see the README)."
)


class SdkNotInstalled(ValueError):
    """``Fluigent.SDK`` cannot be imported; the message says how to install it."""


def load_sdk(module_name: str = "Fluigent.SDK") -> Any:
    """Import the vendor SDK or raise :class:`SdkNotInstalled` with install steps."""
    try:
        return importlib.import_module(module_name)
    except (ImportError, OSError, NotImplementedError) as exc:
        # ImportError: not installed or pkg_resources missing; OSError: the
        # native library does not load; NotImplementedError: unsupported platform
        raise SdkNotInstalled(INSTALL_HELP.format(python=sys.executable)
                              + f" (import failed: {type(exc).__name__}: {exc})") from exc


class Reading(NamedTuple):
    """One SDK read, converted to SI: ``value`` is NaN unless ``code`` is OK
    and the SDK gave a finite number."""

    code: int
    value: float
    counter_ms: int


@dataclass(frozen=True)
class ChannelInfo:
    """A pressure or sensor channel as the SDK lists it."""

    index: int
    index_id: int
    controller_sn: int
    instrument: str
    sensor_type: str = ""

    def describe(self) -> str:
        kind = f" {self.sensor_type}" if self.sensor_type else ""
        return f"#{self.index} ({self.instrument} SN {self.controller_sn}{kind})"


class FluigentAdapter:
    """A thin, SI-unit view of one SDK session.

    Parameters
    ----------
    sdk : module, optional
        The ``Fluigent.SDK`` module; default: :func:`load_sdk`.

    Notes
    -----
    No method raises on an SDK error: codes are returned as ints, values as
    NaN, exactly as the SDK does, so the caller decides.  Python exceptions
    from the SDK itself (a bug, a crashed native call) do propagate.
    """

    def __init__(self, sdk: Any | None = None):
        self.sdk = sdk if sdk is not None else load_sdk()

    # ------------------------------------------------------------ helpers
    def error_name(self, code: int) -> str:
        """The SDK's name of an error code (``'USB_error'`` ...)."""
        try:
            return str(self.sdk.fgt_ERROR(int(code)))
        except Exception:  # noqa: BLE001 - an unknown code is still reported
            return ERROR_NAMES[code] if 0 <= code < len(ERROR_NAMES) else f"error_{code}"

    def instrument_type(self, name: str) -> Any:
        """``fgt_INSTRUMENT_TYPE`` member by name, e.g. ``'LineUP'``."""
        member = getattr(self.sdk.fgt_INSTRUMENT_TYPE, name, None)
        if not isinstance(member, self.sdk.fgt_INSTRUMENT_TYPE):
            names = [str(v) for v in self.sdk.fgt_INSTRUMENT_TYPE.get_values()]
            raise ValueError(f"unknown Fluigent instrument type '{name}', expected one of "
                             f"{names}")
        return member

    @staticmethod
    def _finite(x) -> float:
        v = float(x)
        return v if math.isfinite(v) else math.nan

    # ------------------------------------------------------------ session
    def create_simulated(self, type_name: str, serial: int, version: int,
                         config: Sequence[int]) -> int:
        # a plain int: the native call takes the enum's integer value
        return int(self.sdk.fgt_create_simulated_instr(int(self.instrument_type(type_name)),
                                                       int(serial), int(version),
                                                       [int(c) for c in config]))

    def detect(self) -> list[tuple[int, str]]:
        """(serial, type name) of each connected instrument."""
        serials, types = self.sdk.fgt_detect()
        return [(int(s), str(t)) for s, t in zip(serials, types)]

    def init(self, serials: Sequence[int] | None) -> int:
        return int(self.sdk.fgt_init(None if serials is None else [int(s) for s in serials]))

    def close(self) -> int:
        return int(self.sdk.fgt_close())

    def pressure_channels(self) -> tuple[int, list[ChannelInfo]]:
        code, infos = self.sdk.fgt_get_pressureChannelsInfo(get_error=True)
        return int(code), [ChannelInfo(int(c.index), int(c.indexID), int(c.ControllerSN),
                                       str(c.InstrType)) for c in infos]

    def sensor_channels(self) -> tuple[int, list[ChannelInfo]]:
        code, infos, types = self.sdk.fgt_get_sensorChannelsInfo(get_error=True)
        return int(code), [ChannelInfo(int(c.index), int(c.indexID), int(c.ControllerSN),
                                       str(c.InstrType), str(t))
                           for c, t in zip(infos, types)]

    def use_edge_units(self, pressure_indices: Sequence[int],
                       sensor_indices: Sequence[int]) -> list[str]:
        """Put the session in mbar and the sensors in ul/min, and read them back.

        Returns a list of problems (empty when every channel uses the units
        this module converts from).
        """
        problems = []
        code = int(self.sdk.fgt_set_sessionPressureUnit(PRESSURE_UNIT))
        if code != OK:
            problems.append(f"fgt_set_sessionPressureUnit('{PRESSURE_UNIT}'): "
                            f"{self.error_name(code)}")
        for i in pressure_indices:
            code, unit = self.sdk.fgt_get_pressureUnit(int(i), get_error=True)
            if int(code) != OK or str(unit).strip().lower() != PRESSURE_UNIT:
                problems.append(f"pressure channel {i} reports unit '{unit}' "
                                f"({self.error_name(int(code))}), expected '{PRESSURE_UNIT}'")
        for i in sensor_indices:
            code = int(self.sdk.fgt_set_sensorUnit(int(i), FLOW_UNIT))
            code2, unit = self.sdk.fgt_get_sensorUnit(int(i), get_error=True)
            if code != OK or int(code2) != OK or not _is_ul_min(str(unit)):
                problems.append(f"sensor channel {i} reports unit '{unit}' "
                                f"({self.error_name(code or int(code2))}), expected ul/min "
                                f"(is it a flow unit?)")
        return problems

    # ------------------------------------------------------------ pressure
    def pressure_range_pa(self, index: int) -> tuple[int, float, float]:
        code, lo, hi = self.sdk.fgt_get_pressureRange(int(index), get_error=True)
        return int(code), mbar_to_pa(self._finite(lo)), mbar_to_pa(self._finite(hi))

    def set_pressure_limit_pa(self, index: int, p_min_pa: float, p_max_pa: float) -> int:
        return int(self.sdk.fgt_set_pressureLimit(int(index), pa_to_mbar(p_min_pa),
                                                  pa_to_mbar(p_max_pa)))

    def set_pressure_pa(self, index: int, p_pa: float) -> int:
        return int(self.sdk.fgt_set_pressure(int(index), pa_to_mbar(float(p_pa))))

    def read_pressure_pa(self, index: int) -> Reading:
        code, value, stamp = self.sdk.fgt_get_pressure(int(index), include_timestamp=True,
                                                       get_error=True)
        code = int(code)
        v = mbar_to_pa(self._finite(value)) if code == OK else math.nan
        return Reading(code, v, int(stamp))

    # ------------------------------------------------------------ flow
    def read_flow_m3_s(self, index: int) -> Reading:
        code, value, stamp = self.sdk.fgt_get_sensorValue(int(index), include_timestamp=True,
                                                          get_error=True)
        code = int(code)
        v = ul_min_to_m3_s(self._finite(value)) if code == OK else math.nan
        return Reading(code, v, int(stamp))

    def sensor_range_m3_s(self, index: int) -> tuple[int, float, float]:
        """``fgt_get_sensorRange``: (code, lowest, highest) flow the unit measures."""
        code, lo, hi = self.sdk.fgt_get_sensorRange(int(index), get_error=True)
        return int(code), ul_min_to_m3_s(self._finite(lo)), ul_min_to_m3_s(self._finite(hi))

    def set_flow_regulation_m3_s(self, sensor_index: int, pressure_index: int,
                                 q_m3_s: float) -> int:
        """``fgt_set_sensorRegulation``: the instrument regulates pressure channel
        ``pressure_index`` so that sensor ``sensor_index`` reads ``q_m3_s``."""
        return int(self.sdk.fgt_set_sensorRegulation(int(sensor_index), int(pressure_index),
                                                     m3_s_to_ul_min(float(q_m3_s))))
