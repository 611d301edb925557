"""Fake ``Fluigent.SDK`` for tests: the public surface of the vendor's Python
wrapper (fgt-SDK 23.0.0), backed by ``_rig.Rig`` instead of the native library.

Conventions kept from the real wrapper:

* every function returns the error code as an ``fgt_ERROR`` (setters), or the
  value(s) and, with ``get_error=True``, the code first; a non-zero code is
  logged with ``logging.warning``, never raised;
* reads without an instrument give NaN;
* pressures in the session unit (default ``"mbar"``), flows in the sensor
  unit (default ``"µl/min"``), values rounded to float32 (``c_float``);
* ``include_timestamp=True`` adds the 16-bit millisecond hardware counter;
* one session per process, created on first use if ``fgt_init`` was not called.

``fake_rig`` is the test's handle on the fake hardware (faults, plant, journal).
"""

from __future__ import annotations

import math

from . import _rig
from ._rig import RIG as fake_rig  # noqa: F401  (the tests' handle)

__version__ = "23.0.0"
IS_FAKE = True


# ----------------------------------------------------------------- enums
class fgt_ENUM:
    """An int-like enum value whose str() is its name (as the wrapper's)."""

    _names: dict[int, str] = {}

    def __init__(self, value):
        value = int(value)
        if value not in self._names:
            raise ValueError(f"Invalid enum value {value}")
        self._value = value

    def __int__(self):
        return self._value

    def __index__(self):
        return self._value

    def __str__(self):
        return self._names[self._value]

    def __repr__(self):
        return f"{type(self).__name__}: {self._value} ({self})"

    def __eq__(self, other):
        if isinstance(other, int):
            return self._value == other
        return type(self) is type(other) and self._value == other._value

    def __hash__(self):
        return hash(self._value)


def _enum(name: str, *members: str) -> type:
    cls = type(name, (fgt_ENUM,), {"_names": dict(enumerate(members))})
    for value, member in enumerate(members):
        setattr(cls, member, cls(value))
    cls.get_values = staticmethod(lambda: [cls(v) for v in range(len(members))])
    return cls


fgt_ERROR = _enum("fgt_ERROR", "OK", "USB_error", "Wrong_command", "No_module_at_index",
                  "Wrong_module", "Module_is_sleep", "Master_error", "Failed_init_all_instr",
                  "Wrong_parameter", "Overpressure", "Underpressure", "No_instr_found",
                  "No_modules_found", "No_pressure_controller_found", "Calibrating",
                  "Dll_dependency_error", "Processing")
fgt_INSTRUMENT_TYPE = _enum("fgt_INSTRUMENT_TYPE", *_rig.INSTRUMENT_TYPES)
fgt_SENSOR_TYPE = _enum("fgt_SENSOR_TYPE", "NONE", "Flow_XS_single", "Flow_S_single",
                        "Flow_S_dual", "Flow_M_single", "Flow_M_dual", "Flow_L_single",
                        "Flow_L_dual", "Flow_XL_single", "Pressure_S", "Pressure_M",
                        "Pressure_XL", "Flow_M_plus_dual", "Flow_L_plus_dual", "Flow_L_CFU",
                        "Flow_L_NIFS")
fgt_POWER = _enum("fgt_POWER", "POWER_OFF", "POWER_ON", "SLEEP")
fgt_TTL_MODE = _enum("fgt_TTL_MODE", "DETECT_RISING_EDGE", "DETECT_FALLING_EDGE",
                     "OUTPUT_PULSE_LOW", "OUTPUT_PULSE_HIGH")
fgt_SENSOR_CALIBRATION = _enum("fgt_SENSOR_CALIBRATION", "NONE", "H2O", "IPA", "HFE", "FC40",
                               "OIL")
fgt_VALVE_TYPE = _enum("fgt_VALVE_TYPE", "NONE", "MSwitch", "TwoSwitch", "LSwitch", "PSwitch")
fgt_SWITCH_DIRECTION = _enum("fgt_SWITCH_DIRECTION", "Shortest", "Anticlockwise", "Clockwise")


