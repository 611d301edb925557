"""The vendor baseline through ROS (rig only; here the fake SDK with the
project's plant behind it): fluigent_node with regulation:=vendor_flow
follows flow_setpoints with the instruments' own flow loop, keeps publishing
flow_rates with the regulator read-back, ignores pressure_commands, and
stops the loop and reports ERROR when the setpoints stop."""

import numpy as np
import pytest
from fluigent_probe import Probe
from fluigent_testing import fake_sdk, rig  # the fake SDK (conftest.py puts it on sys.path)
from microflu_fluigent_driver.fluigent_node import FluigentNode
from microflu_plant.bench import load_bench
from ros_harness import CONFIG, RosHarness

BENCH = load_bench(CONFIG / "bench.yaml")
LINES = BENCH.line_names
TARGET = np.array([1.0, 2.0, 3.0]) * 1e-9          # m^3/s


@pytest.fixture
def harness():
    rig.reset()
    with RosHarness() as h:
        yield h
    rig.reset()


def test_vendor_loop_follows_flow_setpoints_and_stops_without_them(harness):
    rig.add_instrument("LineUP", 1001, pressure_channels=3, sensor_channels=3)
    rig.attach_plant(BENCH)
    node = harness.add(FluigentNode, sdk=fake_sdk, parameters={
        "bench_file": str(CONFIG / "bench.yaml"), "regulation": "vendor_flow",
        "pressure_max_pa": 60e3, "watchdog_timeout_s": 0.5})
    probe = Probe(harness, LINES)
    probe.command = [50e3] * 3                 # pressure commands: not this mode's input
    probe.setpoint = TARGET.tolist()
    harness.spin_until(lambda: node.driver.regulating, what="the firmware loop started")
    calls = [e for e in rig.journal if e["call"] == "fgt_set_sensorRegulation"]
    assert [(e["sensor"], e["index"]) for e in calls[:3]] == [(0, 0), (1, 1), (2, 2)]
    np.testing.assert_allclose([e["value"] for e in calls[:3]], [60.0, 120.0, 180.0],
                               rtol=1e-6)        # ul/min
    harness.spin_until(lambda: probe.flows and np.allclose(probe.flows[-1].velocity, TARGET,
                                                           rtol=0.1, atol=0.0),
                       timeout_s=40, what="flows at the setpoints")
    msg = probe.flows[-1]
    assert list(msg.name) == LINES and len(msg.effort) == 3
    assert max(msg.effort) <= 60e3 and min(msg.effort) > 1e3          # read-back, Pa
    assert all(e["value"] != 500.0 for e in rig.journal if e["call"] == "fgt_set_pressure")
    harness.spin_until(lambda: probe.diags and probe.last_diag()[1] ==
                       "vendor flow regulation running", what="diagnostics")
    assert probe.last_diag()[2]["regulation"] == "vendor_flow"
    probe.setpoint = None                      # the setpoint source dies
    harness.spin_until(lambda: probe.diags and probe.last_diag()[0] == 2, timeout_s=10,
                       what="ERROR on /diagnostics")
    assert "watchdog: no flow setpoint" in probe.last_diag()[1]
    assert all(c.regulation is None for c in rig.pressure_channels)
