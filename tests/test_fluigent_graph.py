"""The hardware graph on the fake SDK: scripts/hardware_graph.sh starts
fluigent_node, kalman_node, mpc_node and the recorder node by node, exactly as
on the bench (same scripts, same params files as the simulated graph; only the
plant node is replaced by the driver).  The fake's channels are backed by the
project's plant model; once the graph runs at rest, the setpoints are stepped
to 1/2/3 uL/s through mpc's parameter service (as `ros2 param set` does) and the
loop must track them, rising about as fast as the regulators themselves;
Ctrl-C (SIGINT) must leave the regulators at the safe pressure, fgt_close'd,
and a finished bag."""

import signal
import subprocess

import numpy as np
import pytest
from fluigent_testing import fake_env, read_journal  # the fake SDK (conftest.py: sys.path)
from microflu_common import ros_edge as rc
from microflu_common.units import m3_s_to_ul_s
from microflu_plant.bench import load_bench
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from ros_harness import CONFIG, ROOT, RosHarness
from sensor_msgs.msg import JointState

SCRIPTS = ROOT / "scripts"
NEEDED = ["fluigent.sh", "kalman.sh", "mpc.sh", "recorder.sh", "hardware_graph.sh"]
missing = [s for s in NEEDED if not (SCRIPTS / s).exists()]
pytestmark = pytest.mark.skipif(bool(missing), reason=f"scripts not there yet: {missing}")

SETPOINTS_UL_S = np.array([1.0, 2.0, 3.0])
#: the rise is measured on a 5-sample (0.5 s) moving average, which lags its newest
#: sample by 2 samples (0.2 s), and the MPC uses new setpoints from its next step (<= 0.1 s)
LOOP_DELAY_S = 0.2 + 0.1


def regulator_rise_s(coeffs, fraction: float = 0.9) -> float:
    """First time the unit step response of a regulator ``u = P + c1 P' + c2 P''
    (+ c3 P''')`` reaches ``fraction``: scipy on the bench's coefficients, so
    independent of the driver, the controller and the fake."""
    from scipy import signal
    t = np.linspace(0.0, 10.0 * coeffs[0], 20001)
    _, y = signal.step(signal.lti([1.0], [*reversed(coeffs), 1.0]), T=t)
    return float(t[np.argmax(y >= fraction)])


def test_regulator_rise_oracle_on_first_order():
    # 1 / (1 + tau s): 90 % at tau ln 10
    assert regulator_rise_s([0.35]) == pytest.approx(0.35 * np.log(10.0), abs=1e-3)


def _start_graph(tmp_path, run_dir, journal) -> subprocess.Popen:
    env = fake_env({
        "instruments": [{"type": "LineUP", "serial": 1001, "pressure_channels": 3,
                         "sensor_channels": 3, "pressure_max_mbar": 2000.0}],
        "plant": {"bench_file": str(CONFIG / "bench.yaml"), "noise_std_m3_s": 1.0e-10,
                  "seed": 0},
        "journal": str(journal)})
    env["FLUIGENT_ARGS"] = "-p watchdog_timeout_s:=0.8"  # per-node args pass through
    log = open(tmp_path / "graph.log", "w")
    return subprocess.Popen(["bash", str(SCRIPTS / "hardware_graph.sh"), "--run-dir",
                             str(run_dir)], stdout=log, stderr=subprocess.STDOUT, env=env,
                            start_new_session=True)


def _listen(h, flows: list, commands: list):
    """A node recording (stamp, flows in uL/s) and (stamp, commands in Pa)."""
    node = h.node("listener")
    node.create_subscription(
        JointState, rc.FLOW_RATES,
        lambda m: flows.append((rc.stamp_to_seconds(m.header.stamp),
                                m3_s_to_ul_s(np.array(m.velocity)))), rc.SENSOR_QOS)
    node.create_subscription(
        JointState, rc.PRESSURE_COMMANDS,
        lambda m: commands.append((rc.stamp_to_seconds(m.header.stamp), np.array(m.effort))),
        rc.COMMAND_QOS)
    return node


def _step_setpoints(h, node) -> float:
    """Set the MPC's setpoints as `ros2 param set` does; return the time of the request."""
    client = node.create_client(SetParameters, "/mpc/set_parameters")
    h.spin_until(client.service_is_ready, timeout_s=30, what="mpc's parameter service")
    h.spin_for(3.0)  # at rest for a while (past the estimator's start transient)
    request = SetParameters.Request(parameters=[Parameter(
        "flow_setpoints_ul_s", value=SETPOINTS_UL_S.tolist()).to_parameter_msg()])
    t_step = node.get_clock().now().nanoseconds * 1e-9
    future = client.call_async(request)
    h.spin_until(future.done, timeout_s=10, what="the setpoint change")
    assert future.result().results[0].successful, future.result().results[0].reason
    return t_step


