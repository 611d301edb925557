"""kalman_node against the topic contract: with plant_node in simulated time
its estimates track the plant's true states; the node is the core plus message
conversion (same numbers as the core on the same data); bad, duplicate,
missing and backward measurements; gap diagnostics; live retuning."""

import functools
import math
import re

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from microflu_estimator.kalman import (KalmanFilter, initial_covariance,
                                       paper_measurement_noise, paper_process_noise)
from microflu_common.regulator_model import RegulatorModel
from microflu_common.topics import REGULATOR_MODEL
from microflu_estimator.adoption import bench_regulator_models
from microflu_estimator.kalman_node import KalmanNode
from microflu_estimator.kalman_params import TABLE, build_filter, tuning
from microflu_common import ros_edge as rc
from microflu_plant.bench import load_bench
from microflu_plant.plant_node import PlantNode
from microflu_plant.simplified_model import SimplifiedModel
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_harness import CONFIG, RosHarness, start_node, stop_node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

BENCH_FILE = str(CONFIG / "bench.yaml")
BENCH = load_bench(BENCH_FILE)
LINES = BENCH.line_names
MODEL = SimplifiedModel(BENCH)
T = 0.1
NOISE_STD = 1.0e-10
REG_IDX = MODEL.regulator_pressure_indices
PRESSURE_IDX = np.r_[MODEL.n_outputs + 1, REG_IDX]          # P_M, P_reg per line


def _schedule(t: float) -> np.ndarray:
    steps = [(0.0, [5000.0, 4000.0, 3000.0]), (3.0, [8000.0, 2000.0, 6000.0]),
             (6.0, [3000.0, 7000.0, 4000.0]), (9.0, [6000.0, 6000.0, 9000.0])]
    return np.array([v for t0, v in steps if t0 <= t + 1e-9][-1])


@pytest.fixture
def harness():
    with RosHarness() as h:
        yield h


class Recorder:
    """Keeps the last message per stamp of each subscribed topic."""

    def __init__(self, node: Node, topics):
        self.data = {topic: {} for topic, _ in topics}
        for topic, qos in topics:
            node.create_subscription(JointState, topic, functools.partial(self._store, topic),
                                     qos)

    def _store(self, topic, msg):
        self.data[topic][rc.stamp_to_ns(msg.header.stamp)] = msg


def _true_flows_and_pressures(msg: JointState):
    idx = {name: k for k, name in enumerate(msg.name)}
    x = np.asarray(msg.position)
    q = np.array([x[idx[f"{line}.q_line"]] for line in LINES])
    p = np.array([x[idx["p_junction"]]] + [x[idx[f"{line}.p_reg"]] for line in LINES])
    return q, p


def _check_against_truth(truth: dict, states: dict, flows: dict, after_s: float = 1.0):
    stamps = sorted(s for s in states if s in truth and s in flows and s >= after_s * 1e9)
    assert len(stamps) >= 30, f"only {len(stamps)} estimates matched plant states"
    flow_err, p_err, p_true, p_std = [], [], [], []
    for s in stamps:
        q, p = _true_flows_and_pressures(truth[s])
        est = states[s]
        assert list(est.name) == list(MODEL.state_names)
        x, std = np.asarray(est.position), np.asarray(est.velocity)
        np.testing.assert_array_equal(np.asarray(flows[s].velocity), x[:MODEL.n_outputs])
        np.testing.assert_array_equal(np.asarray(flows[s].effort), x[REG_IDX])
        flow_err.append(x[:MODEL.n_outputs] - q)
        p_err.append(x[PRESSURE_IDX] - p)
        p_true.append(p)
        p_std.append(std[PRESSURE_IDX])
    flow_rms = np.sqrt(np.mean(np.square(flow_err), axis=0))
    assert np.all(flow_rms < 0.5 * NOISE_STD), f"flow RMS errors {flow_rms} m^3/s"
    p_err, p_true = np.array(p_err), np.array(p_true)
    rel_rms = np.sqrt(np.mean(p_err ** 2, axis=0) / np.mean(p_true ** 2, axis=0))
    assert np.all(rel_rms < 0.05), f"RMS pressure errors {rel_rms} (P_M, P_reg)"
    assert np.all(np.abs(p_err) < 3 * np.array(p_std))   # inside the filter's own 3 sigma


