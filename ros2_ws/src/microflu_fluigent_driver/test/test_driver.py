"""
The driver core without ROS, on the fake SDK with a clock of the test's
own: session set-up and refusals, channel mapping both ways, the envelope on
every write, the watchdog, USB loss and reconnect with back-off, NaN readings,
SDK error codes, the hardware counter, diagnostics content, live tuning and
the safe shutdown.  Time only moves when the test moves it, so every timing
check is exact.
"""

import math
import time
from pathlib import Path

import numpy as np
import pytest
from fluigent_testing import fake_sdk, rig  # the fake, first on sys.path (conftest.py)
from microflu_fluigent_driver.config import DriverConfig
from microflu_fluigent_driver.driver import FluigentDriver
from microflu_fluigent_driver.fluigent_params import TABLE
from microflu_fluigent_driver.readback import ERROR_MEMORY_S
from microflu_fluigent_driver.sdk_adapter import FluigentAdapter
from microflu_fluigent_driver.session import SessionError
from microflu_fluigent_driver.status import ERROR, OK, WARN
from microflu_plant.bench import load_bench

BENCH = load_bench(Path(__file__).resolve().parents[4] / "config" / "bench.yaml")
LINES = BENCH.line_names
DT = 0.1  # the node's tick at sensor_rate_hz = 10


class Clock:
    def __init__(self, t=100.0):
        self.t = t

    def __call__(self):
        return self.t

    def advance(self, dt):
        self.t = round(self.t + dt, 9)


class Driver:
    """A FluigentDriver on the fake, with its log lines and shutdown reports."""

    def __init__(self, clock, **params):
        values = TABLE.defaults(BENCH)
        values.update(params)
        self.clock = clock
        self.logs, self.reports = [], []
        self.config = DriverConfig.from_values(TABLE.check(values, BENCH.n_lines), LINES)
        self.d = FluigentDriver(FluigentAdapter(fake_sdk), self.config, clock=clock,
                                log=lambda level, text: self.logs.append((level, text)),
                                report=self.reports.append)

    def run(self, seconds, dt=DT, command=None):
        """Tick every ``dt`` for ``seconds`` (commanding first, if given)."""
        out = []
        for _ in range(int(round(seconds / dt))):
            if command is not None:
                self.d.command(command)
            self.clock.advance(dt)
            out.append(self.d.tick(lambda: self.clock.t))
        return out

    def warnings(self, needle):
        return [t for lv, t in self.logs if lv == "warning" and needle in t]


@pytest.fixture
def clock():
    c = Clock()
    rig.clock = c
    rig.reset()
    rig.refresh_s = 0.0  # fresh data on every read
    yield c
    rig.clock = time.monotonic
    rig.reset()


def _lineup(**kw):
    return rig.add_instrument("LineUP", 1001, pressure_channels=3, sensor_channels=3, **kw)


def _writes(index, since=0):
    """The set points written to SDK pressure channel ``index`` (Pa)."""
    return [e["value"] * 100.0 for e in rig.journal[since:]
            if e["call"] == "fgt_set_pressure" and e["index"] == index]


def _calls(since=0):
    return [e["call"] for e in rig.journal[since:]]


# ----------------------------------------------------------------- session
def test_session_sets_limits_then_the_safe_pressure(clock):
    _lineup(pressure_max_mbar=2000.0)
    drv = Driver(clock)
    i_init = _calls().index("fgt_init")
    after = rig.journal[i_init + 1:]
    assert [e["call"] for e in after if e["call"].startswith("fgt_set_pressure")] == \
        ["fgt_set_pressureLimit"] * 3 + ["fgt_set_pressure"] * 3
    assert [c.limit_hi_mbar for c in rig.pressure_channels] == [1500.0] * 3  # 150 kPa < 200
    assert [c.set_mbar for c in rig.pressure_channels] == [0.0] * 3
    assert "line_1: pressure #0 (LineUP SN 1001)" in drv.d.session.channel_text
    assert drv.d.envelope.limits.pressure_max_pa.tolist() == [150e3] * 3


@pytest.mark.parametrize("params, instrument, match", [
    ({}, None, r"no Fluigent instrument found.*simulated_instruments"),
    ({"sensor_channels": [0, 1, 5]}, {}, r"asks for channel\(s\) \[5\].*3 sensor channel"),
    ({"instrument_serials": [999]}, {}, r"instruments \[999\] of 'instrument_serials' not found"),
    ({}, {"pressure_min_mbar": 100.0}, r"pressure ranges and the envelope do not fit.*safe"),
])
def test_start_up_refusals_close_the_session_safely(clock, params, instrument, match):
    if instrument is not None:
        _lineup(**instrument)
    with pytest.raises(SessionError, match=match):
        Driver(clock, **params)
    assert _calls()[-1] == "fgt_close"
    assert all(v == 0.0 for e in rig.journal if e["call"] == "fgt_set_pressure"
               for v in [e["value"]])


