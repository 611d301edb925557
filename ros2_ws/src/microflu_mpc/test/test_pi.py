"""
pi.py: the PI baseline core.  Unsaturated, it is the discrete transfer
function kp + ki T z/(z - 1) (checked with scipy.signal); saturated, the
integral is limited and the command never leaves the pressure and rate
limits; on the full plant it tracks steps with zero steady-state error.
"""

import math
from pathlib import Path

import numpy as np
import pytest
from microflu_plant.bench import load_bench
from microflu_plant.full_model import FullModel
from microflu_plant.simulator import SimulatedBench
from scipy import signal

from microflu_mpc.pi import PIController
from microflu_mpc.pi_params import PAPER_GAINS

CONFIG = Path(__file__).resolve().parents[4] / "config"
BENCH = load_bench(CONFIG / "bench.yaml")
from microflu_common.units import M3_S_PER_UL_S as UL  # noqa: E402


def test_gains_are_the_papers():
    pi = PIController.from_bench(BENCH, **PAPER_GAINS)
    np.testing.assert_array_equal(pi.kp, [5.0e11, 8.5e10, 5.0e11])
    np.testing.assert_array_equal(pi.ki, [2.5e12, 1.5e12, 2.5e12])
    assert pi.sample_time_s == 0.1
    np.testing.assert_array_equal(pi.u_max, [150000.0] * 3)
    np.testing.assert_array_equal(pi.rate_max, [100000.0] * 3)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("t", [0.1, 0.02])
def test_unsaturated_pi_is_the_discrete_transfer_function(seed, t):
    rng = np.random.default_rng(seed)
    kp = rng.uniform(1e10, 1e12, 3)
    ki = rng.uniform(1e11, 1e13, 3)
    pi = PIController(kp, ki, t, -1e9, 1e9, initial_command_pa=[0.0, 0.0, 0.0])
    steps = 200
    r = rng.uniform(0, 5, (steps, 3)) * UL
    y = rng.uniform(0, 5, (steps, 3)) * UL
    u = np.array([pi.step(y[k], r[k]) for k in range(steps)])
    for i in range(3):
        # C(z) = kp + ki T z / (z - 1) = ((kp + ki T) z - kp) / (z - 1)
        _, out = signal.dlsim(([kp[i] + ki[i] * t, -kp[i]], [1.0, -1.0], t), r[:, i] - y[:, i])
        np.testing.assert_allclose(u[:, i], out[:, 0], rtol=1e-9, atol=1e-6)
    assert not pi.limited.any()


@pytest.mark.parametrize("seed", range(4))
def test_command_never_leaves_the_pressure_and_rate_limits(seed):
    rng = np.random.default_rng(seed)
    u_min, u_max, rate, t = 1000.0, 20000.0, 5000.0, 0.1
    pi = PIController.from_bench(BENCH, pressure_min_pa=u_min, pressure_max_pa=u_max,
                                 pressure_rate_max_pa_s=rate)
    prev = pi.last_command.copy()
    for _ in range(500):
        u = pi.step(rng.uniform(0, 30, 3) * UL, rng.uniform(0, 30, 3) * UL)
        assert np.all(u >= u_min) and np.all(u <= u_max)
        assert np.all(np.abs(u - prev) <= rate * t * (1 + 1e-12))
        assert np.all(pi.integral >= u_min) and np.all(pi.integral <= u_max)
        prev = u


def test_anti_windup_leaves_saturation_at_once():
    """
    Hold an unreachable setpoint against the cap for a long time, then ask
    for less than the flow: the command drops below the cap on the first step,
    whereas an unlimited integral would stay wound up for seconds.
    """
    cap = 9500.0
    pi = PIController.from_bench(BENCH, pressure_max_pa=cap, pressure_rate_max_pa_s=math.inf)
    flow = np.full(3, 1.0 * UL)           # the flow the cap allows (a stand-in plant)
    for _ in range(600):                  # 60 s asking for 5 uL/s
        u = pi.step(flow, np.full(3, 5.0 * UL))
    np.testing.assert_array_equal(u, cap)
    assert pi.limited.all()
    np.testing.assert_array_less(pi.integral, cap + 1e-9)
    u = pi.step(flow, np.full(3, 0.5 * UL))
    assert np.all(u < cap)
    # the windup an unlimited integrator would have accumulated, for contrast
    wound = 600 * 0.1 * pi.ki * 4.0 * UL
    assert np.all(wound > 10 * cap)


def test_rate_limit_clamps_and_keeps_the_integral_consistent():
    pi = PIController.from_bench(BENCH, pressure_rate_max_pa_s=1000.0)
    u = pi.step(np.zeros(3), np.full(3, 3.0 * UL))     # P alone wants 1500 Pa on lines 1, 3
    np.testing.assert_allclose(u, [100.0, 100.0, 100.0])
    # the integral is what the applied command leaves after the proportional term
    np.testing.assert_allclose(pi.integral, np.clip(u - pi.kp * 3.0 * UL, 0.0, 150000.0))


def test_changing_gains_and_limits_keeps_the_integral():
    pi = PIController.from_bench(BENCH)
    for _ in range(20):
        pi.step(np.zeros(3), np.full(3, 2.0 * UL))
    before = pi.integral.copy()
    pi.set_gains([1e11] * 3, [1e12] * 3)
    np.testing.assert_array_equal(pi.integral, before)
    pi.set_limits(0.0, 100.0)
    np.testing.assert_array_equal(pi.integral, np.minimum(before, 100.0))