#: the hand-fed tests stamp samples at 0..11 s: a simulated clock that never
#: starts (no /clock) reads 0, for which the gate does not check stamps; their
#: flows do not follow their commands (a plant would), so the innovation gate
#: is off.  The gate's own tests: microflu_estimator/test/test_gate.py (core)
#: and tests/test_faults.py (graph).
SYNTHETIC = {"use_sim_time": True, "nis_gate_quantile": 1.0}


# ----------------------------------------------------------------- graph
def test_tracks_the_simulated_plant_in_lockstep_sim_time(harness):
    harness.add(PlantNode, parameters={
        "bench_file": BENCH_FILE, "clock_mode": "sim", "lockstep": True,
        "noise_std_m3_s": NOISE_STD, "seed": 7, "start_wait_s": 0.3,
        "sim_duration_s": 12.0})
    kalman = harness.add(KalmanNode, parameters={"bench_file": BENCH_FILE,
                                                 "use_sim_time": True})
    ctrl = harness.node("test_controller")
    cmd_pub = ctrl.create_publisher(JointState, rc.PRESSURE_COMMANDS, rc.COMMAND_QOS)

    def answer(msg):   # a controller: answers each estimate with the schedule
        t = rc.stamp_to_seconds(msg.header.stamp)
        cmd_pub.publish(rc.joint_state(msg.header.stamp, LINES, effort=_schedule(t)))

    ctrl.create_subscription(JointState, rc.STATE_ESTIMATE, answer, rc.COMMAND_QOS)
    rec = Recorder(ctrl, [(rc.PLANT_STATE, rc.COMMAND_QOS), (rc.STATE_ESTIMATE, rc.COMMAND_QOS),
                          (rc.FLOW_ESTIMATE, rc.COMMAND_QOS)])
    harness.spin_until(lambda: min(max(rec.data[topic], default=0) for topic in rec.data)
                       >= 11.9e9, timeout_s=60, what="12 s of simulated estimates")
    _check_against_truth(rec.data[rc.PLANT_STATE], rec.data[rc.STATE_ESTIMATE],
                         rec.data[rc.FLOW_ESTIMATE])
    # reliable, one estimate per measurement, stamped like it, none skipped
    assert kalman.timeline.skipped_measurements == 0 and kalman.timeline.resets == 0
    assert kalman.timeline.missing_samples == 0
    stamps = sorted(rec.data[rc.STATE_ESTIMATE])
    assert np.all(np.diff(stamps) == int(T * 1e9))
    status = kalman.diagnostics.update()
    assert status.level == rc.OK
    assert math.isfinite(float({kv.key: kv.value for kv in status.values}["nis_mean"]))


def test_installed_executable_with_the_params_file(harness, tmp_path):
    """plant_node and kalman_node as processes (as scripts/plant.sh and
    scripts/kalman.sh start them), this test as the controller."""
    plant = start_node("microflu_plant", "plant_node", "--params-file",
                       str(CONFIG / "plant.yaml"), "-p", f"bench_file:={BENCH_FILE}",
                       "-p", "clock_mode:=sim", "-p", "sim_duration_s:=12.0",
                       "-p", "seed:=3", log=tmp_path / "plant.log")
    kalman = start_node("microflu_estimator", "kalman_node", "--params-file",
                        str(CONFIG / "kalman.yaml"), "-p", f"bench_file:={BENCH_FILE}",
                        "-p", "use_sim_time:=true", log=tmp_path / "kalman.log")
    try:
        ctrl = harness.node("test_controller")
        rec = Recorder(ctrl, [(rc.PLANT_STATE, rc.COMMAND_QOS),
                              (rc.STATE_ESTIMATE, rc.COMMAND_QOS),
                              (rc.FLOW_ESTIMATE, rc.COMMAND_QOS)])
        diagnostics = []
        ctrl.create_subscription(DiagnosticArray, rc.DIAGNOSTICS,
                                 lambda m: diagnostics.extend(
                                     s for s in m.status if s.name == "kalman: kalman filter"), 10)
        # the plant starts time once it sees a commander: discover everything first,
        # or the first estimates and commands are lost between the processes
        harness.spin_until(lambda: all(ctrl.count_publishers(t) > 0 for t in rec.data)
                           and ctrl.count_subscribers(rc.PRESSURE_COMMANDS) >= 2
                           and ctrl.count_subscribers(rc.FLOW_RATES) >= 1,
                           timeout_s=20, what="plant and kalman discovered")
        cmd_pub = ctrl.create_publisher(JointState, rc.PRESSURE_COMMANDS, rc.COMMAND_QOS)
        harness.spin_until(lambda: cmd_pub.get_subscription_count() >= 2,
                           what="commands matched by plant and kalman")
        ctrl.create_subscription(   # a controller in the loop: plant -> kalman -> us
            JointState, rc.STATE_ESTIMATE,
            lambda m: cmd_pub.publish(rc.joint_state(
                m.header.stamp, LINES, effort=_schedule(rc.stamp_to_seconds(m.header.stamp)))),
            rc.COMMAND_QOS)
        try:
            harness.spin_until(lambda: min(max(rec.data[topic], default=0) for topic in rec.data)
                               >= 11.9e9 and diagnostics, timeout_s=30,
                               what="12 s of simulated estimates and a diagnostics report")
        except TimeoutError as exc:
            last = {k: max(v, default=None) for k, v in rec.data.items()}
            values = {kv.key: kv.value for kv in diagnostics[-1].values} if diagnostics else {}
            raise TimeoutError(f"{exc}: last stamps {last}, kalman diagnostics {values}; "
                               f"plant log: {(tmp_path / 'plant.log').read_text()}; "
                               f"kalman log: {(tmp_path / 'kalman.log').read_text()}") from None
        _check_against_truth(rec.data[rc.PLANT_STATE], rec.data[rc.STATE_ESTIMATE],
                             rec.data[rc.FLOW_ESTIMATE])
        keys = {kv.key for kv in diagnostics[-1].values}
        assert {"nis_mean", "trace_p", "measurement_age_s", "skipped_measurements"} <= keys
    finally:
        stop_node(kalman)
        stop_node(plant)
    assert kalman.returncode == 0, (tmp_path / "kalman.log").read_text()