def test_a_refusal_before_fgt_init_sets_nothing_and_says_so(clock):
    reports = []
    cfg = DriverConfig.from_values(TABLE.defaults(BENCH), LINES)
    with pytest.raises(SessionError, match="no Fluigent instrument found"):
        FluigentDriver(FluigentAdapter(fake_sdk), cfg, clock=clock, report=reports.append)
    assert "fgt_set_pressure" not in _calls() and _calls()[-1] == "fgt_close"
    assert reports == ["[fluigent] start-up failed: safe pressure 0 Pa set on channels "
                       "none (no session); fgt_close: OK"]


def test_simulated_instruments_are_created_once(clock):
    drv = Driver(clock, simulated_instruments=["LineUP:1234:0:3,3"])
    assert [i.serial for i in rig.instruments if i.simulated] == [1234]
    assert "LineUP SN 1234" in drv.d.session.channel_text
    drv.d.shutdown("test")
    Driver(clock, simulated_instruments=["LineUP:1234:0:3,3"])  # already there: not again
    assert _calls().count("fgt_create_simulated_instr") == 1


# ----------------------------------------------------------------- mapping, envelope
def test_channels_map_to_lines_both_ways(clock):
    _lineup()
    for k, ul_min in enumerate((60.0, 120.0, 180.0)):  # 1, 2, 3 uL/s
        rig.set_sensor_value(k, ul_min)
    drv = Driver(clock, pressure_channels=[1, 2, 0], sensor_channels=[2, 0, 1],
                 pressure_rate_max_pa_s=1.0e7)
    (sample,) = drv.run(DT, command=[10e3, 20e3, 30e3])
    assert [c.set_mbar for c in rig.pressure_channels] == [300.0, 100.0, 200.0]
    # line_1 <- sensor 2 (3 uL/s), line_2 <- sensor 0, line_3 <- sensor 1
    np.testing.assert_allclose(sample.flows_m3_s, [3e-9, 1e-9, 2e-9], rtol=1e-6)
    np.testing.assert_allclose(sample.pressures_pa, [10e3, 20e3, 30e3], rtol=1e-6)
    assert sample.stamp == clock.t
    assert drv.d.readback.published == 1


def test_commands_are_clamped_to_the_instrument_range_and_logged_once_a_second(clock):
    _lineup(pressure_max_mbar=1000.0)  # this instrument only goes to 100 kPa
    drv = Driver(clock, pressure_rate_max_pa_s=1.0e7)
    out = drv.d.command([500e3, -20e3, 120e3])
    assert out.tolist() == [100e3, 0.0, 100e3]
    drv.run(0.5, command=[500e3, -20e3, 120e3])
    assert len(drv.warnings("outside the envelope: clamped to [100000.0, 0.0, 100000.0]")) == 1
    drv.run(1.0, command=[500e3, -20e3, 120e3])
    assert len(drv.warnings("outside the envelope")) == 2
    for idx in range(3):
        assert 0.0 <= min(_writes(idx)) and max(_writes(idx)) <= 100e3
    assert _writes(1)[-1] == 0.0 and _writes(2)[-1] == 100e3
    c = drv.d.envelope.counters
    assert (c.commands, c.clamped_commands, c.clamped_values) == (16, 16, 48)


def test_every_write_keeps_to_the_rate_limit(clock):
    _lineup()
    rate = 50e3
    drv = Driver(clock, pressure_rate_max_pa_s=rate)
    n0 = len(rig.journal)
    drv.run(1.2, command=[40e3, 10e3, 0.0])
    t = DT * np.arange(1, 13)
    expected = np.minimum(rate * t[:, None], [40e3, 10e3, 0.0])
    written = np.array([_writes(k, n0) for k in range(3)]).T
    np.testing.assert_allclose(written, expected, rtol=1e-6)  # float32 on the wire
    assert written[-1].tolist() == [40e3, 10e3, 0.0]


def test_each_sample_reports_the_set_points_held_until_its_readings(clock):
    """Sample.applied_pa (flow_rates.position): the previous round's set
    points after the envelope (rate-limited here), nothing on the first round."""
    _lineup()
    drv = Driver(clock, pressure_rate_max_pa_s=50e3)
    samples = drv.run(0.5, command=[40e3, 10e3, 0.0])
    assert tuple(samples[0].applied_pa) == ()
    written = np.array([_writes(k) for k in range(3)]).T[-len(samples):]
    for sample, before in zip(samples[1:], written[:-1]):
        np.testing.assert_allclose(sample.applied_pa, before, rtol=1e-6)
    assert samples[-1].applied_pa[0] < 40e3             # rate-limited: not the command


