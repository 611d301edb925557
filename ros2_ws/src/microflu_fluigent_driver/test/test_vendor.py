"""The vendor baseline (regulation:=vendor_flow) on the fake SDK, with a
clock of the test's own: the firmware loop is started on the right
sensor/pressure pairs in ul/min, only when a setpoint changes; with the
project's plant behind the fake the flows reach the setpoints inside the
programmed pressure limits; setpoints are checked and clamped to the flow
units' ranges; the setpoint watchdog stops the loop and ramps to the safe
pressure; a USB loss holds safe and the loop resumes with the next setpoint."""

from pathlib import Path

import numpy as np
import pytest
from fluigent_testing import fake_sdk, rig  # the fake, first on sys.path (conftest.py)
from microflu_fluigent_driver.config import DriverConfig
from microflu_fluigent_driver.fluigent_params import TABLE
from microflu_fluigent_driver.sdk_adapter import FluigentAdapter
from microflu_fluigent_driver.session import SessionError
from microflu_fluigent_driver.vendor import VendorDriver
from microflu_plant.bench import load_bench

BENCH = load_bench(Path(__file__).resolve().parents[4] / "config" / "bench.yaml")
LINES = BENCH.line_names
DT = 0.1
UL_MIN = 1e-9 / 60.0          # m^3/s in one ul/min
UL_S = 1e-9


def _driver(clock, **params):
    values = TABLE.defaults(BENCH)
    values.update(regulation="vendor_flow", **params)
    logs = []
    cfg = DriverConfig.from_values(TABLE.check(values, BENCH.n_lines), LINES)
    d = VendorDriver(FluigentAdapter(fake_sdk), cfg, clock=clock,
                     log=lambda level, text: logs.append((level, text)), report=lambda t: None)
    return d, logs


def _run(d, clock, seconds, setpoint=None):
    out = []
    for _ in range(int(round(seconds / DT))):
        if setpoint is not None:
            d.setpoint(setpoint)
        clock.advance(DT)
        out.append(d.tick(lambda: clock.t))
    return out


def _calls(name, since=0):
    return [e for e in rig.journal[since:] if e["call"] == name]


def test_the_firmware_loop_pairs_sensors_and_pressures_in_ul_min(clock):
    rig.add_instrument("LineUP", 1001, pressure_channels=3, sensor_channels=3)
    d, logs = _driver(clock, pressure_channels=[2, 0, 1], sensor_channels=[1, 2, 0])
    n0 = len(rig.journal)
    _run(d, clock, 0.5, setpoint=[60 * UL_MIN, 120 * UL_MIN, 30 * UL_MIN])
    calls = _calls("fgt_set_sensorRegulation", n0)
    assert [(e["sensor"], e["index"], e["value"]) for e in calls] == \
        [(1, 2, 60.0), (2, 0, 120.0), (0, 1, 30.0)]          # once: the setpoint is constant
    assert not _calls("fgt_set_pressure", n0)               # nothing stops the loop
    assert [c.regulation for c in rig.pressure_channels] == [(2, 120.0), (0, 30.0), (1, 60.0)]
    level, message, values = d.status()
    assert (level, message) == (0, "vendor flow regulation running")
    assert values["regulation_starts"] == 1 and values["setpoints"] == 5
    assert ("info", "the instruments' flow loop regulates every line "
            "(fgt_set_sensorRegulation)") in logs
    d.setpoint([90 * UL_MIN, 120 * UL_MIN, 30 * UL_MIN])     # a change: retargeted
    assert len(_calls("fgt_set_sensorRegulation", n0)) == 6


def test_with_the_plant_the_flows_reach_the_setpoints_inside_the_limits(clock):
    rig.add_instrument("LineUP", 1001, pressure_channels=3, sensor_channels=3)
    rig.attach_plant(BENCH)
    d, _ = _driver(clock, pressure_max_pa=60e3)
    target = np.array([1.0, 2.0, 3.0]) * UL_S
    samples = [s for s in _run(d, clock, 20.0, setpoint=target) if s is not None]
    assert len(samples) >= 190
    np.testing.assert_allclose(samples[-1].flows_m3_s, target, rtol=0.05)
    pressures = np.array([s.pressures_pa for s in samples])
    assert pressures.max() <= 60e3 + 1e-6 and pressures[-1].min() > 1e3   # read back, Pa
    assert all(c.limit_hi_mbar == 600.0 for c in rig.pressure_channels)