@pytest.mark.parametrize("setpoints_ul_s", [[1.0, 2.0, 3.0], [2.0, 2.0, 2.0]])
def test_closed_loop_on_the_full_plant_has_no_steady_state_error(setpoints_ul_s):
    sim = SimulatedBench(FullModel(BENCH), 0.0)
    pi = PIController.from_bench(BENCH)
    r = np.array(setpoints_ul_s) * UL
    for _ in range(400):                      # 40 s: the PI is slow
        y, _ = sim.measure()
        sim.advance(pi.step(y, r), pi.sample_time_s)
    np.testing.assert_allclose(sim.measure()[0], r, rtol=2e-3)


def test_n_lines_come_from_the_gains():
    pi = PIController([1e11, 1e11], [1e12, 1e12], 0.1, 0.0, 1e5)
    assert pi.step([0.0, 0.0], [1e-9, 1e-9]).shape == (2,)


@pytest.mark.parametrize("call, match", [
    (lambda: PIController([[1.0]], [1.0], 0.1, 0, 1), r"one gain per line"),
    (lambda: PIController([1.0, 1.0], [1.0], 0.1, 0, 1),
     r"ki_pa_m3 must be a number or have one value per line \(shape \(2,\)"),
    (lambda: PIController([-1.0], [1.0], 0.1, 0, 1), r"kp_pa_s_m3 must be >= 0"),
    (lambda: PIController([1.0], [math.nan], 0.1, 0, 1), r"ki_pa_m3 must be finite \(Pa/m\^3\)"),
    (lambda: PIController([1.0], [1.0], 0.0, 0, 1), r"sample_time_s must be a finite number > 0"),
    (lambda: PIController([1.0], [1.0], 0.1, 1, 1), r"pressure_min_pa \[1\.0\] must be below"),
    (lambda: PIController([1.0], [1.0], 0.1, 0, 1, 0.0),
     r"pressure_rate_max_pa_s must be > 0 \(Pa/s\)"),
    (lambda: PIController([1.0], [1.0], 0.1, 0, 1, initial_command_pa=[1.0, 2.0]),
     r"initial_command_pa must be a number or have one value per line"),
])
def test_bad_settings_are_refused(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_bad_step_inputs_are_refused_and_nothing_changes():
    pi = PIController.from_bench(BENCH)
    pi.step(np.zeros(3), np.full(3, UL))
    state = (pi.integral.copy(), pi.last_command.copy())
    with pytest.raises(ValueError, match=r"flow_m3_s must have shape \(3,\)"):
        pi.step(np.zeros(2), np.zeros(3))
    with pytest.raises(ValueError, match=r"setpoint_m3_s must be finite"):
        pi.step(np.zeros(3), [0.0, math.inf, 0.0])
    np.testing.assert_array_equal(pi.integral, state[0])
    np.testing.assert_array_equal(pi.last_command, state[1])


def test_bad_gain_update_changes_nothing():
    pi = PIController.from_bench(BENCH, **PAPER_GAINS)
    with pytest.raises(ValueError, match="ki_pa_m3 must be >= 0"):
        pi.set_gains([1.0] * 3, [1.0, -1.0, 1.0])
    np.testing.assert_array_equal(pi.kp, [5.0e11, 8.5e10, 5.0e11])


def test_from_bench_defaults_are_the_node_table_defaults():
    """
    Without gains, from_bench runs what pi_node runs without a params
    file: the table's defaults (the paper's line-1 gains on every line).
    """
    pi = PIController.from_bench(BENCH)
    np.testing.assert_array_equal(pi.kp, [5.0e11] * 3)
    np.testing.assert_array_equal(pi.ki, [2.5e12] * 3)
    assert pi.sample_time_s == 0.1


@pytest.mark.parametrize("seed", range(6))
def test_rate_then_bound_window_is_the_former_inline_window(seed):
    """
    The step's window is microflu_common.clamp.clamp_command; it gives
    bit for bit what the former inline window (rate window around the last
    command, intersected with the bounds, bounds winning) gave, also when new
    limits leave the last command outside them.
    """
    rng = np.random.default_rng(seed)
    pi = PIController(rng.uniform(1e10, 1e12, 3), rng.uniform(1e11, 1e13, 3), 0.1,
                      0.0, 20000.0, 30000.0)
    for k in range(300):
        if k % 50 == 49:                      # limits moved past the running command
            lo = rng.uniform(0.0, 10000.0)
            pi.set_limits(lo, lo + rng.uniform(100.0, 15000.0), rng.uniform(1e3, 5e4))
        last, integral = pi.last_command.copy(), pi.integral.copy()
        y, r = rng.uniform(0, 8, 3) * UL, rng.uniform(0, 8, 3) * UL
        u = pi.step(y, r)
        # the former code, verbatim
        e = r - y
        raw = pi.kp * e + np.clip(integral + pi.ki * 0.1 * e, pi.u_min, pi.u_max)
        step = pi.rate_max * 0.1
        lower = np.minimum(np.maximum(pi.u_min, last - step), pi.u_max)
        upper = np.maximum(np.minimum(pi.u_max, last + step), pi.u_min)
        np.testing.assert_array_equal(u, np.clip(raw, lower, upper))


def test_reset_to_a_running_command_is_bumpless():
    """
    pi_node resets to the command in force when inputs come back after a
    stale period: with zero error the next command is that command.
    """
    pi = PIController.from_bench(BENCH)
    u0 = np.array([4000.0, 9000.0, 7000.0])
    pi.reset(u0)
    np.testing.assert_allclose(pi.step(np.full(3, UL), np.full(3, UL)), u0)