# ----------------------------------------------------------------- contract
class Feeder:
    """Publishes flow_rates and pressure_commands with chosen stamps."""

    def __init__(self, harness: RosHarness, kalman: KalmanNode):
        self.harness, self.kalman = harness, kalman
        node = harness.node("feeder")
        self.flow_pub = node.create_publisher(JointState, rc.FLOW_RATES, rc.SENSOR_QOS)
        self.cmd_pub = node.create_publisher(JointState, rc.PRESSURE_COMMANDS, rc.COMMAND_QOS)
        self.rec = Recorder(node, [(rc.STATE_ESTIMATE, rc.COMMAND_QOS),
                                   (rc.FLOW_ESTIMATE, rc.COMMAND_QOS)])
        harness.spin_until(lambda: self.flow_pub.get_subscription_count() > 0
                           and self.cmd_pub.get_subscription_count() > 0
                           and node.count_publishers(rc.STATE_ESTIMATE) > 0,
                           what="kalman_node discovered")
        harness.spin_for(0.2)

    def command(self, t: float, u) -> None:
        def received():
            return self.kalman.timeline.commands_received + self.kalman.rejected_commands

        before = received()
        self.cmd_pub.publish(rc.joint_state(rc.ns_to_stamp(int(round(t * 1e9))), LINES,
                                            effort=u))
        self.harness.spin_until(lambda: received() > before, what="command received")

    def measure(self, t: float, q, names=LINES, effort=()) -> None:
        """Publish one measurement (``effort``: pressure read-backs) and wait
        until the node has processed it (re-sent if the best-effort sample
        was lost)."""
        timeline = self.kalman.timeline
        seen = timeline.measurements + timeline.duplicate_measurements
        msg = rc.joint_state(rc.ns_to_stamp(int(round(t * 1e9))), names, velocity=q,
                             effort=effort)
        for _ in range(5):
            self.flow_pub.publish(msg)
            try:
                self.harness.spin_until(
                    lambda: timeline.measurements + timeline.duplicate_measurements > seen,
                    timeout_s=1.0, what="measurement processed")
                return
            except TimeoutError:
                continue
        raise TimeoutError(f"kalman_node never processed the measurement at {t} s")


def _core():
    return KalmanFilter(MODEL.discretize(T), paper_process_noise(MODEL, 1e-4),
                        paper_measurement_noise(MODEL), p0=initial_covariance(MODEL))


def _flows(rng, k):
    return 1e-9 * (1.0 + 0.1 * k) + rng.normal(0, NOISE_STD, len(LINES))