def test_setpoints_are_checked_and_clamped_to_the_flow_units(clock):
    rig.add_instrument("LineUP", 1001, pressure_channels=3, sensor_channels=3)
    d, logs = _driver(clock)
    with pytest.raises(ValueError, match="flow setpoint"):
        d.setpoint([1e-9, float("nan"), 1e-9])
    with pytest.raises(ValueError, match="flow setpoint"):
        d.setpoint([1e-9, 1e-9])
    assert d.setpoints_m3_s is None and not _calls("fgt_set_sensorRegulation")
    applied = d.setpoint([5000 * UL_MIN, 10 * UL_MIN, -5000 * UL_MIN])  # a Flow Unit L: +-1 ml/min
    np.testing.assert_allclose(applied / UL_MIN, [1000.0, 10.0, -1000.0])
    assert d.counts["clamped_setpoints"] == 1 and any("clamped" in t for _, t in logs)
    with pytest.raises(ValueError, match="follows flow_setpoints, not pressure commands"):
        d.command([1e3] * 3)


def test_before_the_first_setpoint_the_safe_pressure_is_held(clock):
    rig.add_instrument("LineUP", 1001, pressure_channels=3, sensor_channels=3)
    d, _ = _driver(clock)
    _run(d, clock, 0.5)
    assert {e["value"] for e in _calls("fgt_set_pressure")} == {0.0}
    level, message, _ = d.status()
    assert (level, message) == (1, "waiting for the first flow setpoint, holding the safe "
                                   "pressure")


def test_the_setpoint_watchdog_stops_the_loop_and_ramps_to_safe(clock):
    rig.add_instrument("LineUP", 1001, pressure_channels=3, sensor_channels=3)
    rig.attach_plant(BENCH)
    d, logs = _driver(clock, watchdog_timeout_s=0.35, pressure_rate_max_pa_s=5e3)
    _run(d, clock, 10.0, setpoint=[2 * UL_S] * 3)
    p_reg = np.array([c.set_mbar * 100.0 for c in rig.pressure_channels])
    assert p_reg.min() > 3e3
    n0 = len(rig.journal)
    _run(d, clock, 1.0)                                      # the setpoint source died
    writes = np.array([e["value"] * 100.0 for e in _calls("fgt_set_pressure", n0)
                       if e["index"] == 0])
    assert len(writes) >= 6 and not d.regulating
    assert np.all(np.diff(writes) <= 0) and np.all(np.abs(np.diff(writes)) <= 500 + 1e-6)
    assert all(c.regulation is None for c in rig.pressure_channels)
    level, message, values = d.status()
    assert level == 2 and "watchdog: no flow setpoint for" in message
    assert values["setpoint_watchdog_trips"] == 1
    assert any(lv == "error" and "flow loop is stopped" in t for lv, t in logs)
    _run(d, clock, 30.0)
    assert [c.set_mbar for c in rig.pressure_channels] == [0.0] * 3   # at the safe pressure
    n1 = len(rig.journal)
    _run(d, clock, 0.2, setpoint=[1 * UL_S] * 3)             # the source is back
    assert d.regulating and len(_calls("fgt_set_sensorRegulation", n1)) == 3


def test_usb_loss_holds_safe_and_the_loop_resumes_with_the_next_setpoint(clock):
    rig.add_instrument("LineUP", 1001, pressure_channels=3, sensor_channels=3)
    d, _ = _driver(clock, reconnect_initial_s=0.1, reconnect_max_s=0.2)
    _run(d, clock, 0.3, setpoint=[60 * UL_MIN] * 3)
    rig.unplug()
    _run(d, clock, 0.2, setpoint=[60 * UL_MIN] * 3)
    assert not d.link.connected and not d.regulating
    rig.plug()
    n0 = len(rig.journal)
    _run(d, clock, 1.0, setpoint=[60 * UL_MIN] * 3)
    assert d.link.connected and d.regulating
    assert len(_calls("fgt_set_sensorRegulation", n0)) == 3
    assert [c.regulation for c in rig.pressure_channels] == [(k, 60.0) for k in range(3)]


def test_a_missing_flow_unit_refuses_to_start_and_leaves_the_bench_safe(clock):
    rig.add_instrument("LineUP", 1001, pressure_channels=3, sensor_channels=2)
    with pytest.raises(SessionError, match=r"sensor_channels \[0, 1, 2\] asks for channel"):
        _driver(clock)
    assert rig.session is None or all(c.set_mbar == 0.0 for c in rig.pressure_channels)
