"""
The safety envelope (clamp, rate limit, watchdog ramp, counters), 16-bit
counter unwrapping and the reconnect back-off.  Time is passed explicitly, so
the timing checks are exact, not wall-clock.
"""

import math

import numpy as np
import pytest
from microflu_fluigent_driver.safety import (Backoff, CounterUnwrapper, EnvelopeLimits,
                                             SafetyEnvelope)

LIM = EnvelopeLimits(pressure_min_pa=0.0, pressure_max_pa=150e3, rate_max_pa_s=100e3,
                     safe_pressure_pa=0.0, watchdog_timeout_s=0.5)


def run(env, t0, t1, dt):
    """Step from t0 (exclusive) to t1 (inclusive) every dt; return times, outputs."""
    times = np.round(np.arange(t0 + dt, t1 + dt / 2, dt), 12)
    return times, np.array([env.step(t) for t in times])


# ----------------------------------------------------------------- clamp
@pytest.mark.parametrize("command, expected, n_clamped", [
    ([10e3, 20e3, 30e3], [10e3, 20e3, 30e3], 0),
    ([200e3, 20e3, 30e3], [150e3, 20e3, 30e3], 1),
    ([-5e3, 1e9, 150e3], [0.0, 150e3, 150e3], 2),
    ([150e3 + 1e-6, 0.0, -1e-9], [150e3, 0.0, 0.0], 2),
])
def test_commands_beyond_the_envelope_are_clamped_and_counted(command, expected, n_clamped):
    env = SafetyEnvelope(3, EnvelopeLimits(0.0, 150e3, 100e3, watchdog_timeout_s=100.0), 0.0)
    out = env.command(command, now_s=0.0)
    np.testing.assert_array_equal(out, expected)
    np.testing.assert_array_equal(env.target, expected)
    assert env.counters.clamped_values == n_clamped
    assert env.counters.clamped_commands == (1 if n_clamped else 0)
    # and the set point never goes past the bound, however long we step
    _, outs = run(env, 0.0, 5.0, 0.1)
    assert outs.max() <= 150e3 and outs.min() >= 0.0
    np.testing.assert_allclose(outs[-1], expected)


def test_per_channel_bounds_from_the_instrument_ranges():
    lim = EnvelopeLimits(np.array([0.0, 0.0, -1e3]), np.array([150e3, 100e3, 150e3]), 1e9)
    env = SafetyEnvelope(3, lim, now_s=0.0)
    np.testing.assert_array_equal(env.command([120e3, 120e3, -5e3], 0.0), [120e3, 100e3, -1e3])


@pytest.mark.parametrize("bad, match", [
    ([1.0, 2.0], r"command must have shape \(3,\) .*got \(2,\)"),
    ([1.0, math.nan, 2.0], r"finite"),
    ([[1.0, 2.0, 3.0]], r"command must have shape \(3,\)"),
])
def test_malformed_commands_raise_and_change_nothing(bad, match):
    env = SafetyEnvelope(3, LIM, now_s=0.0)
    env.command([1e3, 2e3, 3e3], 0.0)
    with pytest.raises(ValueError, match=match):
        env.command(bad, 0.1)
    np.testing.assert_array_equal(env.target, [1e3, 2e3, 3e3])
    assert env.counters.commands == 1