def test_node_is_the_core_on_the_same_data_and_survives_bad_samples(harness):
    """Every documented rule, against the core fed by hand:
    u(k-1) = latest command stamped before the measurement; NaN / wrong length /
    wrong names -> predict only; duplicate stamp -> ignored; missing samples ->
    predictions; stamp going back -> reset, then update only."""
    kalman = harness.add(KalmanNode, parameters={"bench_file": BENCH_FILE, **SYNTHETIC})
    feed = Feeder(harness, kalman)
    core = _core()
    rng = np.random.default_rng(0)
    u0, u1, u2 = np.zeros(3), np.array([6e3, 5e3, 4e3]), np.array([2e3, 9e3, 7e3])

    def check(t):
        ns = int(round(t * 1e9))
        harness.spin_until(lambda: all(ns in d for d in feed.rec.data.values()),
                           what=f"estimates stamped {t} s")
        est = feed.rec.data[rc.STATE_ESTIMATE][ns]
        np.testing.assert_allclose(est.position, core.x, rtol=1e-12, atol=1e-300)
        np.testing.assert_allclose(est.velocity, core.std(), rtol=1e-12, atol=1e-300)
        flows = feed.rec.data[rc.FLOW_ESTIMATE][ns]
        assert list(flows.name) == LINES
        np.testing.assert_allclose(flows.effort, core.x[REG_IDX], rtol=1e-12)

    y = _flows(rng, 0)
    feed.measure(10.0, y)                         # first: update only, with x0 = 0
    core.update(y)
    check(10.0)
    feed.command(10.0, u1)                        # the answer to y(10.0)
    feed.command(10.1, u2)                        # stamped at the next measurement: not yet
    for k, t in enumerate([10.1, 10.2, 10.3], start=1):
        y = _flows(rng, k)
        feed.measure(t, y)
        core.step(u1 if k == 1 else u2, y)
        check(t)
    for t, bad, names in [(10.4, [1e-9, float("nan"), 1e-9], LINES),
                          (10.5, [1e-9, 1e-9], LINES),
                          (10.6, [1e-9, 1e-9, 1e-9], ["a", "b", "c"])]:
        feed.measure(t, bad, names)
        core.step(u2, None)
        check(t)
    assert kalman.timeline.skipped_measurements == 3
    assert "names" in kalman.timeline.last_skip_reason
    status = kalman.diagnostics.update()      # the first was reported at once, alone
    assert status.level == rc.WARN and "2 measurements skipped" in status.message
    assert kalman.gate.rejected["unreadable"] == 3 and not kalman.gate.in_error
    feed.measure(10.6, _flows(rng, 7))            # duplicate stamp: ignored
    assert kalman.timeline.duplicate_measurements == 1
    u3 = np.array([3e3, 3e3, 3e3])
    feed.command(10.75, u3)
    y = _flows(rng, 8)
    feed.measure(11.0, y)                         # 10.7, 10.8, 10.9 missing
    for u in (u2, u3, u3):                        # each bridged with its own command
        core.predict(u)
    core.step(u3, y)
    check(11.0)
    assert kalman.timeline.missing_samples == 3
    y = _flows(rng, 9)
    feed.measure(2.0, y)                          # replay restart: reset, update only
    core.reset(p0=initial_covariance(MODEL))
    core.update(y)
    check(2.0)
    assert kalman.timeline.resets == 1
    y = _flows(rng, 10)
    feed.measure(2.1, y)                          # commands were cleared: initial (0) again
    core.step(u0, y)
    check(2.1)
    assert kalman.diagnostics.update().level == rc.OK


def _answered_three_samples(harness, *, command_wait_s: float, seed: int):
    """A node and a core oracle after y(0), y(0.1), y(0.2), each answered by a
    command, so the node expects an answer to y(0.2) too."""
    kalman = harness.add(KalmanNode, parameters={"bench_file": BENCH_FILE, **SYNTHETIC,
                                                 "command_wait_s": command_wait_s})
    feed = Feeder(harness, kalman)
    core = _core()
    rng = np.random.default_rng(seed)
    u = [np.array([1e3 * (k + 1), 2e3, 3e3]) for k in range(4)]
    y = [_flows(rng, k) for k in range(5)]
    feed.measure(0.0, y[0])
    core.update(y[0])
    feed.command(0.0, u[0])
    feed.measure(0.1, y[1])
    core.step(u[0], y[1])
    feed.command(0.1, u[1])
    feed.measure(0.2, y[2])                       # answered every sample so far
    core.step(u[1], y[2])
    return kalman, feed, core, u, y