# ----------------------------------------------------------------- structures
class fgt_CHANNEL_INFO:
    """Pressure or sensor channel identification (read-only properties)."""

    def __init__(self, ch):
        self._v = (ch.instrument.serial, ch.instrument.version, 0, ch.position, ch.index,
                   ch.index_id, fgt_INSTRUMENT_TYPE(ch.instrument.type))

    ControllerSN = property(lambda self: self._v[0])
    firmware = property(lambda self: self._v[1])
    DeviceSN = property(lambda self: self._v[2])
    position = property(lambda self: self._v[3])
    index = property(lambda self: self._v[4])
    indexID = property(lambda self: self._v[5])
    InstrType = property(lambda self: self._v[6])

    def __int__(self):
        return self.indexID

    def __repr__(self):
        return (f"fgt_CHANNEL_INFO(ControllerSN={self.ControllerSN}, index={self.index}, "
                f"indexID={self.indexID}, InstrType={self.InstrType})")


class fgt_CONTROLLER_INFO:
    def __init__(self, instr, k):
        self._v = (instr.serial, instr.version, k, fgt_INSTRUMENT_TYPE(instr.type))

    SN = property(lambda self: self._v[0])
    Firmware = property(lambda self: self._v[1])
    index = property(lambda self: self._v[2])
    InstrType = property(lambda self: self._v[3])

    def __int__(self):
        return self.index


_get_error = False
_NAN = math.nan


def _code(function: str, what: str, index, code: int) -> fgt_ERROR:
    err = fgt_ERROR(code)
    _rig.warn(function, what, index, code, str(err))
    return err


def _fault(function, index):
    return fake_rig.fault_for(function, None if index is None else int(index))


# ----------------------------------------------------------------- init / close
def fgt_init(instruments=None):
    """Initialise the session with every detected instrument or the listed serials."""
    fake_rig.fault_for("fgt_init", None)
    serials = None if instruments is None else [int(s) for s in instruments]
    return _code("fgt_init", "", "", fake_rig.init(serials))


def fgt_close():
    fake_rig.fault_for("fgt_close", None)
    return _code("fgt_close", "", "", fake_rig.close())


def fgt_detect():
    """Serial numbers and types of the connected instruments (no error code)."""
    fake_rig.fault_for("fgt_detect", None)
    found = fake_rig.detect()
    fake_rig.log_event("fgt_detect", found=[i.serial for i in found])
    return [i.serial for i in found], [fgt_INSTRUMENT_TYPE(i.type) for i in found]


def fgt_create_simulated_instr(instr_type, serial, version, config):
    """Plug a simulated instrument (this fake reads config as [n_pressure, n_sensor])."""
    fake_rig.fault_for("fgt_create_simulated_instr", None)
    config = list(config)
    if len(config) != 2 or int(instr_type) not in range(1, len(_rig.INSTRUMENT_TYPES)):
        return _code("fgt_create_simulated_instr", "", "", _rig.WRONG_PARAMETER)
    fake_rig.add_instrument(_rig.INSTRUMENT_TYPES[int(instr_type)], int(serial),
                            pressure_channels=int(config[0]), sensor_channels=int(config[1]),
                            version=int(version), simulated=True)
    fake_rig.log_event("fgt_create_simulated_instr", type=int(instr_type), serial=int(serial))
    return fgt_ERROR(_rig.OK)


def fgt_remove_simulated_instr(instr_type, serial):
    """Like unplugging the simulated instrument."""
    fake_rig.fault_for("fgt_remove_simulated_instr", None)
    for instr in fake_rig.instruments:
        if instr.simulated and instr.serial == int(serial) and instr.type == int(instr_type):
            instr.plugged = False
            fake_rig.instruments.remove(instr)
            return fgt_ERROR(_rig.OK)
    return _code("fgt_remove_simulated_instr", "", "", _rig.WRONG_PARAMETER)


# ----------------------------------------------------------------- channel info
def fgt_get_controllersInfo(get_error=_get_error):
    fake_rig.ensure_session()
    infos = [fgt_CONTROLLER_INFO(i, k) for k, i in enumerate(fake_rig.session or [])]
    err = fgt_ERROR(_rig.OK)
    return (err, infos) if get_error else infos


def fgt_get_pressureChannelCount(get_error=_get_error):
    fake_rig.ensure_session()
    err, n = fgt_ERROR(_rig.OK), len(fake_rig.pressure_channels)
    return (err, n) if get_error else n


def fgt_get_sensorChannelCount(get_error=_get_error):
    fake_rig.ensure_session()
    err, n = fgt_ERROR(_rig.OK), len(fake_rig.sensor_channels)
    return (err, n) if get_error else n


def fgt_get_pressureChannelsInfo(get_error=_get_error):
    fake_rig.ensure_session()
    infos = [fgt_CHANNEL_INFO(ch) for ch in fake_rig.pressure_channels]
    err = fgt_ERROR(_rig.OK)
    return (err, infos) if get_error else infos