def test_the_watchdog_ramps_to_the_safe_pressure_and_reports_error(clock):
    _lineup()
    drv = Driver(clock, watchdog_timeout_s=0.35, pressure_rate_max_pa_s=100e3)
    drv.run(1.0, command=[30e3] * 3)  # last command 0.1 s before the end
    n0 = len(rig.journal)
    drv.run(0.6)                      # silence
    # command ages 0.2, 0.3 (held), 0.4 > 0.35: down at 10 kPa per step, then held at 0
    assert _writes(0, n0) == pytest.approx([30e3, 30e3, 20e3, 10e3, 0.0, 0.0], abs=1e-6)
    level, message, values = drv.d.status()
    assert level == ERROR
    assert "watchdog: no valid pressure command for 0.70 s (> 0.35 s), ramping to the safe " \
           "pressure" in message
    assert values["watchdog_trips"] == 1 and drv.d.envelope.tripped
    drv.d.command([10e3] * 3)
    assert not drv.d.envelope.tripped


# ----------------------------------------------------------------- the link
def test_usb_loss_holds_safe_then_reconnects_with_backoff(clock):
    _lineup()
    drv = Driver(clock, reconnect_initial_s=0.1, reconnect_max_s=0.4,
                 pressure_rate_max_pa_s=1.0e7)
    drv.run(0.3, command=[20e3] * 3)
    assert rig.pressure_channels[0].set_mbar == 200.0
    rig.unplug()
    t_loss = round(clock.t + 0.01, 9)
    n_loss = len(rig.journal)
    drv.run(0.01, dt=0.01)
    d = drv.d
    assert not d.link.connected and np.all(d.envelope.output == 0.0)
    assert ("error", "USB connection lost: holding the safe pressure 0 Pa; reconnecting in "
            "0.1 s") in drv.logs
    level, message, _ = d.status()
    assert level == ERROR and "USB connection lost, holding the safe pressure; reconnect " \
                              "attempt 1 in 0.1 s" in message
    assert not any(drv.run(1.5, dt=0.01, command=[20e3] * 3))  # nothing to publish
    detects = [e["t"] - t_loss for e in rig.journal[n_loss:] if e["call"] == "fgt_detect"]
    # loss -> 0.1 s -> attempt 1 -> 0.2 s -> attempt 2 -> 0.4 s (cap) -> attempt 3 -> ...
    np.testing.assert_allclose(detects, [0.1, 0.3, 0.7, 1.1, 1.5][:len(detects)], atol=0.011)
    assert len(detects) >= 4 and d.link.reconnect_attempts == len(detects)
    assert "no Fluigent instrument found" in d.status()[1]
    # the failed set point and the best-effort safe pressure; nothing more while down
    assert [_writes(k, n_loss) for k in range(3)] == [[20e3, 0.0]] * 3
    rig.plug()
    drv.run(0.5, dt=0.01)
    assert d.link.connected and d.link.backoff.attempts == 0
    i_init = max(i for i, c in enumerate(_calls()) if c == "fgt_init")
    after = rig.journal[i_init + 1:]
    assert [e["call"] for e in after[:3]] == ["fgt_set_pressureLimit"] * 3
    assert [e["value"] for e in after[3:6]] == [0.0, 0.0, 0.0]
    assert not d.envelope.has_command  # safe until the controller speaks again
    drv.run(0.1, command=[20e3] * 3)
    assert rig.pressure_channels[0].set_mbar == 200.0
    assert d.link.usb_losses == 1 and d.envelope.counters.safe_holds == 2


def test_tuning_applies_now_and_survives_a_reconnect(clock):
    _lineup()
    drv = Driver(clock, reconnect_initial_s=0.1)
    drv.d.apply_tuning({"pressure_rate_max_pa_s": 5000.0})
    with pytest.raises(ValueError, match="watchdog_timeout_s must be a finite number > 0"):
        drv.d.check_tuning({"watchdog_timeout_s": 0.0})
    assert drv.d.envelope.limits.rate_max_pa_s == 5000.0
    rig.unplug()
    drv.run(0.1)
    rig.plug()
    drv.run(0.3)
    assert drv.d.link.connected and drv.d.envelope.limits.rate_max_pa_s == 5000.0
    assert drv.d.envelope.limits.watchdog_timeout_s == 0.5