def test_waits_for_the_command_an_overtaking_measurement_needs(harness):
    """Lockstep race: y(t2) arrives before the command answering y(t1).  The
    node holds y(t2) until that command comes (then uses it), or until
    command_wait_s has passed (then holds the previous command)."""
    kalman, feed, core, u, y = _answered_three_samples(harness, command_wait_s=0.3, seed=4)
    feed.flow_pub.publish(rc.joint_state(rc.ns_to_stamp(300_000_000), LINES, velocity=y[3]))
    harness.spin_until(lambda: len(kalman.timeline.pending) == 1, what="measurement held")
    assert kalman.timeline.command_waits == 1 and kalman.timeline.measurements == 3
    feed.command(0.2, u[2])                       # the late answer to y(0.2)
    core.step(u[2], y[3])
    assert kalman.timeline.measurements == 4 and len(kalman.timeline.pending) == 0
    np.testing.assert_allclose(kalman.kf.x, core.x, rtol=1e-12, atol=1e-300)
    # no answer to y(0.3) at all: after command_wait_s the held command is used
    feed.flow_pub.publish(rc.joint_state(rc.ns_to_stamp(400_000_000), LINES, velocity=y[4]))
    harness.spin_until(lambda: kalman.timeline.measurements == 5, timeout_s=5,
                       what="wait timeout")
    core.step(u[2], y[4])
    np.testing.assert_allclose(kalman.kf.x, core.x, rtol=1e-12, atol=1e-300)
    assert kalman.timeline.late_commands == 1 and kalman.timeline.command_waits == 2
    # no controller answering any more: the next measurement does not wait
    feed.measure(0.5, y[0])
    assert kalman.timeline.command_waits == 2


def test_several_overtaking_measurements_wait_in_order(harness):
    """A 10x replay: y(t3) and y(t4) both arrive before the commands that
    answer y(t2) and y(t3).  Both wait, in order, and each is processed with
    its own command once it is in."""
    kalman, feed, core, u, y = _answered_three_samples(harness, command_wait_s=2.0, seed=5)
    for k in (3, 4):
        feed.flow_pub.publish(rc.joint_state(rc.ns_to_stamp(k * 100_000_000), LINES,
                                             velocity=y[k]))
    harness.spin_until(lambda: len(kalman.timeline.pending) == 2, what="two measurements held")
    assert kalman.timeline.measurements == 3
    feed.command(0.2, u[2])                 # answers y(0.2): y(0.3) goes, y(0.4) waits
    core.step(u[2], y[3])
    assert kalman.timeline.measurements == 4 and len(kalman.timeline.pending) == 1
    feed.command(0.3, u[3])                 # answers y(0.3): y(0.4) goes
    core.step(u[3], y[4])
    assert kalman.timeline.measurements == 5 and len(kalman.timeline.pending) == 0
    assert kalman.timeline.late_commands == 0
    np.testing.assert_allclose(kalman.kf.x, core.x, rtol=1e-12, atol=1e-300)


def test_malformed_commands_are_dropped_and_counted(harness):
    kalman = harness.add(KalmanNode, parameters={"bench_file": BENCH_FILE, **SYNTHETIC})
    feed = Feeder(harness, kalman)
    feed.command(0.0, [1.0, 2.0])
    feed.command(0.0, [1.0, float("inf"), 2.0])
    assert kalman.rejected_commands == 2 and kalman.timeline.commands_received == 0


def test_measurement_gap_goes_warn_then_error_then_recovers(harness):
    kalman = harness.add(KalmanNode, parameters={
        "bench_file": BENCH_FILE, **SYNTHETIC, "measurement_timeout_warn_s": 0.3,
        "measurement_timeout_error_s": 0.8})
    feed = Feeder(harness, kalman)
    reports = []
    probe = harness.node("diag_probe")
    probe.create_subscription(DiagnosticArray, rc.DIAGNOSTICS, lambda m: reports.extend(
        s for s in m.status if s.name == kalman.diagnostics.name), 10)
    harness.spin_until(lambda: probe.count_publishers(rc.DIAGNOSTICS) > 0, what="diagnostics")
    harness.spin_for(0.2)

    def report():
        n = len(reports)
        kalman.diagnostics.update()
        harness.spin_until(lambda: len(reports) > n, what="diagnostics message")
        return reports[-1]

    feed.measure(1.0, _flows(np.random.default_rng(1), 0))
    assert report().level == rc.OK
    harness.spin_for(0.4)
    warn = report()
    assert warn.level == rc.WARN and "no measurement for" in warn.message
    harness.spin_for(0.5)
    error = report()
    assert error.level == rc.ERROR and "no measurement for" in error.message
    values = {kv.key: kv.value for kv in error.values}
    assert float(values["measurement_gap_wall_s"]) > 0.8
    feed.measure(1.1, _flows(np.random.default_rng(1), 1))
    assert report().level == rc.OK


