"""fluigent_node in-process against the fake SDK, through ROS: channel mapping
and units on the topics, clamp and rate limit on the wall clock, the watchdog,
USB loss and reconnect, NaN and error codes on /diagnostics, start-up refusals,
runtime parameters, malformed messages, shutdown.  The same logic without DDS,
case by case and with exact timing: the package's test_driver.py."""

import math

import numpy as np
import pytest
from fluigent_probe import Probe
from fluigent_testing import fake_sdk, rig  # the fake SDK (conftest.py puts it on sys.path)
from microflu_fluigent_driver.fluigent_node import FluigentNode
from microflu_plant.bench import load_bench
from rclpy.parameter import Parameter
from ros_harness import CONFIG, RosHarness

BENCH = load_bench(CONFIG / "bench.yaml")
LINES = BENCH.line_names


@pytest.fixture
def harness():
    rig.reset()
    with RosHarness() as h:
        yield h
    rig.reset()


def _node(harness, **params):
    base = {"bench_file": str(CONFIG / "bench.yaml")}
    base.update(params)
    return harness.add(FluigentNode, parameters=base, sdk=fake_sdk)


def _lineup(serial=1001, **kw):
    return rig.add_instrument("LineUP", serial, pressure_channels=3, sensor_channels=3, **kw)


def _set_points(index):
    return [e["value"] for e in rig.journal
            if e["call"] == "fgt_set_pressure" and e["index"] == index]


def _wait_diag(harness, probe, pred, what, timeout_s=10.0):
    harness.spin_until(lambda: probe.diags and pred(*probe.last_diag()), timeout_s, what)
    return probe.last_diag()


def test_channels_map_to_lines_and_units_are_si_on_the_topics(harness):
    _lineup()
    rig.refresh_s = 0.0
    for k, ul_min in enumerate((60.0, 120.0, 180.0)):  # 1, 2, 3 uL/s
        rig.set_sensor_value(k, ul_min)
    node = _node(harness, pressure_channels=[1, 2, 0], sensor_channels=[2, 0, 1],
                 pressure_rate_max_pa_s=1.0e7)
    probe = Probe(harness, LINES)
    probe.command = [10e3, 20e3, 30e3]
    harness.spin_until(lambda: [c.set_mbar for c in rig.pressure_channels] == [300.0, 100.0,
                                                                               200.0],
                       what="set points on the mapped channels")
    n0 = len(probe.flows)
    harness.spin_until(lambda: len(probe.flows) > n0 + 2, what="flows after the set points")
    msg = probe.flows[-1]
    assert list(msg.name) == LINES
    # line_1 <- sensor 2 (3 uL/s), line_2 <- sensor 0, line_3 <- sensor 1
    np.testing.assert_allclose(msg.velocity, [3e-9, 1e-9, 2e-9], rtol=1e-6)
    np.testing.assert_allclose(msg.effort, [10e3, 20e3, 30e3], rtol=1e-6)
    assert len(msg.position) == 3      # the set points held until these readings
    # the hard maximum is programmed into every instrument channel (mbar)
    assert [c.limit_hi_mbar for c in rig.pressure_channels] == [1500.0] * 3
    assert node.driver.readback.published > 0


def test_commands_beyond_the_envelope_are_clamped_never_passed_through(harness):
    _lineup(pressure_max_mbar=1000.0)  # this instrument only goes to 100 kPa
    node = _node(harness, pressure_rate_max_pa_s=1.0e7)
    probe = Probe(harness, LINES)
    probe.command = [500e3, -20e3, 120e3]
    harness.spin_until(lambda: rig.pressure_channels[0].set_mbar == 1000.0,
                       what="set point at the instrument's 100 kPa")
    level, message, values = _wait_diag(harness, probe,
                                        lambda lv, m, v: "clamped" in m, "clamp warning")
    assert level >= 1 and int(values["clamped_commands"]) >= 1
    for idx, hi in ((0, 1000.0), (1, 1000.0), (2, 1000.0)):
        sent = _set_points(idx)
        assert max(sent) <= hi and min(sent) >= 0.0
    assert _set_points(1)[-1] == 0.0 and _set_points(2)[-1] == 1000.0
    assert node.driver.envelope.limits.pressure_max_pa.tolist() == [100e3] * 3


def test_rate_limit_holds_on_every_write(harness):
    _lineup()
    rate = 50e3
    _node(harness, pressure_rate_max_pa_s=rate)
    probe = Probe(harness, LINES)
    probe.command = [40e3, 10e3, 0.0]
    harness.spin_until(lambda: rig.pressure_channels[0].set_mbar == 400.0, timeout_s=15,
                       what="ramp to 40 kPa")
    writes = [(e["t"], e["value"] * 100.0) for e in rig.journal
              if e["call"] == "fgt_set_pressure" and e["index"] == 0]
    t, u = np.array(writes).T
    du, dt = np.diff(u), np.diff(t)
    # the envelope steps on its own clock; allow 20 ms of call-time jitter, cap 0.25 s
    assert np.all(np.abs(du) <= rate * np.minimum(dt + 0.02, 0.25) + 1e-6)
    assert np.count_nonzero(du > 0) >= 6  # a ramp of several steps, not a jump


