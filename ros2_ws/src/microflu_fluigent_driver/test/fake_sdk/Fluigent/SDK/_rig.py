"""The fake's hardware: instruments and their channels, an optional plant
behind them, fault injection and a journal of what the driver commanded.

Everything here is test machinery.  ``Fluigent.SDK`` (the fake wrapper) calls
it; tests drive it through ``Fluigent.SDK.fake_rig``.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

# error codes (the values of the real fgt_ERROR enum)
OK = 0
USB_ERROR = 1
NO_MODULE_AT_INDEX = 3
FAILED_INIT_ALL_INSTR = 7
WRONG_PARAMETER = 8
NO_INSTR_FOUND = 11

# fgt_INSTRUMENT_TYPE values
INSTRUMENT_TYPES = ("NONE", "MFCS", "MFCS_EZ", "FRP", "LineUP", "IPS", "ESS", "F_OEM", "CFU",
                    "NIFS")
FLOW_L_SINGLE = 6  # fgt_SENSOR_TYPE.Flow_L_single

#: session pressure units the fake understands: value in that unit per mbar
PRESSURE_UNITS = {"mbar": 1.0, "pa": 100.0, "kpa": 0.1, "bar": 1.0e-3, "psi": 0.0145037738}
#: sensor units: value in that unit per ul/min
FLOW_UNITS = {"ul/min": 1.0, "ul/s": 1.0 / 60.0, "ul/h": 60.0, "ml/min": 1.0e-3}

UL_MIN_PER_M3_S = 6.0e10
#: plant integration step of the fake (s); set points act on this grid
PLANT_STEP_S = 0.01
PA_PER_MBAR = 100.0
#: integral gain of the fake's flow loop (mbar/s per ul/min of error): settles
#: the reference bench in about a second, as a Flow EZ does
REGULATION_GAIN = 0.5


def _norm_unit(unit: str) -> str:
    return unit.strip().lower().replace("\u00b5", "u").replace("\u03bc", "u")


def _f32(x: float) -> float:
    """The wrapper passes values as c_float: round-trip through float32."""
    return float(np.float32(x))


@dataclass
class Instrument:
    type: int
    serial: int
    version: int
    n_pressure: int
    n_sensor: int
    pressure_min_mbar: float = 0.0
    pressure_max_mbar: float = 2000.0
    simulated: bool = False
    plugged: bool = True


@dataclass
class PressureChannel:
    instrument: Instrument
    position: int
    index: int
    index_id: int
    unit: str = "mbar"
    set_mbar: float = 0.0
    limit_lo_mbar: float = -math.inf
    limit_hi_mbar: float = math.inf
    #: the instrument's own flow loop: (sensor index, setpoint ul/min), or None
    regulation: tuple[int, float] | None = None


@dataclass
class SensorChannel:
    instrument: Instrument
    position: int
    index: int
    index_id: int
    sensor_type: int = FLOW_L_SINGLE
    unit: str = "ul/min"


@dataclass
class Fault:
    function: str
    kind: str                      # "code" | "nan" | "raise"
    channel: int | None = None     # None: every channel
    code: int = OK
    count: int | None = None       # None: until cleared
    message: str = ""


@dataclass
class Sample:
    t: float
    pressures_mbar: dict[int, float] = field(default_factory=dict)
    flows_ul_min: dict[int, float] = field(default_factory=dict)


class Rig:
    """All instruments on the fake USB bus and the one SDK session."""

    def __init__(self):
        self.clock: Callable[[], float] = time.monotonic
        self.reset()

    # ------------------------------------------------------------ set-up
    def reset(self) -> None:
        """Back to an empty bus, no session, no faults, no plant."""
        self.instruments: list[Instrument] = []
        self.session: list[Instrument] | None = None
        self.pressure_channels: list[PressureChannel] = []
        self.sensor_channels: list[SensorChannel] = []
        self.session_unit = "mbar"
        self.faults: list[Fault] = []
        self.schedule: list[dict] = []
        self.session_start: float | None = None
        self.first_nonzero_set: float | None = None
        self.refresh_s = 0.1
        self.counter_start_ms = 0
        self.epoch = self.clock()
        self.sensor_values_ul_min: dict[int, float] = {}
        self.plant = None
        self.plant_t = 0.0
        self.pressure_wiring: list[int] = []
        self.sensor_wiring: list[int] = []
        self.sample: Sample | None = None
        self.journal: list[dict] = []
        self.journal_path: str | None = None
        self.calls: dict[str, int] = {}

    def add_instrument(self, type_name: str = "LineUP", serial: int = 1001, *,
                       pressure_channels: int = 3, sensor_channels: int = 3,
                       pressure_min_mbar: float = 0.0, pressure_max_mbar: float = 2000.0,
                       version: int = 0, simulated: bool = False) -> Instrument:
        """Plug an instrument into the fake bus."""
        instr = Instrument(INSTRUMENT_TYPES.index(type_name), int(serial), int(version),
                           int(pressure_channels), int(sensor_channels),
                           float(pressure_min_mbar), float(pressure_max_mbar), simulated)
        self.instruments = [i for i in self.instruments if i.serial != instr.serial]
        self.instruments.append(instr)
        return instr

    def configure(self, cfg: dict) -> None:
        """Set up from a JSON-able dict (see README.md)."""
        self.reset()
        for spec in cfg.get("instruments", []):
            spec = dict(spec)
            self.add_instrument(spec.pop("type", "LineUP"), spec.pop("serial", 1001), **spec)
        self.refresh_s = float(cfg.get("refresh_s", self.refresh_s))
        self.counter_start_ms = int(cfg.get("counter_start_ms", 0))
        if cfg.get("sensor_values_ul_min"):
            self.sensor_values_ul_min = {int(k): float(v)
                                         for k, v in enumerate(cfg["sensor_values_ul_min"])}
        if cfg.get("plant"):
            p = cfg["plant"]
            from microflu_plant.bench import load_bench
            self.attach_plant(load_bench(p["bench_file"]), p.get("noise_std_m3_s", 0.0),
                              p.get("seed", 0), p.get("pressure_wiring"), p.get("sensor_wiring"))
        self.journal_path = cfg.get("journal")
        self.schedule = sorted((dict(s) for s in cfg.get("faults", [])),
                               key=lambda s: s["at_s"])

    def attach_plant(self, bench, noise_std_m3_s: float = 0.0, seed: int = 0,
                     pressure_wiring: list[int] | None = None,
                     sensor_wiring: list[int] | None = None) -> None:
        """Put the project's plant model behind the channels: pressure channel
        ``k`` drives line ``pressure_wiring[k]`` (default: line k), sensor
        channel ``k`` measures line ``sensor_wiring[k]``."""
        from microflu_plant.full_model import FullModel
        from microflu_plant.simulator import SimulatedBench
        self.plant = SimulatedBench(FullModel(bench), noise_std_m3_s, seed)
        n = bench.n_lines
        self.pressure_wiring = list(range(n)) if pressure_wiring is None else list(pressure_wiring)
        self.sensor_wiring = list(range(n)) if sensor_wiring is None else list(sensor_wiring)
        self.plant_t = self.clock()
        self.sample = None

    # ------------------------------------------------------------ faults
    def unplug(self, serial: int | None = None) -> None:
        """USB cable out: the instrument stops answering until re-initialised."""
        for instr in self.instruments:
            if serial is None or instr.serial == serial:
                instr.plugged = False
        self.log_event("unplug", serial=serial)

    def plug(self, serial: int | None = None) -> None:
        for instr in self.instruments:
            if serial is None or instr.serial == serial:
                instr.plugged = True
        self.log_event("plug", serial=serial)

    def inject(self, function: str, code: int, channel: int | None = None,
               count: int | None = None) -> None:
        """``function`` returns error ``code`` (reads: with NaN)."""
        self.faults.append(Fault(function, "code", channel, int(code), count))

    def inject_nan(self, function: str, channel: int | None = None,
                   count: int | None = None) -> None:
        """``function`` reads NaN with code OK (the worst case)."""
        self.faults.append(Fault(function, "nan", channel, OK, count))

    def inject_exception(self, function: str, message: str = "injected fault",
                         count: int | None = 1) -> None:
        """``function`` raises RuntimeError (a bug or a native crash surfacing)."""
        self.faults.append(Fault(function, "raise", None, OK, count, message))

    def clear_faults(self) -> None:
        self.faults = []

    def set_sensor_value(self, index: int, ul_min: float) -> None:
        """Without a plant: what sensor channel ``index`` reads (ul/min)."""
        self.sensor_values_ul_min[int(index)] = float(ul_min)

    def fault_for(self, function: str, channel: int | None) -> Fault | None:
        self._run_schedule()
        for fault in self.faults:
            if fault.function == function and (fault.channel is None or fault.channel == channel):
                if fault.count is not None:
                    fault.count -= 1
                    if fault.count <= 0:
                        self.faults.remove(fault)
                if fault.kind == "raise":
                    raise RuntimeError(f"{function}: {fault.message}")
                return fault
        return None

    def _origin(self, entry: dict) -> float | None:
        """Scheduled times count from the first fgt_init, or with
        ``"after": "first_nonzero_set"`` from the first non-zero set point."""
        if entry.get("after") == "first_nonzero_set":
            return self.first_nonzero_set
        return self.session_start

    def _run_schedule(self) -> None:
        now = self.clock()
        due = [s for s in self.schedule
               if self._origin(s) is not None and now - self._origin(s) >= s["at_s"]]
        for s in due:
            self.schedule.remove(s)
            action = s["action"]
            if action == "unplug":
                self.unplug(s.get("serial"))
            elif action == "plug":
                self.plug(s.get("serial"))
            elif action == "code":
                self.inject(s["function"], s["code"], s.get("channel"), s.get("count"))
            elif action == "nan":
                self.inject_nan(s["function"], s.get("channel"), s.get("count"))
            elif action == "raise":
                self.inject_exception(s["function"], s.get("message", "scheduled fault"),
                                      s.get("count", 1))
            else:
                raise ValueError(f"fake rig: unknown scheduled action {action!r}")

    # ------------------------------------------------------------ session
    def detect(self) -> list[Instrument]:
        return [i for i in self.instruments if i.plugged]

    def init(self, serials: list[int] | None) -> int:
        present = self.detect()
        if serials is None:
            order = {t: k for k, t in enumerate((1, 2, 3, 4, 5, 6, 7, 8, 9))}
            chosen = sorted(present, key=lambda i: order.get(i.type, 99))
        else:
            by_sn = {i.serial: i for i in present}
            chosen = [by_sn[s] for s in serials if s in by_sn]
        self.session = chosen
        self.pressure_channels, self.sensor_channels = [], []
        for instr in chosen:
            for pos in range(instr.n_pressure):
                k = len(self.pressure_channels)
                self.pressure_channels.append(PressureChannel(
                    instr, pos, k, instr.serial * 1000 + 100 + pos, unit=self.session_unit))
            for pos in range(instr.n_sensor):
                k = len(self.sensor_channels)
                self.sensor_channels.append(SensorChannel(instr, pos, k,
                                                          instr.serial * 1000 + 200 + pos))
        if self.session_start is None and chosen:
            self.session_start = self.clock()
        self.sample = None
        self.log_event("fgt_init", serials=serials, session=[i.serial for i in chosen])
        if not chosen:
            return NO_INSTR_FOUND
        if serials is not None and len(chosen) < len(serials):
            return FAILED_INIT_ALL_INSTR
        return OK

    def close(self) -> int:
        self.session = None
        self.pressure_channels, self.sensor_channels = [], []
        self.session_unit = "mbar"
        self.log_event("fgt_close")
        return OK

    def ensure_session(self) -> None:
        """The wrapper creates the instance on first use."""
        if self.session is None:
            self.init(None)

    def _lookup(self, channels, index):
        index = int(index)
        for ch in channels:
            if ch.index_id == index:
                return ch, OK
        if 0 <= index < len(channels):
            ch = channels[index]
            return ch, (OK if ch.instrument.plugged else USB_ERROR)
        return None, NO_MODULE_AT_INDEX

    def _channel(self, channels, index):
        self.ensure_session()
        ch, code = self._lookup(channels, index)
        if ch is not None and not ch.instrument.plugged:
            code = USB_ERROR
        return ch, code

    def pressure(self, index):
        return self._channel(self.pressure_channels, index)

    def sensor(self, index):
        return self._channel(self.sensor_channels, index)

    # ------------------------------------------------------------ physics
    def counter_ms(self, t: float) -> int:
        return (self.counter_start_ms + int(round((t - self.epoch) * 1000.0))) & 0xFFFF

    def _take_sample(self, t: float) -> Sample:
        s = Sample(t)
        if self.plant is not None:
            q, p_reg = self.plant.measure()
            for k, line in enumerate(self.sensor_wiring):
                s.flows_ul_min[k] = _f32(q[line] * UL_MIN_PER_M3_S)
            for k, line in enumerate(self.pressure_wiring):
                s.pressures_mbar[k] = _f32(p_reg[line] / PA_PER_MBAR)
        else:
            for ch in self.pressure_channels:
                s.pressures_mbar[ch.index] = ch.set_mbar
            for ch in self.sensor_channels:
                s.flows_ul_min[ch.index] = _f32(self.sensor_values_ul_min.get(ch.index, 0.0))
        return s

    def _plant_input_pa(self) -> np.ndarray:
        u = np.zeros(self.plant.model.n_inputs)
        for k, line in enumerate(self.pressure_wiring):
            if k < len(self.pressure_channels):
                u[line] = self.pressure_channels[k].set_mbar * PA_PER_MBAR
        return u

    def _advance_plant(self, t: float) -> None:
        """Advance the plant to ``t`` in whole ``PLANT_STEP_S`` steps (one
        step length, so the integrator discretises once)."""
        if self.plant is None:
            return
        steps = int((t - self.plant_t) / PLANT_STEP_S + 1e-9)
        if steps > 0:
            u = self._plant_input_pa()
            for _ in range(steps):
                self.plant.advance(u, PLANT_STEP_S)
                if self._regulate(PLANT_STEP_S):
                    u = self._plant_input_pa()
            self.plant_t += steps * PLANT_STEP_S

    def _regulate(self, dt: float) -> bool:
        """The firmware's flow loop (fgt_set_sensorRegulation), a stand-in: an
        integral law of REGULATION_GAIN on the sensor's true flow, inside the
        instrument range and the programmed limits.  True if a set point moved."""
        moved = False
        q = None
        for ch in self.pressure_channels:
            if ch.regulation is None:
                continue
            if q is None:
                q = self.plant.measure()[0]
            sensor, target = ch.regulation
            flow = q[self.sensor_wiring[sensor]] * UL_MIN_PER_M3_S
            instr = ch.instrument
            ch.set_mbar = min(max(ch.set_mbar + REGULATION_GAIN * (target - flow) * dt,
                                  instr.pressure_min_mbar, ch.limit_lo_mbar),
                              instr.pressure_max_mbar, ch.limit_hi_mbar)
            moved = True
        return moved

    def current_sample(self) -> Sample:
        """The latest data refresh (every ``refresh_s``; 0: always fresh)."""
        now = self.clock()
        if self.refresh_s <= 0:
            self._advance_plant(now)
            self.sample = self._take_sample(now)
            return self.sample
        tick = math.floor((now - self.epoch) / self.refresh_s)
        t_tick = self.epoch + tick * self.refresh_s
        if self.sample is None or self.sample.t < t_tick - 1e-9:
            self._advance_plant(t_tick)
            self.sample = self._take_sample(t_tick)
        return self.sample

    def before_set(self) -> None:
        """Advance the plant to now under the old set points."""
        self._advance_plant(self.clock())

    # ------------------------------------------------------------ journal
    def log_event(self, call: str, **data) -> None:
        entry = {"t": self.clock(), "call": call, **data}
        self.journal.append(entry)
        if self.journal_path:
            with open(self.journal_path, "a", encoding="utf-8") as f:
                f.write(json.dumps(entry) + "\n")


def warn(function: str, what: str, index, code: int, name: str) -> None:
    """What the wrapper's error manager does: log, never raise."""
    if code != OK:
        logging.warning("%s %s %s error %d - %s", function, what, index, code,
                        name.replace("_", " "))


RIG = Rig()
_env = os.environ.get("FAKE_FLUIGENT_CONFIG")
if _env:
    _text = _env
    if not _env.lstrip().startswith("{"):
        with open(_env, encoding="utf-8") as _f:
            _text = _f.read()
    RIG.configure(json.loads(_text))