# ----------------------------------------------------------------- parameters
@pytest.mark.parametrize("name, value, match", [
    ("beta", 0.0, "beta must be finite and > 0"),
    ("r_diag_m6_s2", [1e-20, 1e-20], r"'r_diag_m6_s2' has 2 values, expected 3 \(one per line"),
    ("r_diag_m6_s2", [1e-20, -1e-20, 1e-20], "must be > 0"),
    ("q_flow_diag_m6_s2", [1e-20, 1e-20, 1e-20], "q_flow_diag .* must be 4 numbers"),
    ("q_pressure_diag", [-1.0] * 9, "must be >= 0"),
    # refused by the table, or by rclpy's type check when the list is declared typed
    ("q_pressure_diag", "paper", "'q_pressure_diag' must be a list of numbers|Wrong parameter"),
    ("measurement_timeout_warn_s", "soon", "expected 'Type.DOUBLE' got 'Type.STRING'"),
    ("initial_flow_variance_m6_s2", -1e-18, "initial flow_variance must be finite and > 0"),
    ("measurement_timeout_error_s", 0.1, "measurement_timeout_warn_s .* <= "),
    ("initial_command_pa", [1.0, 2.0], "'initial_command_pa' has 2 values, expected 3"),
    ("initial_command_pa", [1.0, float("nan"), 2.0], "'initial_command_pa' entry must be"),
])
def test_invalid_tuning_is_rejected_and_nothing_changes(harness, name, value, match):
    kalman = harness.add(KalmanNode, parameters={"bench_file": BENCH_FILE})
    before = kalman.get_parameter(name).value
    q, r = kalman.kf.q, kalman.kf.r
    result = kalman.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful
    assert re.search(match, result.reason), result.reason
    assert kalman.get_parameter(name).value == before
    np.testing.assert_array_equal(kalman.kf.q, q)
    np.testing.assert_array_equal(kalman.kf.r, r)


