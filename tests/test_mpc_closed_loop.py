"""Acceptance of the MPC through the ROS nodes, in simulated time.

The graph is ``plant_node`` (full nonlinear plant, ``clock_mode: sim``,
lockstep) -> ``kalman_node`` -> ``mpc_node`` (both ``use_sim_time``), all in
one executor; a probe node records ``flow_rates``, ``plant_state``,
``pressure_commands`` and ``flow_setpoints``; a client node changes the
controller's parameters through the standard parameter services
(``AsyncParameterClient``), as ``ros2 param set /mpc ...`` would.

Settling: a line has settled when its flow stays within 2 % of the setpoint
(step from rest); the time is that of the first sample after the last one
outside the band.  Every run also checks that no command left
``[pressure_min_pa, pressure_max_pa]`` or moved faster than the rate limit.
Run with ``-s`` to see the figures.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from microflu_estimator.kalman_node import KalmanNode
from microflu_common import ros_edge as rc
from microflu_plant.bench import load_bench
from microflu_plant.full_model import FullModel
from microflu_plant.plant_node import PlantNode
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from ros_harness import CONFIG, RosHarness
from sensor_msgs.msg import JointState

from microflu_mpc.mpc_node import MPCNode
from microflu_mpc.mpc_params import TABLE as MPC_TABLE

BENCH_FILE = str(CONFIG / "bench.yaml")
BENCH = load_bench(BENCH_FILE)
FULL = FullModel(BENCH)
T = MPC_TABLE.defaults(BENCH)["sample_time_s"]   # the paper's 0.1 s
STEP = np.array([1.0, 2.0, 3.0])          # uL/s, the steps


def settle_time(t: np.ndarray, y: np.ndarray, target: float, band: float = 0.02) -> float:
    """First sample time after which ``|y - target| <= band |target|`` for good."""
    outside = np.flatnonzero(np.abs(y - target) > band * abs(target))
    if not len(outside):
        return round(float(t[0]), 3)
    return round(float(t[outside[-1] + 1]), 3) if outside[-1] + 1 < len(t) else math.inf


class Loop:
    """One closed-loop run; arrays are in uL/s, Pa and s (sim time)."""

    def __init__(self, harness: RosHarness, *, duration_s: float, noise: float = 0.0,
                 seed: int = 0, mpc: dict | None = None):
        self.h = harness
        self.duration_s = duration_s
        self.plant = harness.add(PlantNode, parameters={
            "bench_file": BENCH_FILE, "clock_mode": "sim", "lockstep": True,
            "noise_std_m3_s": noise, "seed": seed, "start_wait_s": 0.2,
            "sim_duration_s": duration_s})
        self.kalman = harness.add(KalmanNode, parameters={"bench_file": BENCH_FILE,
                                                          "use_sim_time": True})
        params = {"bench_file": BENCH_FILE, "use_sim_time": True,
                  "flow_setpoints_ul_s": STEP.tolist()}
        params.update(mpc or {})
        self.mpc = harness.add(MPCNode, parameters=params)
        self.probe = harness.node("probe")
        self.probe.set_parameters([Parameter("use_sim_time", value=True)])
        self.flows, self.true_flows, self.commands, self.setpoints = [], [], [], []
        sub = self.probe.create_subscription
        sub(JointState, rc.FLOW_RATES, lambda m: self.flows.append(
            (rc.stamp_to_seconds(m.header.stamp), list(m.velocity))), rc.SENSOR_QOS)
        sub(JointState, rc.PLANT_STATE, lambda m: self.true_flows.append(
            (rc.stamp_to_seconds(m.header.stamp),
             FULL.measured_flows(np.array(m.position)).tolist())), rc.COMMAND_QOS)
        sub(JointState, rc.PRESSURE_COMMANDS, lambda m: self.commands.append(
            (rc.stamp_to_seconds(m.header.stamp), list(m.effort))), rc.COMMAND_QOS)
        sub(JointState, rc.FLOW_SETPOINTS, lambda m: self.setpoints.append(
            (rc.stamp_to_seconds(m.header.stamp), list(m.velocity))), rc.COMMAND_QOS)
        self.client = AsyncParameterClient(self.probe, "mpc")

    # ------------------------------------------------------------ running
    def sim_time(self) -> float:
        return self.plant.sim_time_ns * 1e-9

    def run_until(self, t_s: float, on_sample=None) -> None:
        """Spin until the plant reached ``t_s``; ``on_sample(t)`` at each new sample."""
        last = [-1.0]

        def reached():
            if on_sample is not None and self.flows and self.flows[-1][0] > last[0]:
                last[0] = self.flows[-1][0]
                on_sample(last[0])
            return self.sim_time() >= t_s - 1e-9 and len(self.commands) and \
                self.commands[-1][0] >= t_s - T - 1e-9
        self.h.spin_until(reached, timeout_s=60 + 5 * t_s, what=f"sim time {t_s} s")

    def set(self, **params):
        """Set parameters through the service; returns (results, sim time of the answer)."""
        self.h.spin_until(lambda: self.client.services_are_ready(), 10, "parameter services")
        future = self.client.set_parameters([Parameter(k, value=v) for k, v in params.items()])
        self.h.spin_until(future.done, 10, f"set_parameters {params}")
        return future.result().results, self.mpc.get_clock().now().nanoseconds * 1e-9

    def set_atomically(self, **params):
        self.h.spin_until(lambda: self.client.services_are_ready(), 10, "parameter services")
        future = self.client.set_parameters_atomically(
            [Parameter(k, value=v) for k, v in params.items()])
        self.h.spin_until(future.done, 10, f"set_parameters_atomically {params}")
        return future.result().result, self.mpc.get_clock().now().nanoseconds * 1e-9

    # ------------------------------------------------------------ data
    @staticmethod
    def _arr(rows):
        t = np.array([r[0] for r in rows])
        return t, np.array([r[1] for r in rows])

    def flow(self, true: bool = False):
        t, y = self._arr(self.true_flows if true else self.flows)
        return t, y / rc.M3_S_PER_UL_S

    def command(self):
        return self._arr(self.commands)

    def check_commands(self, p_min=None, p_max=None, rate=None) -> None:
        """Every command within the bounds and the rate limit; one per period."""
        cfg = self.mpc.config
        p_min = cfg.pressure_min_pa if p_min is None else p_min
        p_max = cfg.pressure_max_pa if p_max is None else p_max
        rate = cfg.pressure_rate_max_pa_s if rate is None else rate
        t, u = self.command()
        assert np.all(np.isfinite(u))
        assert np.all(u >= p_min - 1e-9) and np.all(u <= p_max + 1e-9), (u.min(), u.max())
        du = np.diff(np.vstack([np.full((1, u.shape[1]), p_min), u]), axis=0)
        assert np.max(np.abs(du)) <= rate * T * (1 + 1e-9), np.max(np.abs(du))
        np.testing.assert_allclose(np.diff(t), T, atol=1e-6)      # no missed cycle
        assert self.plant.lockstep_timeouts == 0
        assert self.mpc.controller.last_status.fallbacks == 0


@pytest.fixture
def harness():
    with RosHarness() as h:
        yield h


def _settling(loop: Loop, targets=STEP, true=False):
    t, y = loop.flow(true)
    return [settle_time(t, y[:, i], targets[i]) for i in range(len(targets))], \
        (np.max(y, axis=0) / targets - 1.0)


# ------------------------------------------------------------------ steps
def test_steps_settle_within_1_5_s_with_overshoot_below_10_percent(harness):
    loop = Loop(harness, duration_s=6.0)
    loop.run_until(6.0)
    loop.check_commands()
    settle, overshoot = _settling(loop)
    print(f"\nnoise-free steps 0 -> {STEP.tolist()} uL/s: settling (2 %) "
          f"{[round(s, 2) for s in settle]} s, overshoot "
          f"{[round(100 * float(o), 1) for o in overshoot]} %")
    assert max(settle) <= 1.5
    assert np.all(overshoot < 0.10)
    t, y = loop.flow()
    np.testing.assert_allclose(y[t > 4.0], np.tile(STEP, (np.sum(t > 4.0), 1)), rtol=2e-3)


@pytest.mark.parametrize("offset_filter_time_s", [float("inf"), 1.0])
def test_with_noise_the_steady_state_error_averages_to_zero(harness, offset_filter_time_s):
    """Flow-meter noise 0.1 uL/s (the bench's): the true flows average to the
    setpoints (the dU formulation integrates), and the measured error is
    zero-mean within its standard error.  With the paper's y(k) = H x_hat
    (inf) the filter averages the noise out before the loop sees it; with the
    output-disturbance filter the loop tracks the measurement itself, so the
    true flows are off by the mean of the noise over the window (~ its sem)."""
    loop = Loop(harness, duration_s=25.0, noise=BENCH.flowmeter_noise_std_m3_s, seed=3,
                mpc={"offset_filter_time_s": offset_filter_time_s})
    loop.run_until(25.0)
    loop.check_commands()
    t, y_true = loop.flow(true=True)
    tm, y_meas = loop.flow()
    window = t > 5.0
    err_true = np.mean(y_true[window] - STEP, axis=0)
    err_meas = y_meas[tm > 5.0] - STEP
    sem = np.std(err_meas, axis=0) / np.sqrt(len(err_meas))
    print(f"\nwith noise: mean error over 5..25 s, true flows {err_true.round(4).tolist()} "
          f"uL/s, measured {err_meas.mean(axis=0).round(4).tolist()} +- "
          f"{sem.round(4).tolist()} uL/s; std of the true flow "
          f"{np.std(y_true[window], axis=0).round(4).tolist()} uL/s")
    if np.isinf(offset_filter_time_s):
        assert np.all(np.abs(err_true) < 0.01)            # < 1 % of the 1 uL/s step
    else:
        assert np.all(np.abs(err_true) < 4 * sem + 0.005)
    assert np.all(np.abs(err_meas.mean(axis=0)) < 4 * sem + 0.005)


# ------------------------------------------------------------------ constraint studies
def _rise_and_iae(loop: Loop, targets: np.ndarray):
    """Time to first reach 90 % of the setpoint, and the integral of |error| (uL)."""
    t, y = loop.flow()
    rise = [round(float(t[np.argmax(y[:, i] >= 0.9 * targets[i])]), 3)
            for i in range(len(targets))]
    return rise, np.sum(np.abs(y - targets), axis=0) * T


def test_pressure_cap_9_5_kpa_is_slower_but_still_reaches():
    """The paper's 9.5 kPa cap removes the pressure peak of a step.  On this
    bench line 2 needs 11.5 kPa for 2 uL/s, beyond the cap, so the study uses
    setpoints 1 / 1.2 / 3.2 uL/s (steady 4.3 / 7.8 / 8.3 kPa): line 3's command
    peaks at ~10.4 kPa without the cap.  "Slower" is the rise time (90 %) and
    the integral of the absolute error; the 2 % settling time of line 3 is even
    shorter with the cap (less overshoot) and is printed, not asserted."""
    targets = np.array([1.0, 1.2, 3.2])
    with RosHarness() as h1:
        free = Loop(h1, duration_s=8.0, mpc={"flow_setpoints_ul_s": targets.tolist()})
        free.run_until(8.0)
        free.check_commands()
        free_settle, _ = _settling(free, targets)
        free_rise, free_iae = _rise_and_iae(free, targets)
        peak_free = free.command()[1].max(axis=0)
    with RosHarness() as h2:
        capped = Loop(h2, duration_s=8.0, mpc={"flow_setpoints_ul_s": targets.tolist(),
                                               "pressure_max_pa": 9500.0})
        capped.run_until(8.0)
        capped.check_commands(p_max=9500.0)
        settle, _ = _settling(capped, targets)
        rise, iae = _rise_and_iae(capped, targets)
        peak = capped.command()[1].max(axis=0)
        t, y = capped.flow()
    print(f"\npressure cap 9.5 kPa, setpoints {targets.tolist()} uL/s: peak command "
          f"{peak_free.round(0).tolist()} -> {peak.round(0).tolist()} Pa; rise (90 %) "
          f"{free_rise} -> {rise} s; IAE {free_iae.round(3).tolist()} -> "
          f"{iae.round(3).tolist()} uL; settling (2 %) {free_settle} -> {settle} s")
    assert peak_free[2] > 9500.0 and peak[2] <= 9500.0 + 1e-9     # the cap acted
    assert rise[2] >= free_rise[2] and iae[2] > free_iae[2]       # slower
    assert max(settle) < 3.0                                       # still reaches
    np.testing.assert_allclose(y[-1], targets, rtol=2e-3)


def _ramp_setpoints(t: float) -> list[float]:
    """0 -> 1/2/3 uL/s in 20 s: line 2 needs ~580 Pa/s, below the 2 kPa/s cap."""
    return (STEP * min(max(t, 0.0), 20.0) / 20.0).tolist()


def test_rate_cap_2_kpa_s_is_slower_but_reaches_and_a_slow_ramp_is_unaffected():
    # steps: slower, still reaches
    with RosHarness() as h1:
        free = Loop(h1, duration_s=15.0)
        free.run_until(15.0)
        free_settle, _ = _settling(free)
    with RosHarness() as h2:
        capped = Loop(h2, duration_s=15.0, mpc={"pressure_rate_max_pa_s": 2000.0})
        capped.run_until(15.0)
        capped.check_commands(rate=2000.0)
        settle, _ = _settling(capped)
    print(f"\nrate cap 2 kPa/s, steps: settling {free_settle} -> {settle} s")
    assert all(s > f for s, f in zip(settle, free_settle))
    assert max(settle) < 15.0

    # a slow ramp, set through the parameter service every sample: unaffected
    runs = {}
    for rate in (100000.0, 2000.0):
        with RosHarness() as h3:
            loop = Loop(h3, duration_s=25.0, mpc={"pressure_rate_max_pa_s": rate,
                                                  "flow_setpoints_ul_s": [0.0, 0.0, 0.0]})

            def play(t, loop=loop):
                loop.client.set_parameters(
                    [Parameter("flow_setpoints_ul_s", value=_ramp_setpoints(t))])
            h3.spin_until(lambda: loop.client.services_are_ready(), 10, "services")
            loop.run_until(25.0, on_sample=play)
            loop.check_commands(rate=rate)
            t, u = loop.command()
            runs[rate] = (loop.flow(), np.max(np.abs(np.diff(u, axis=0))) / T,
                          loop.mpc.controller.last_status.active.get("du_max", 0))
    (t1, y1), slope_free, _ = runs[100000.0]
    (t2, y2), slope_capped, _ = runs[2000.0]
    n = min(len(t1), len(t2))
    diff = np.max(np.abs(y1[:n] - y2[:n]))
    print(f"slow ramp: largest command slope {slope_free:.0f} Pa/s (free) / "
          f"{slope_capped:.0f} Pa/s (capped at 2000); largest flow difference "
          f"{diff:.4f} uL/s")
    assert slope_capped < 2000.0 and slope_free < 2000.0   # the cap never binds
    assert diff < 0.02                                     # same response


def test_flow_upper_bounds_per_line_hold(harness):
    caps = np.array([0.8, 1.5, 2.5])
    loop = Loop(harness, duration_s=8.0, mpc={"flow_max_ul_s": caps.tolist()})
    loop.run_until(8.0)
    loop.check_commands()
    t, y = loop.flow()
    print(f"\nflow caps {caps.tolist()} uL/s, setpoints {STEP.tolist()}: max flow "
          f"{y.max(axis=0).round(4).tolist()}, final {y[-1].round(4).tolist()} uL/s")
    assert np.all(y.max(axis=0) <= caps * 1.005)          # below the bounds (0.5 % slack)
    np.testing.assert_allclose(y[-1], caps, rtol=0.01)    # and held at them
    st = loop.mpc.controller.last_status
    assert st.active["y_max"] > 0 and st.slack_max_ul_s < 0.01


# ------------------------------------------------------------------ runtime parameters
def test_runtime_parameter_changes_take_effect_within_one_cycle(harness):
    loop = Loop(harness, duration_s=12.0)
    loop.run_until(3.0)
    mpc = loop.mpc

    def next_setpoints_after(t_answer):
        loop.run_until(t_answer + 2 * T)
        return next(v for s, v in loop.setpoints if s >= t_answer - 1e-9)

    # setpoints
    res, t_r = loop.set(flow_setpoints_ul_s=[2.0, 1.0, 3.0])
    assert res[0].successful
    np.testing.assert_allclose(next_setpoints_after(t_r), np.array([2.0, 1.0, 3.0]) * 1e-9)

    # alpha and horizon rebuild the matrices before the next step
    rebuilds = mpc.controller.rebuilds
    res, t_r = loop.set(alpha=1.0e-6)
    assert res[0].successful and mpc.controller.settings.alpha == 1.0e-6
    assert mpc.controller.rebuilds == rebuilds + 1
    steps = mpc.steps
    res, t_r = loop.set(horizon=20)
    assert res[0].successful and mpc.controller.horizon == 20
    assert mpc.controller.psi.shape[0] == 20 * BENCH.n_lines
    assert mpc.controller.rebuilds == rebuilds + 2
    loop.run_until(t_r + 2 * T)
    assert mpc.steps > steps and mpc.controller.last_status.used

    # limits: the next command respects them
    loop.run_until(7.0)
    res, t_r = loop.set(pressure_max_pa=9000.0)
    assert res[0].successful
    loop.run_until(t_r + 2 * T)
    t, u = loop.command()
    assert np.all(u[t >= t_r - 1e-9] <= 9000.0 + 1e-9)
    assert np.any(u[t < t_r - 1e-9] > 9000.0)            # it was above before
    res, t_r = loop.set(pressure_rate_max_pa_s=1000.0, pressure_max_pa=150000.0,
                        flow_setpoints_ul_s=[3.0, 2.0, 1.0])
    assert all(r.successful for r in res)
    loop.run_until(t_r + 10 * T)
    t, u = loop.command()
    after = np.flatnonzero(t >= t_r - 1e-9)
    moves = np.abs(np.diff(u[after[0] - 1:], axis=0))
    assert np.max(moves) <= 1000.0 * T * (1 + 1e-9) and np.max(moves) > 0.5 * 1000.0 * T

    loop.run_until(12.0)
    t, _ = loop.command()
    np.testing.assert_allclose(np.diff(t), T, atol=1e-6)   # no cycle missed throughout
    assert loop.plant.lockstep_timeouts == 0


@pytest.mark.parametrize("params, reason", [
    ({"flow_setpoints_ul_s": [1.0, 2.0]}, "'flow_setpoints_ul_s' has 2 values, expected 3"),
    ({"flow_setpoints_ul_s": [1.0, float("nan"), 2.0]}, "'flow_setpoints_ul_s' entry must be a number"),
    ({"pressure_min_pa": 200000.0}, r"pressure_min_pa \(200000\) must be below pressure_max_pa"),
    ({"flow_min_ul_s": [5.0, 0.0, 0.0], "flow_max_ul_s": [4.0, 10.0, 10.0]},
     "flow_min_ul_s .* must be below flow_max_ul_s"),
    ({"stale_periods_warn": 20.0}, r"stale_periods_warn \(20\) < stale_periods_error"),
    ({"horizon": 0}, "horizon"),
    ({"alpha": -1.0}, "alpha"),
    ({"sample_time_s": 0.0}, "sample_time_s"),
])
def test_invalid_runtime_changes_are_refused_with_a_reason(harness, params, reason):
    import re
    loop = Loop(harness, duration_s=2.0)
    loop.run_until(1.0)
    before = {name: loop.mpc.get_parameter(name).value for name in params}
    settings, rebuilds = loop.mpc.controller.settings, loop.mpc.controller.rebuilds
    config = loop.mpc.config
    result, _ = loop.set_atomically(**params)
    assert not result.successful
    assert re.search(reason, result.reason), result.reason
    for name, value in before.items():
        assert loop.mpc.get_parameter(name).value == value
    assert loop.mpc.controller.settings is settings and loop.mpc.controller.rebuilds == rebuilds
    assert loop.mpc.config is config
    loop.run_until(2.0)
    loop.check_commands()