def fgt_get_sensorChannelsInfo(get_error=_get_error):
    fake_rig.ensure_session()
    infos = [fgt_CHANNEL_INFO(ch) for ch in fake_rig.sensor_channels]
    types = [fgt_SENSOR_TYPE(ch.sensor_type) for ch in fake_rig.sensor_channels]
    err = fgt_ERROR(_rig.OK)
    return (err, infos, types) if get_error else (infos, types)


# ----------------------------------------------------------------- units
def fgt_set_sessionPressureUnit(unit):
    fake_rig.ensure_session()
    if _rig._norm_unit(unit) not in _rig.PRESSURE_UNITS:
        return _code("fgt_set_sessionPressureUnit", "", "", _rig.WRONG_PARAMETER)
    fake_rig.session_unit = unit
    for ch in fake_rig.pressure_channels:
        ch.unit = unit
    return fgt_ERROR(_rig.OK)


def fgt_set_pressureUnit(pressure_index, unit):
    ch, code = fake_rig.pressure(pressure_index)
    if code == _rig.OK and _rig._norm_unit(unit) not in _rig.PRESSURE_UNITS:
        code = _rig.WRONG_PARAMETER
    if code == _rig.OK:
        ch.unit = unit
    return _code("fgt_set_pressureUnit", "pressure channel", pressure_index, code)


def fgt_get_pressureUnit(pressure_index, get_error=_get_error):
    ch, code = fake_rig.pressure(pressure_index)
    unit = ch.unit if ch is not None else ""
    err = _code("fgt_get_pressureUnit", "pressure channel", pressure_index, code)
    return (err, unit) if get_error else unit


def fgt_set_sensorUnit(sensor_index, unit):
    ch, code = fake_rig.sensor(sensor_index)
    if code == _rig.OK and _rig._norm_unit(unit) not in _rig.FLOW_UNITS:
        code = _rig.WRONG_PARAMETER
    if code == _rig.OK:
        ch.unit = unit
    return _code("fgt_set_sensorUnit", "sensor channel", sensor_index, code)


def fgt_get_sensorUnit(sensor_index, get_error=_get_error):
    ch, code = fake_rig.sensor(sensor_index)
    unit = ("\u00b5" + ch.unit[1:] if ch.unit.startswith("u") else ch.unit) if ch else ""
    err = _code("fgt_get_sensorUnit", "sensor channel", sensor_index, code)
    return (err, unit) if get_error else unit


def _p_per_mbar(ch) -> float:
    return _rig.PRESSURE_UNITS[_rig._norm_unit(ch.unit)]


def _q_per_ul_min(ch) -> float:
    return _rig.FLOW_UNITS[_rig._norm_unit(ch.unit)]


# ----------------------------------------------------------------- pressure
def fgt_set_pressure(pressure_index, pressure):
    """Pressure order in the channel's unit; clamped to the programmed limits."""
    fault = _fault("fgt_set_pressure", pressure_index)
    ch, code = fake_rig.pressure(pressure_index)
    value = _rig._f32(pressure)
    if code == _rig.OK and fault is not None:
        code = fault.code
    if code == _rig.OK:
        fake_rig.before_set()
        ch.regulation = None            # a pressure order stops the flow loop
        mbar = value / _p_per_mbar(ch)
        instr = ch.instrument
        if not (instr.pressure_min_mbar <= mbar <= instr.pressure_max_mbar) or math.isnan(mbar):
            code = _rig.WRONG_PARAMETER
        if not math.isnan(mbar):
            mbar = min(max(mbar, instr.pressure_min_mbar, ch.limit_lo_mbar),
                       instr.pressure_max_mbar, ch.limit_hi_mbar)
            ch.set_mbar = _rig._f32(mbar)
            if ch.set_mbar != 0.0 and fake_rig.first_nonzero_set is None:
                fake_rig.first_nonzero_set = fake_rig.clock()
    fake_rig.log_event("fgt_set_pressure", index=int(pressure_index), value=value, code=code)
    return _code("fgt_set_pressure", "pressure channel", pressure_index, code)