def test_live_retuning_takes_effect_at_the_next_step(harness):
    kalman = harness.add(KalmanNode, parameters={"bench_file": BENCH_FILE, **SYNTHETIC})
    feed = Feeder(harness, kalman)
    core = _core()
    rng = np.random.default_rng(2)
    y = _flows(rng, 0)
    feed.measure(0.0, y)
    core.update(y)
    assert kalman.set_parameters([Parameter("beta", value=1e-2),
                                  Parameter("r_diag_m6_s2", value=[2e-20, 1e-20, 3e-20])]
                                 )[0].successful
    q_new = paper_process_noise(MODEL, 1e-2)
    np.testing.assert_array_equal(kalman.kf.q, q_new)
    core.set_noise(q_new, np.diag([2e-20, 1e-20, 3e-20]))
    y = _flows(rng, 1)
    feed.measure(0.1, y)
    core.step(np.zeros(3), y)
    np.testing.assert_allclose(kalman.kf.x, core.x, rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(kalman.kf.p, core.p, rtol=1e-12, atol=1e-300)
    # the paper's real-rig tuning, then back to the beta form
    rig_q = [50.0e-20, 1.0e-20, 10.0e-20, 100.0e-20]
    rig_p = [10.0e5] * 4 + [1.0e5] * 5
    assert all(r.successful for r in kalman.set_parameters(
        [Parameter("q_flow_diag_m6_s2", value=rig_q),
         Parameter("q_pressure_diag", value=rig_p)]))
    np.testing.assert_array_equal(np.diag(kalman.kf.q), rig_q + rig_p)
    back = Parameter("q_flow_diag_m6_s2", Parameter.Type.DOUBLE_ARRAY, [])   # a typed []
    assert kalman.set_parameters([back])[0].successful
    np.testing.assert_array_equal(np.diag(kalman.kf.q)[:4], 1e-2 * np.r_[1, 1, 1, 9] * 1e-18)


def test_structural_parameters_are_read_only(harness):
    kalman = harness.add(KalmanNode, parameters={"bench_file": BENCH_FILE})
    result = kalman.set_parameters([Parameter("sample_time_s", value=0.05)])[0]
    assert not result.successful and kalman.sample_time_s == 0.1
    assert kalman.get_parameter("sample_time_s").value == 0.1


def test_params_file_tuning_is_the_papers(harness):
    import yaml
    params = yaml.safe_load((CONFIG / "kalman.yaml").read_text())["/**"]["ros__parameters"]
    kalman = harness.add(KalmanNode, parameters={"bench_file": BENCH_FILE, **params})
    np.testing.assert_array_equal(kalman.kf.q, paper_process_noise(MODEL, 1e-4))
    np.testing.assert_array_equal(kalman.kf.r, np.eye(3) * 1e-20)     # flows only
    assert kalman.sample_time_s == T


def test_bad_startup_parameters_fail_with_a_reason(harness):
    with pytest.raises(ValueError, match=r"'r_diag_m6_s2' has 2 values, expected 3"):
        harness.add(KalmanNode, parameters={"bench_file": BENCH_FILE,
                                            "r_diag_m6_s2": [1e-20, 1e-20]})


# ----------------------------------------------------------------- read-backs, models
#: the read-backs are off by default (the paper's filter)
READ_BACKS = {**SYNTHETIC, "use_pressure_measurements": True}


def _values(**changes):
    v = TABLE.defaults(BENCH)
    v.update(READ_BACKS, **changes)
    return TABLE.check({k: v[k] for k in TABLE.names}, len(LINES))


def test_read_backs_in_flow_rates_effort_are_measurements(harness):
    """The node is the core with read-backs on the same data: effort in line
    order, in another name order, with a NaN line, and empty (flows only);
    an absurd read-back is dropped and counted; NIS split in the diagnostics."""
    kalman = harness.add(KalmanNode, parameters={"bench_file": BENCH_FILE, **READ_BACKS})
    feed = Feeder(harness, kalman)
    core = build_filter(MODEL, tuning(MODEL, _values()), T)
    rng = np.random.default_rng(4)
    p = np.array([5.0e3, 4.0e3, 3.0e3])
    feed.measure(0.0, y := _flows(rng, 0), effort=p)
    core.update(np.r_[y, p])
    for k, (names, effort, seen) in enumerate([
            (LINES, p + 10.0, p + 10.0),
            (LINES[::-1], (p + 20.0)[::-1], p + 20.0),
            (LINES, [p[0], float("nan"), p[2]], [p[0], np.nan, p[2]]),
            (LINES, [], [np.nan] * 3),
            (LINES, [p[0], 1.0e7, p[2]], [p[0], np.nan, p[2]])], start=1):
        y = _flows(rng, k)
        feed.measure(0.1 * k, y if names == LINES else y[::-1], names=names, effort=effort)
        core.step(np.zeros(3), np.r_[y, seen])
        np.testing.assert_allclose(kalman.kf.x, core.x, rtol=1e-12, atol=1e-300)
        np.testing.assert_allclose(kalman.kf.p, core.p, rtol=1e-12, atol=1e-300)
    values = {kv.key: kv.value for kv in kalman.diagnostics.update().values}
    assert values["pressure_rejected_bounds"] == "1" and float(values["nis_flow_expected"]) == 3
    assert values["pressure_incomplete_samples"] == "2" and values["nis_pressure_samples"] == "5"


def test_read_backs_off_is_the_papers_filter(harness):
    kalman = harness.add(KalmanNode, parameters={"bench_file": BENCH_FILE, **SYNTHETIC})
    feed = Feeder(harness, kalman)
    core = _core()
    y = _flows(np.random.default_rng(5), 0)
    feed.measure(0.0, y, effort=[5.0e3, 4.0e3, 3.0e3])
    core.update(y)
    np.testing.assert_array_equal(kalman.kf.x, core.x)
    assert kalman.kf.n_outputs == 3


def _publish_model(harness, kalman, msg) -> None:
    node = harness.node(f"model_pub_{id(msg)}")
    pub = node.create_publisher(Float64MultiArray, REGULATOR_MODEL, rc.LATCHED_QOS)
    ad = kalman.adopter
    before = ad.adoptions + ad.refusals + ad.unchanged + ad.ignored
    pub.publish(msg)
    harness.spin_until(lambda: ad.adoptions + ad.refusals + ad.unchanged + ad.ignored > before,
                       what="regulator_model handled")


def test_regulator_model_is_adopted_with_an_order_change(harness):
    kalman = harness.add(KalmanNode, parameters={"bench_file": BENCH_FILE, **READ_BACKS})
    feed = Feeder(harness, kalman)
    rng = np.random.default_rng(6)
    p = np.array([5.0e3, 4.0e3, 3.0e3])
    for k in range(5):
        feed.measure(0.1 * k, _flows(rng, k), effort=p)
    flows_before = kalman.kf.x[:4].copy()
    models = bench_regulator_models(BENCH)
    models[0] = RegulatorModel(1.0, (0.3, 0.02))                      # 3rd -> 2nd order
    _publish_model(harness, kalman, rc.regulator_model_msg(LINES, models))
    assert kalman.adopter.adoptions == 1 and kalman.kf.n_states == MODEL.n_states - 1
    assert kalman.model.bench.regulator_orders == [2, 2, 3]
    np.testing.assert_array_equal(kalman.kf.x[:4], flows_before)
    assert kalman.kf.x[kalman.model.regulator_pressure_indices[0]] == p[0]   # from read-back
    feed.measure(0.5, _flows(rng, 5), effort=p)
    estimates = feed.rec.data[rc.STATE_ESTIMATE]
    harness.spin_until(lambda: int(0.5e9) in estimates, what="the estimate of 0.5 s")
    est = estimates[int(0.5e9)]
    assert list(est.name) == list(kalman.model.state_names) and len(est.position) == 12
    values = {kv.key: kv.value for kv in kalman.diagnostics.update().values}
    assert values["regulator_model_adoptions"] == "1" and values["regulator_orders"] == "[2, 2, 3]"
    _publish_model(harness, kalman, rc.regulator_model_msg(LINES, models))   # the same again
    assert kalman.adopter.unchanged == 1 and kalman.adopter.adoptions == 1


def test_a_bad_regulator_model_is_refused_with_a_warning(harness):
    kalman = harness.add(KalmanNode, parameters={"bench_file": BENCH_FILE, **SYNTHETIC})
    feed = Feeder(harness, kalman)
    feed.measure(0.0, _flows(np.random.default_rng(7), 0))
    kalman.diagnostics.update()
    reports = []
    probe = harness.node("diag_probe")
    probe.create_subscription(DiagnosticArray, rc.DIAGNOSTICS, lambda m: reports.extend(
        s for s in m.status if s.name == kalman.diagnostics.name), 10)
    harness.spin_until(lambda: probe.count_publishers(rc.DIAGNOSTICS) > 0, what="diagnostics")
    f = kalman.kf
    msg = rc.regulator_model_msg(LINES, bench_regulator_models(BENCH))
    data = list(msg.data)
    data[1:4] = [0.1, 0.001, 1.0]                                        # unstable
    msg.data = data
    _publish_model(harness, kalman, msg)
    assert kalman.adopter.refusals == 1 and kalman.kf is f
    harness.spin_until(lambda: any(r.level == rc.WARN and "not a stable regulator" in r.message
                                   for r in reports), what="the refusal's WARN at once")
    other = rc.regulator_model_msg(["a", "b", "c"], bench_regulator_models(BENCH))
    _publish_model(harness, kalman, other)
    assert kalman.adopter.refusals == 2 and "this bench has" in kalman.adopter.last_refusal
    assert kalman.set_parameters([Parameter("adopt_regulator_models", value=False)])[0].successful
    _publish_model(harness, kalman, rc.regulator_model_msg(LINES, [
        RegulatorModel(1.0, (0.1,))] * 3))
    assert kalman.adopter.ignored == 1 and kalman.kf is f


def test_start_up_without_measurements_is_waiting_not_error(harness):
    kalman = harness.add(KalmanNode, parameters={"bench_file": BENCH_FILE,
                                                 "measurement_timeout_warn_s": 0.2,
                                                 "measurement_timeout_error_s": 0.3,
                                                 "startup_grace_s": 0.6})
    status = kalman.diagnostics.update()
    assert status.level == rc.OK and status.message == "waiting for first measurement"
    harness.spin_for(0.35)
    status = kalman.diagnostics.update()
    assert status.level == rc.WARN and "waiting for first measurement" in status.message
    harness.spin_for(0.4)
    status = kalman.diagnostics.update()
    assert status.level == rc.ERROR and "no measurement since start" in status.message
