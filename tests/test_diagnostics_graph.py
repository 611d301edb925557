"""/diagnostics as diagnostic_updater publishes it: ``node: task`` names, device
ids, per-topic frequency and stamp checks, sim-time stamps, a quiet start-up."""

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from ros_harness import CONFIG, RosHarness

from microflu_common import ros_edge as rc
from microflu_estimator.kalman_node import KalmanNode
from microflu_plant.plant_node import PlantNode

FREQ_KEYS = {"Events in window", "Events since startup", "Duration of window (s)",
             "Actual frequency (Hz)", "Target frequency (Hz)",
             "Minimum acceptable frequency (Hz)", "Maximum acceptable frequency (Hz)"}
STAMP_KEYS = {"Earliest timestamp delay:", "Latest timestamp delay:",
              "Earliest acceptable timestamp delay:", "Latest acceptable timestamp delay:",
              "Late diagnostic update count:", "Early diagnostic update count:",
              "Zero seen diagnostic update count:"}


@pytest.fixture
def harness():
    with RosHarness() as h:
        yield h


def _reports(harness):
    reports = []
    probe = harness.node("diag_probe")
    probe.create_subscription(DiagnosticArray, rc.DIAGNOSTICS, reports.append, 10)
    harness.spin_until(lambda: probe.count_publishers(rc.DIAGNOSTICS) > 0, what="diagnostics")
    return reports


def _update(harness, node, reports) -> DiagnosticArray:
    n = len(reports)
    node.diagnostics.update()
    harness.spin_until(lambda: len(reports) > n, what="a diagnostics message")
    return reports[-1]


def test_plant_statuses_names_ids_topic_checks_and_sim_stamps(harness):
    plant = harness.add(PlantNode, parameters={
        "bench_file": str(CONFIG / "bench.yaml"), "clock_mode": "sim", "lockstep": False,
        "noise_std_m3_s": 0.0, "sensor_rate_hz": 10.0})
    reports = _reports(harness)
    harness.spin_until(lambda: plant.sim_time_ns > 3_000_000_000, timeout_s=60,
                       what="3 s of simulated time")
    arr = _update(harness, plant, reports)
    by_name = {s.name: s for s in arr.status}
    assert sorted(by_name) == ["plant: /flow_rates topic status",
                               "plant: /pressure_commands topic status",
                               "plant: simulated bench"]
    assert {s.hardware_id for s in arr.status} == {"bench.yaml"}
    flow = {kv.key: kv.value for kv in by_name["plant: /flow_rates topic status"].values}
    assert FREQ_KEYS | STAMP_KEYS <= set(flow)
    assert int(flow["Events since startup"]) >= 30            # every sample counted
    assert flow["Target frequency (Hz)"] == "10.000000"
    # nothing commands the plant: diagnostic_updater's ERROR for that topic only
    commands = by_name["plant: /pressure_commands topic status"]
    assert commands.level == rc.ERROR and commands.message.startswith("No events recorded.")
    assert by_name["plant: simulated bench"].level != rc.ERROR
    # sim mode: stamped with the simulation time, not the wall clock
    stamp_ns = rc.stamp_to_ns(arr.header.stamp)
    assert 3_000_000_000 <= stamp_ns <= plant.sim_time_ns


def test_kalman_waits_for_its_first_measurement_without_error(harness):
    kalman = harness.add(KalmanNode, parameters={
        "bench_file": str(CONFIG / "bench.yaml"), "measurement_timeout_error_s": 2.0})
    reports = _reports(harness)
    assert kalman.diagnostics.name == "kalman: kalman filter"
    own = next(s for s in _update(harness, kalman, reports).status
               if s.name == kalman.diagnostics.name)
    assert own.level == rc.OK and own.message == "waiting for first measurement"
    assert own.hardware_id == "none"
    kalman._start_wall -= 5.0           # 5 s since start: past the 2 s error timeout
    own = next(s for s in _update(harness, kalman, reports).status
               if s.name == kalman.diagnostics.name)
    assert own.level == rc.WARN and "waiting for first measurement" in own.message
    kalman._start_wall -= 30.0          # past the start-up grace period (10 s): now ERROR
    own = next(s for s in _update(harness, kalman, reports).status
               if s.name == kalman.diagnostics.name)
    assert own.level == rc.ERROR and "no measurement since start" in own.message
    names = {s.name for s in reports[-1].status}
    assert {"kalman: /flow_rates topic status", "kalman: /state_estimate topic status"} <= names


def test_a_topic_the_node_does_not_use_is_refused(harness):
    plant = harness.add(PlantNode, parameters={
        "bench_file": str(CONFIG / "bench.yaml"), "clock_mode": "sim", "lockstep": False})
    with pytest.raises(ValueError, match="plant has no publisher or subscription on "
                                         "'/nothing' to check"):
        plant.diagnostics.watch("nothing", 1.0)