@pytest.mark.parametrize("kwargs, match", [
    (dict(pressure_min_pa=0.0, pressure_max_pa=0.0, rate_max_pa_s=1.0), "below"),
    (dict(pressure_min_pa=0.0, pressure_max_pa=1.0, rate_max_pa_s=0.0), "rate_max_pa_s"),
    (dict(pressure_min_pa=0.0, pressure_max_pa=1.0, rate_max_pa_s=1.0,
          watchdog_timeout_s=-1.0), "watchdog_timeout_s"),
    (dict(pressure_min_pa=1e3, pressure_max_pa=2e3, rate_max_pa_s=1.0), "safe_pressure_pa"),
    (dict(pressure_min_pa=[0.0, 0.0], pressure_max_pa=1.0, rate_max_pa_s=1.0), "3 values"),
])
def test_invalid_limits_are_refused_with_the_reason(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SafetyEnvelope(3, EnvelopeLimits(**kwargs), now_s=0.0)


# ----------------------------------------------------------------- rate limit
@pytest.mark.parametrize("rate, dt", [(100e3, 0.1), (2e3, 0.1), (100e3, 0.01), (5e4, 0.05)])
def test_rate_limit_bounds_every_step_and_reaches_the_target(rate, dt):
    lim = EnvelopeLimits(0.0, 150e3, rate, watchdog_timeout_s=1e3)
    env = SafetyEnvelope(2, lim, now_s=0.0)
    target = np.array([60e3, 5e3])
    env.command(target, 0.0)
    t_reach = target.max() / rate
    times, outs = run(env, 0.0, t_reach + 1.0, dt)
    steps = np.diff(np.vstack([np.zeros(2), outs]), axis=0)
    assert np.all(np.abs(steps) <= rate * dt * (1 + 1e-12))
    # exact ramp: u(t) = min(rate t, target)
    expected = np.minimum(rate * times[:, None], target[None, :])
    np.testing.assert_allclose(outs, expected, rtol=1e-12, atol=1e-6)
    assert env.counters.rate_limited_steps == math.ceil(round(t_reach / dt, 9)) - 1 \
        or env.counters.rate_limited_steps == math.ceil(round(t_reach / dt, 9))


@pytest.mark.parametrize("seed", range(4))
def test_rate_limit_holds_in_time_whatever_the_command_and_step_timing(seed):
    """
    Commands in bursts (several per ms, absurd values) and steps at
    irregular times (jitter, stalls, two in the same instant): every set point
    moves at most ``rate_max x (t - t_previous step)`` (capped by
    ``max_step_s``), and the commands' count never buys a larger move.
    """
    rng = np.random.default_rng(seed)
    lim = EnvelopeLimits(0.0, 150e3, 100e3, watchdog_timeout_s=100.0, max_step_s=0.25)
    env = SafetyEnvelope(3, lim, now_s=0.0)
    t, times, outs = 0.0, [0.0], [env.output]
    for _ in range(500):
        for _ in range(int(rng.integers(0, 6))):          # a burst of commands
            env.command(rng.choice([-1e6, 0.0, 75e3, 150e3, 1e9], 3), t)
            t += 1e-4
        t += float(rng.choice([0.0, 0.001, 0.01, 0.1, 0.3, 1.0]))
        times.append(t)
        outs.append(env.step(t))
    dt = np.minimum(np.diff(times), 0.25)
    moves = np.abs(np.diff(np.array(outs), axis=0))
    assert np.all(moves <= 100e3 * dt[:, None] * (1 + 1e-12) + 1e-9)
    assert moves.max() > 0.9 * 100e3 * 0.1                 # and the limit was used


def test_a_stalled_caller_cannot_earn_a_big_jump():
    lim = EnvelopeLimits(0.0, 150e3, 100e3, watchdog_timeout_s=100.0, max_step_s=0.25)
    env = SafetyEnvelope(1, lim, now_s=0.0)
    env.command([150e3], 0.0)
    assert env.step(10.0)[0] == pytest.approx(25e3)  # 0.25 s worth, not 10 s


def test_runtime_limit_change_reclamps_the_held_command():
    env = SafetyEnvelope(1, LIM, now_s=0.0)
    env.command([140e3], 0.0)
    env.set_limits(EnvelopeLimits(0.0, 100e3, 100e3))
    np.testing.assert_array_equal(env.target, [100e3])
    with pytest.raises(ValueError, match="rate_max_pa_s"):
        env.set_limits(EnvelopeLimits(0.0, 100e3, -1.0))
    assert env.limits.pressure_max_pa.tolist() == [100e3]


# ----------------------------------------------------------------- watchdog
# timeouts off the 0.1 s step grid, so the trip step is unambiguous
@pytest.mark.parametrize("timeout, level", [(0.45, 50e3), (0.33, 20e3), (2.05, 120e3)])
def test_watchdog_ramps_to_the_safe_pressure_on_time(timeout, level):
    dt, rate = 0.1, 100e3
    lim = EnvelopeLimits(0.0, 150e3, rate, safe_pressure_pa=0.0, watchdog_timeout_s=timeout)
    env = SafetyEnvelope(1, lim, now_s=0.0)
    # a controller commanding every 0.1 s until t = 3 s, then silence
    t = 0.0
    while t < 3.0 - 1e-9:
        env.command([level], t)
        t = round(t + dt, 12)
        env.step(t)
    assert env.output[0] == pytest.approx(level)
    last_command = round(3.0 - dt, 12)
    times, outs = run(env, 3.0, 3.0 + timeout + level / rate + 1.0, dt)
    trip_index = np.argmax(times - last_command > timeout + 1e-12)
    t_trip = times[trip_index]
    # held until the timeout, then a ramp at the rate limit, then the safe value
    assert np.all(outs[:trip_index, 0] == pytest.approx(level))
    assert not np.any(outs[trip_index:, 0] > outs[trip_index - 1, 0])
    expected = np.maximum(level - rate * (times[trip_index:] - t_trip + dt), 0.0)
    np.testing.assert_allclose(outs[trip_index:, 0], expected, atol=1e-6)
    assert outs[-1, 0] == 0.0
    assert env.tripped and env.counters.watchdog_trips == 1
    # a new valid command re-arms it
    env.command([level], times[-1])
    assert not env.tripped


def test_before_the_first_command_the_safe_pressure_is_held():
    lim = EnvelopeLimits(0.0, 150e3, 100e3, safe_pressure_pa=2e3)
    env = SafetyEnvelope(2, lim, now_s=0.0)
    _, outs = run(env, 0.0, 5.0, 0.1)
    assert np.all(outs == 2e3)
    assert not env.tripped and not env.has_command and env.counters.watchdog_trips == 0


def test_hold_safe_jumps_and_needs_a_new_command():
    env = SafetyEnvelope(1, LIM, now_s=0.0)
    env.command([50e3], 0.0)
    run(env, 0.0, 1.0, 0.1)
    np.testing.assert_array_equal(env.hold_safe(1.0), [0.0])
    _, outs = run(env, 1.0, 2.0, 0.1)
    assert np.all(outs == 0.0) and not env.has_command
    assert env.counters.safe_holds == 1


# ----------------------------------------------------------------- counter
def test_16_bit_counter_unwraps_across_several_wraps():
    rng = np.random.default_rng(3)
    true_ms = np.cumsum(rng.integers(0, 120, size=5000)) + 65000  # ~5 wraps, repeats
    u = CounterUnwrapper(16)
    out = [u.update(int(t) % 65536) for t in true_ms]
    np.testing.assert_array_equal(np.array(out) - out[0], true_ms - true_ms[0])
    assert u.wraps == (true_ms[-1] // 65536) - (true_ms[0] // 65536)
    assert u.repeats == int(np.sum(np.diff(true_ms) == 0))


def test_counter_reset_and_range():
    u = CounterUnwrapper(16)
    u.update(65535)
    u.update(1)
    assert u.value == 65537
    u.reset()
    assert u.update(10) == 10
    with pytest.raises(ValueError, match=r"outside \[0, 65536\)"):
        u.update(65536)


def test_backoff_doubles_up_to_the_cap_and_resets():
    b = Backoff(0.5, 4.0)
    assert [b.next_delay() for _ in range(6)] == [0.5, 1.0, 2.0, 4.0, 4.0, 4.0]
    b.reset()
    assert b.next_delay() == 0.5
    with pytest.raises(ValueError, match="initial_s <= max_s"):
        Backoff(2.0, 1.0)