def test_watchdog_ramps_to_safe_and_reports_error(harness):
    _lineup()
    node = _node(harness, watchdog_timeout_s=0.3, pressure_rate_max_pa_s=100e3)
    probe = Probe(harness, LINES)
    probe.command = [30e3, 30e3, 30e3]
    harness.spin_until(lambda: rig.pressure_channels[2].set_mbar == 300.0, what="30 kPa")
    probe.command = None  # the controller goes quiet
    n_before = len(_set_points(0))
    harness.spin_until(lambda: all(c.set_mbar == 0.0 for c in rig.pressure_channels),
                       what="ramp down to the safe pressure")
    level, message, values = _wait_diag(harness, probe, lambda lv, m, v: "watchdog" in m,
                                        "watchdog ERROR")
    assert level == 2 and "ramping to the safe pressure" in message
    assert values["watchdog_trips"] == "1"
    after = np.array(_set_points(0)[n_before:]) * 100.0
    assert np.all(np.diff(after) <= 1e-6)               # only down
    assert np.all(np.diff(after) >= -100e3 * 0.25 - 1e-6)  # at the rate limit, not a jump
    assert np.count_nonzero(np.diff(after) < 0) >= 2
    assert node.driver.envelope.tripped


def test_usb_loss_holds_safe_then_reconnects_with_backoff(harness):
    _lineup()
    node = _node(harness, reconnect_initial_s=0.1, reconnect_max_s=0.4,
                 pressure_rate_max_pa_s=1.0e7)
    probe = Probe(harness, LINES)
    probe.command = [20e3, 20e3, 20e3]
    harness.spin_until(lambda: rig.pressure_channels[0].set_mbar == 200.0, what="20 kPa")
    rig.unplug()
    harness.spin_until(lambda: not node.driver.link.connected, what="USB loss noticed")
    level, message, _ = _wait_diag(harness, probe, lambda lv, m, v: "USB connection lost" in m,
                                   "USB ERROR")
    assert level == 2
    assert np.all(node.driver.envelope.output == 0.0)
    n_flows = len(probe.flows)
    harness.spin_until(lambda: node.driver.link.reconnect_attempts >= 4,
                       what="four reconnect attempts")
    assert len(probe.flows) <= n_flows + 1  # nothing published while disconnected
    rig.plug()
    harness.spin_until(lambda: node.driver.link.connected, what="reconnected")
    # back-off: loss -> 0.1 s -> attempt 1 -> 0.2 s -> attempt 2 -> 0.4 s (cap) -> ...
    detects = [e["t"] for e in rig.journal if e["call"] == "fgt_detect"][1:]  # [0]: start-up
    gaps = np.diff(detects)
    assert np.all(gaps[:4] >= np.array([0.2, 0.4, 0.4, 0.4])[:len(gaps[:4])] - 1e-3)
    # the session is rebuilt: units, hard limits, safe pressure first
    i_init = max(i for i, e in enumerate(rig.journal) if e["call"] == "fgt_init")
    after = rig.journal[i_init + 1:]
    assert [e["call"] for e in after[:3]] == ["fgt_set_pressureLimit"] * 3
    assert [e["value"] for e in after[3:6]] == [0.0, 0.0, 0.0]
    # the still-running controller takes over again, through the envelope
    harness.spin_until(lambda: rig.pressure_channels[0].set_mbar == 200.0, what="resumed")
    assert node.driver.link.usb_losses == 1 and node.driver.envelope.counters.safe_holds >= 2


def test_nan_readings_are_skipped_and_counted(harness):
    _lineup()
    rig.set_sensor_value(1, 60.0)
    node = _node(harness)
    probe = Probe(harness, LINES)
    harness.spin_until(lambda: len(probe.flows) >= 2, what="first flows")
    rig.inject_nan("fgt_get_sensorValue", channel=1, count=3)
    harness.spin_until(lambda: node.driver.readback.nan_flow[1] == 3,
                       what="three NaN flow readings")
    n = len(probe.flows)
    harness.spin_until(lambda: len(probe.flows) >= n + 3, what="flows again")
    assert node.driver.readback.skipped == 3
    assert all(np.all(np.isfinite(m.velocity)) for m in probe.flows)
    # a NaN pressure: the flows still go out, with no effort rather than a NaN
    rig.inject_nan("fgt_get_pressure", channel=0, count=1)
    harness.spin_until(lambda: node.driver.readback.nan_pressure[0] == 1, what="NaN pressure")
    harness.spin_until(lambda: any(len(m.effort) == 0 for m in probe.flows),
                       what="message without effort")
    assert all(len(m.effort) in (0, 3) and np.all(np.isfinite(m.effort)) for m in probe.flows)
    level, message, values = _wait_diag(harness, probe, lambda lv, m, v: "NaN" in m,
                                        "NaN warning")
    assert level == 1 and values["nan_flow_readings"] == "[0, 3, 0]"