def _run_step_and_stop(tmp_path, run_dir, journal):
    """The graph at rest, the setpoint step, 8 s of closed loop, then Ctrl-C."""
    proc = _start_graph(tmp_path, run_dir, journal)
    flows, commands = [], []
    try:
        with RosHarness() as h:
            node = _listen(h, flows, commands)
            h.spin_until(lambda: commands and flows, timeout_s=90,
                         what="the graph running (commands and flows)")
            t_step = _step_setpoints(h, node)
            h.spin_until(lambda: flows[-1][0] > t_step + 8.0 or proc.poll() is not None,
                         timeout_s=60, what="8 s of closed-loop flows after the step")
            assert proc.poll() is None, (tmp_path / "graph.log").read_text()[-3000:]
        proc.send_signal(signal.SIGINT)  # Ctrl-C
        assert proc.wait(60) == 0, (tmp_path / "graph.log").read_text()[-3000:]
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(30)
    return flows, commands, t_step


def _rise_times_s(t, q, t_step) -> np.ndarray:
    """Per line, the first time after ``t_step`` that the 0.5 s moving average of
    the flows passes 90 % of the setpoint (every line must get there)."""
    after = t >= t_step
    kernel = np.ones(5) / 5
    smooth = np.array([np.convolve(q[after, k], kernel, "valid") for k in range(3)]).T
    t_s = t[after][4:]
    reached = smooth >= 0.9 * SETPOINTS_UL_S
    assert reached.any(axis=0).all(), smooth.max(axis=0)
    return np.array([t_s[np.argmax(reached[:, k])] - t_step for k in range(3)])


@pytest.mark.slow  # 17 s on the 2-core machine
def test_graph_tracks_a_step_against_the_fake_hardware(tmp_path):
    run_dir, journal = tmp_path / "run", tmp_path / "journal.jsonl"
    flows, commands, t_step = _run_step_and_stop(tmp_path, run_dir, journal)
    out = (tmp_path / "graph.log").read_text()
    t = np.array([f[0] for f in flows])
    q = np.array([f[1] for f in flows])  # uL/s
    # it was a step from (near) rest: at setpoint 0 the MPC with noisy flows and u >= 0
    # holds a small positive bias (seen 0.05-0.4 uL/s), well below the setpoints ...
    before = q[(t < t_step) & (t > t_step - 1.0)]
    assert len(before) >= 3 and np.all(np.abs(before.mean(axis=0)) < 0.5), before.mean(axis=0)
    # ... tracked: the last 2 s average on the setpoints (noise 0.1 uL/s per sample)
    tail = q[t > t[-1] - 2.0]
    assert len(tail) >= 10
    np.testing.assert_allclose(tail.mean(axis=0), SETPOINTS_UL_S, atol=0.05, rtol=0.03)
    # the regulators are the slowest element and the MPC (alpha = 1e-7) drives them hard:
    # the flows rise about as fast as the regulators' own step response, plus the loop's
    # delays (seen 0.8-0.9 s against 0.95 / 0.79 / 0.95 s); a factor 2 either way allows
    # for a loaded machine, and still catches a loop that is instantaneous (flows not from
    # the plant) or sluggish (stale commands, a watchdog ramp)
    t90 = _rise_times_s(t, q, t_step)
    bench = load_bench(CONFIG / "bench.yaml")
    expected = np.array([regulator_rise_s(c) for c in bench.regulators]) + LOOP_DELAY_S
    assert np.all(t90 >= 0.5 * expected) and np.all(t90 <= 2.0 * expected), (t90, expected)
    # the commands stayed inside the envelope, and so did what reached the SDK
    assert max(c.max() for _, c in commands) <= 150e3
    j = read_journal(journal)
    assert max(e["value"] for e in j if e["call"] == "fgt_set_pressure") <= 1500.0
    # Ctrl-C: safe pressure on every channel, then fgt_close, driver stopped first
    assert j[-1]["call"] == "fgt_close"
    assert [(e["call"], e["value"]) for e in j[-4:-1]] == [("fgt_set_pressure", 0.0)] * 3
    assert out.index("stopping fluigent") < out.index("stopping mpc") \
        < out.index("stopping kalman") < out.index("stopping recorder")
    assert "Traceback" not in out, out[max(out.find("Traceback") - 500, 0):][:6000]
    assert "watchdog 0.8 s" in (run_dir / "fluigent.log").read_text()
    # the recorder finished its bag in the run folder
    bags = list(run_dir.glob("*/metadata.yaml"))
    assert len(bags) == 1 and "flow_rates" in bags[0].read_text()
    assert list(bags[0].parent.glob("*.mcap"))