# ----------------------------------------------------------------- readings
def test_nan_flows_skip_the_sample_and_a_nan_pressure_drops_the_effort(clock):
    _lineup()
    drv = Driver(clock)
    drv.run(0.2)
    rig.inject_nan("fgt_get_sensorValue", channel=1, count=3)
    assert drv.run(0.3) == [None] * 3
    rb = drv.d.readback
    assert rb.nan_flow.tolist() == [0, 3, 0] and rb.skipped == 3
    rig.inject_nan("fgt_get_pressure", channel=0, count=1)
    (sample,) = drv.run(0.1)
    assert sample.pressures_pa == () and np.all(np.isfinite(sample.flows_m3_s))
    assert rb.nan_pressure.tolist() == [1, 0, 0]
    level, message, values = drv.d.status()
    assert "4 NaN/invalid readings skipped" in message and values["nan_flow_readings"] == \
        [0, 3, 0]
    assert "NaN" not in drv.d.status()[1]  # only what is new since the last report


@pytest.mark.parametrize("function, code, name", [
    ("fgt_set_pressure", 9, "Overpressure"),
    ("fgt_get_sensorValue", 14, "Calibrating"),
    ("fgt_get_pressure", 10, "Underpressure"),
])
def test_sdk_error_codes_are_named_and_only_usb_loses_the_link(clock, function, code, name):
    _lineup()
    drv = Driver(clock)
    rig.inject(function, code, channel=1, count=5)
    drv.run(0.5)
    d = drv.d
    assert d.errors.counts[name] == 5 and d.link.connected
    level, message, values = d.status()
    assert level == ERROR and f"SDK errors: {name} from {function}(1)" in message
    assert values["sdk_errors"] == f"{name}: 5"
    assert drv.warnings(f"{function}(1): {name} (code {code})") == \
        [f"{function}(1): {name} (code {code})"]  # five errors, one line a second
    drv.run(ERROR_MEMORY_S + 0.1, command=[1e3] * 3)
    assert d.status()[0] != ERROR  # forgotten after ERROR_MEMORY_S


def test_the_16_bit_counter_wraps_and_a_frozen_unit_is_reported(clock):
    _lineup()
    rig.counter_start_ms = 65536 - 250  # wraps 0.25 s after the fake powers up
    drv = Driver(clock)
    drv.run(1.0, command=[1e3] * 3)
    clocks = drv.d.readback.clocks
    assert [u.wraps for u in clocks] == [1, 1, 1] and all(u.value > 65536 for u in clocks)
    level, message, values = drv.d.status()
    assert (level, message) == (OK, "running")
    assert values["hardware_counter_wraps"] == [1, 1, 1]
    rig.refresh_s = 1.0e6  # the units stop refreshing their data
    drv.run(1.2, command=[1e3] * 3)
    level, message, values = drv.d.status()
    assert level == WARN and message == ("flow units not refreshing: "
                                         "['line_1', 'line_2', 'line_3']")
    assert values["repeated_samples"] == [12, 12, 12]


def test_waiting_and_dropped_commands_are_warnings(clock):
    _lineup()
    drv = Driver(clock)
    for reason in ("a", "b", "c"):
        drv.d.reject(reason)
    assert drv.d.rejected_commands == 3
    assert drv.warnings("dropped pressure command") == \
        ["dropped pressure command (a); 1 dropped so far"]
    level, message, values = drv.d.status()
    assert level == WARN and message == ("waiting for the first pressure command, holding the "
                                         "safe pressure; 3 malformed commands dropped")
    assert list(values)[:5] == ["connected", "channels", "set_point_pa", "target_pa",
                                "command_age_s"]
    assert values["rejected_commands"] == 3 and math.isinf(values["command_age_s"])


# ----------------------------------------------------------------- shutdown
def test_shutdown_sets_the_safe_pressure_then_closes_once(clock):
    _lineup()
    drv = Driver(clock, pressure_rate_max_pa_s=1.0e7)
    drv.run(0.2, command=[25e3] * 3)
    drv.d.shutdown("shutdown")
    assert _calls()[-4:] == ["fgt_set_pressure"] * 3 + ["fgt_close"]
    assert [e["value"] for e in rig.journal[-4:-1]] == [0.0, 0.0, 0.0]
    assert drv.reports == ["[fluigent] shutdown: safe pressure 0 Pa set on channels "
                           "['0: OK', '1: OK', '2: OK']; fgt_close: OK"]
    drv.d.shutdown("again")
    assert len(drv.reports) == 1 and _calls()[-1] == "fgt_close"


def test_shutdown_goes_on_after_a_failing_channel(clock):
    _lineup()
    drv = Driver(clock)
    rig.inject_exception("fgt_set_pressure", "native call crashed", count=1)
    drv.d.shutdown("exit")
    assert drv.reports == ["[fluigent] exit: safe pressure 0 Pa set on channels "
                           "['0: RuntimeError: fgt_set_pressure: native call crashed', "
                           "'1: OK', '2: OK']; fgt_close: OK"]