def _read(function, what, index, channel, reading, include_timestamp, get_error):
    """A read as the wrapper returns it: ``reading(channel, sample)`` in the
    channel's unit, NaN on any error, the hardware counter of the sample."""
    fault = _fault(function, index)
    ch, code = channel(index)
    value, stamp = _NAN, 0
    if code == _rig.OK:
        s = fake_rig.current_sample()
        value = _rig._f32(reading(ch, s))
        stamp = fake_rig.counter_ms(s.t)
        if fault is not None:
            code = fault.code
            if fault.kind == "nan" or code != _rig.OK:
                value = _NAN
    err = _code(function, what, index, code)
    if include_timestamp:
        return (err, value, stamp) if get_error else (value, stamp)
    return (err, value) if get_error else value


def fgt_get_pressure(pressure_index, include_timestamp=False, get_error=_get_error):
    """Measured pressure (channel unit) [, 16-bit ms counter]."""
    return _read("fgt_get_pressure", "pressure channel", pressure_index, fake_rig.pressure,
                 lambda ch, s: s.pressures_mbar.get(ch.index, _NAN) * _p_per_mbar(ch),
                 include_timestamp, get_error)


def _range(function, what, index, channel, bounds, get_error):
    """A channel's range as the wrapper returns it: ``bounds(channel)``, NaN on error."""
    ch, code = channel(index)
    lo, hi = bounds(ch) if code == _rig.OK else (_NAN, _NAN)
    err = _code(function, what, index, code)
    return (err, lo, hi) if get_error else (lo, hi)


def fgt_get_pressureRange(pressure_index, get_error=_get_error):
    return _range("fgt_get_pressureRange", "pressure channel", pressure_index,
                  fake_rig.pressure,
                  lambda ch: (_rig._f32(ch.instrument.pressure_min_mbar * _p_per_mbar(ch)),
                              _rig._f32(ch.instrument.pressure_max_mbar * _p_per_mbar(ch))),
                  get_error)


def fgt_set_pressureLimit(pressure_index, p_lim_min, p_lim_max):
    fault = _fault("fgt_set_pressureLimit", pressure_index)
    ch, code = fake_rig.pressure(pressure_index)
    if code == _rig.OK and fault is not None:
        code = fault.code
    if code == _rig.OK:
        k = _p_per_mbar(ch)
        lo, hi = _rig._f32(p_lim_min) / k, _rig._f32(p_lim_max) / k
        if not lo <= hi:
            code = _rig.WRONG_PARAMETER
        else:
            ch.limit_lo_mbar, ch.limit_hi_mbar = lo, hi
    fake_rig.log_event("fgt_set_pressureLimit", index=int(pressure_index),
                       lo=float(p_lim_min), hi=float(p_lim_max), code=code)
    return _code("fgt_set_pressureLimit", "pressure channel", pressure_index, code)


# ----------------------------------------------------------------- sensors
def fgt_get_sensorValue(sensor_index, include_timestamp=False, get_error=_get_error):
    """Sensor value (channel unit, default ul/min) [, 16-bit ms counter]."""
    return _read("fgt_get_sensorValue", "sensor channel", sensor_index, fake_rig.sensor,
                 lambda ch, s: s.flows_ul_min.get(ch.index, _NAN) * _q_per_ul_min(ch),
                 include_timestamp, get_error)


def fgt_get_sensorRange(sensor_index, get_error=_get_error):
    return _range("fgt_get_sensorRange", "sensor channel", sensor_index, fake_rig.sensor,
                  lambda ch: (-1000.0 * _q_per_ul_min(ch), 1000.0 * _q_per_ul_min(ch)),
                  get_error)  # a Flow Unit L: +-1 ml/min


def fgt_set_sensorRegulation(sensor_index, pressure_index, setpoint):
    """Start (or retarget) the instrument's flow loop: pressure channel
    ``pressure_index`` regulated so that sensor ``sensor_index`` reads
    ``setpoint`` (sensor unit); fgt_set_pressure on that channel stops it."""
    fault = _fault("fgt_set_sensorRegulation", sensor_index)
    sensor, code = fake_rig.sensor(sensor_index)
    if code == _rig.OK:
        ch, code = fake_rig.pressure(pressure_index)
    value = _rig._f32(setpoint)
    if code == _rig.OK and fault is not None:
        code = fault.code
    if code == _rig.OK and not math.isfinite(value):
        code = _rig.WRONG_PARAMETER
    if code == _rig.OK:
        fake_rig.before_set()
        ch.regulation = (int(sensor_index), value / _q_per_ul_min(sensor))
    fake_rig.log_event("fgt_set_sensorRegulation", index=int(pressure_index),
                       sensor=int(sensor_index), value=value, code=code)
    return _code("fgt_set_sensorRegulation", "sensor channel", sensor_index, code)