def test_sdk_error_codes_become_named_diagnostics(harness):
    # one code through ROS; every call and code: test_driver.py
    function, code, name = "fgt_set_pressure", 9, "Overpressure"
    _lineup()
    node = _node(harness)
    probe = Probe(harness, LINES)
    harness.spin_until(lambda: len(probe.flows) >= 1, what="first flows")
    rig.inject(function, code, channel=1, count=5)
    level, message, values = _wait_diag(harness, probe, lambda lv, m, v: name in m,
                                        f"{name} on /diagnostics")
    assert level == 2 and f"{name} from {function}(1)" in message
    harness.spin_until(lambda: node.driver.errors.counts[name] == 5, what="five errors counted")
    assert node.driver.link.connected  # only USB_error means a lost link
    _wait_diag(harness, probe, lambda lv, m, v: f"{name}: 5" in v["sdk_errors"], "counts")


def test_no_instrument_refuses_to_start_and_closes_the_session(harness):
    with pytest.raises(ValueError, match="no Fluigent instrument found.*simulated_instruments"):
        _node(harness)
    calls = [e["call"] for e in rig.journal]
    assert calls[-1] == "fgt_close" and "fgt_set_pressure" not in calls


def test_simulated_instruments_parameter_creates_them(harness):
    node = _node(harness, simulated_instruments=["LineUP:1234:0:3,3"])
    assert [i.serial for i in rig.instruments if i.simulated] == [1234]
    assert "LineUP SN 1234" in node.driver.session.channel_text
    assert node.driver.link.connected


@pytest.mark.parametrize("params, match", [
    ({"sensor_channels": [0, 1, 5]}, r"asks for channel\(s\) \[5\].*3 sensor channel"),
    ({"pressure_channels": [0, 0, 1]}, "lists a channel twice"),
    ({"pressure_channels": [0, 1]}, "has 2 values, expected 3"),
    ({"instrument_serials": [999]}, r"instruments \[999\].*not found"),
    ({"simulated_instruments": ["LineUP:x:0:3,3"]}, "TYPE:SERIAL:VERSION"),
    ({"safe_pressure_pa": 200000.0}, "safe_pressure_pa"),
])
def test_bad_configuration_refuses_to_start_with_the_reason(harness, params, match):
    _lineup()
    with pytest.raises(ValueError, match=match):
        _node(harness, **params)
    assert not any(e["call"] == "fgt_set_pressure" and e["value"] != 0.0 for e in rig.journal)


def test_runtime_parameters_validated_and_applied(harness):
    _lineup()
    node = _node(harness)
    ok = node.set_parameters([Parameter("pressure_rate_max_pa_s", value=5000)])[0]  # an int
    assert ok.successful and node.driver.envelope.limits.rate_max_pa_s == 5000.0
    bad = node.set_parameters([Parameter("watchdog_timeout_s", value=-1.0)])[0]
    assert not bad.successful and "watchdog_timeout_s" in bad.reason, bad.reason
    ro = node.set_parameters([Parameter("pressure_max_pa", value=300000.0)])[0]
    assert not ro.successful and "read-only" in ro.reason
    assert node.driver.envelope.limits.pressure_max_pa.tolist() == [150e3] * 3
    assert node.driver.envelope.limits.watchdog_timeout_s == 0.5


def test_malformed_commands_are_dropped(harness):
    _lineup()
    node = _node(harness)
    probe = Probe(harness, LINES)
    harness.spin_until(lambda: probe.pub.get_subscription_count() > 0, what="subscription")
    probe.publish([1.0, 2.0])
    probe.publish([1.0, math.nan, 2.0])
    probe.publish([1.0, 2.0, 3.0], names=["a", "b", "c"])
    harness.spin_until(lambda: node.driver.rejected_commands == 3, what="three rejections")
    assert not node.driver.envelope.has_command


def test_destroying_the_node_leaves_the_hardware_safe(harness):
    _lineup()
    node = _node(harness, pressure_rate_max_pa_s=1.0e7)
    probe = Probe(harness, LINES)
    probe.command = [25e3, 25e3, 25e3]
    harness.spin_until(lambda: rig.pressure_channels[1].set_mbar == 250.0, what="25 kPa")
    node.on_shutdown()
    tail = [e["call"] for e in rig.journal[-4:]]
    assert tail == ["fgt_set_pressure"] * 3 + ["fgt_close"]
    assert [e["value"] for e in rig.journal[-4:-1]] == [0.0, 0.0, 0.0]
    node.on_shutdown()  # idempotent
    assert rig.journal[-1]["call"] == "fgt_close" and len(tail) == 4
