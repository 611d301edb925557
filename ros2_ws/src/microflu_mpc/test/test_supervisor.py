"""
The controllers' supervisor and shared configuration, without ROS: when a
step is due, hold / ramp-down on stale input against an oracle that
classifies ages with exact rational arithmetic, the final clamp, counters,
diagnostics; and the shared parameter rules with the reasons they give.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

from microflu_mpc.controller_config import config_from_values
from microflu_mpc.controller_params import SHARED
from microflu_mpc.supervisor import (COMMAND, EFFORT, ERROR, HOLDING, OK, RAMPING, RUNNING,
                                     WAITING, WARN, Supervisor)

NS = 1_000_000_000
T_NS = 100_000_000
LINES = ["line_1", "line_2", "line_3"]


def values(**changes) -> dict:
    v = SHARED.defaults(n_lines=3)
    v.update(pressure_min_pa=0.0, pressure_max_pa=150000.0, pressure_rate_max_pa_s=5000.0,
             flow_setpoints_ul_s=[1.0, 2.0, 3.0])
    v.update(changes)
    return v


def supervisor(**changes) -> Supervisor:
    return Supervisor(config_from_values(values(**changes), 3), "state_estimate", LINES)


def step(sup: Supervisor, u, now_ns: int | None = None) -> np.ndarray:
    """A step on the fresh input, published at ``now_ns`` (default: its arrival)."""
    assert sup.begin_step() is False
    return sup.step_done(np.asarray(u, dtype=float),
                         sup.input_time_ns if now_ns is None else now_ns)


# ----------------------------------------------------------------- when to step
def test_every_input_steps_at_once_and_an_early_one_waits_for_the_tick():
    sup = supervisor()
    assert sup.state == WAITING
    assert sup.input_arrived(0) is True               # nothing before: step now
    step(sup, [100.0] * 3)
    assert sup.state == RUNNING
    assert sup.tick(T_NS // 2).kind == "wait"         # no new input at the tick
    assert sup.state == WAITING
    assert sup.input_arrived(T_NS + 5) is True        # the next input: step at once
    step(sup, [200.0] * 3)
    assert sup.tick(T_NS + 6).kind == "wait"          # a tick right after: nothing to do
    assert sup.input_arrived(2 * T_NS - 1) is True    # just before the tick: at once too
    step(sup, [300.0] * 3)
    assert sup.tick(2 * T_NS).kind == "wait"
    assert sup.input_arrived(2 * T_NS + T_NS // 2 - 2) is False   # < T/2 after: early
    assert sup.early_inputs == 1
    assert sup.tick(3 * T_NS).kind == "step"          # ... stepped by the tick
    step(sup, [400.0] * 3, 3 * T_NS)
    # in time by arrival, but just after the tick's command: skipped
    assert sup.input_arrived(3 * T_NS + 2) is False and sup.early_inputs == 2
    assert sup.tick(4 * T_NS).kind == "wait"          # ... and not kept for the tick
    assert sup.input_arrived(4 * T_NS + 2) is True
    step(sup, [500.0] * 3)
    assert sup.input_arrived(0) is True               # the clock jumped back: not early
    step(sup, [600.0] * 3)
    assert sup.steps == 6 and sup.holds == sup.ramps == 0


@pytest.mark.parametrize("timer_phase", [0.0, 0.001, 0.3, 0.5, 0.7, 0.97, 0.999])
@pytest.mark.parametrize("input_phase", [0.0, 0.002, 0.4, 0.95, 0.9999])
@pytest.mark.parametrize("stall", [False, True])
def test_no_lock_onto_the_timer_at_any_phase(timer_phase, input_phase, stall):
    """
    The bug of issue 14: inputs every period with jitter, ticks at another
    phase.  Events in time order; an input is answered when it arrives, never
    at a later tick, whatever the two phases (the old rule locked at the
    tick, up to a period late, once one input came while not waiting).  With
    ``stall`` the node is blocked for 2.5 periods once: the inputs of the stall
    come as a burst at its end (all but the first early, a later tick steps
    the last of them; the next input is skipped if it comes within half a
    period of that command); after that every input is answered at once
    again, and no two commands were ever closer than half a period.
    """
    rng = np.random.default_rng(int(1000 * timer_phase + 10 * input_phase))
    sup = supervisor()
    inputs = [round((k + input_phase) * T_NS + rng.normal(0, 0.01 * T_NS))
              for k in range(300)]
    ticks = [round((k + timer_phase) * T_NS) for k in range(301)]
    if stall:   # blocked over (100 T, 102.5 T]: everything due then is handled at its end
        end = round((102.5 + timer_phase / 10) * T_NS)
        inputs = [max(t, end) if 100 * T_NS < t <= end else t for t in inputs]
        ticks = [max(t, end) if 100 * T_NS < t <= end else t for t in ticks]
    events = sorted([(t, 1, "input") for t in inputs] + [(t, 0, "tick") for t in ticks])
    stepped, commands = [], []            # arrivals of the stepped inputs, command times
    for t, _, kind in events:
        if kind == "input" and sup.input_arrived(t):
            sup.begin_step()
            sup.step_done(np.zeros(3), t)
            stepped.append(t)
            commands.append(t)
        elif kind == "tick":
            action = sup.tick(t)
            if action.kind == "step":
                sup.begin_step()
                sup.step_done(np.zeros(3), t)
                commands.append(t)
            elif action.command is not None:
                commands.append(t)        # a hold: only at the end of the stall
    if not stall:
        assert sup.early_inputs == 0 and sup.holds == sup.ramps == 0
        assert stepped == commands == inputs
        return
    assert 1 <= sup.early_inputs <= 4 and sup.holds <= 1 and sup.ramps == 0
    assert all(t in stepped for t in inputs if t > 105 * T_NS)
    assert np.min(np.diff(commands)) >= T_NS // 2


def _oracle_kind(fresh: bool, input_ns, now_ns: int, warn: float, error: float) -> str:
    """Exact: older than k periods means age > k * T, compared as rationals."""
    if fresh:
        return "step"
    if input_ns is None:
        return "wait"
    age = Fraction(now_ns - input_ns)
    if age > Fraction(error) * T_NS:
        return "ramp"
    if age > Fraction(warn) * T_NS:
        return "hold"
    return "wait"


@pytest.mark.parametrize("seed", range(5))
def test_tick_kinds_commands_and_resets_follow_the_oracle(seed):
    """
    Random inputs (bursts and gaps) against an oracle written from the
    rules: an input steps at once unless it comes less than half a period
    after the last step (then it waits for a tick, unless replaced) or after
    the last command (then it is skipped); a tick steps a waiting input if the
    last command is at least half a period old (else leaves it waiting), else
    holds / ramps / waits by the input's age (a hold or ramp less than half a
    period after the last command is skipped).  Every command moves at most
    the rate limit times the time since the last one (capped at
    ``stale_periods_warn`` periods).
    """
    rng = np.random.default_rng(seed)
    warn, error = [(3.0, 10.0), (1.0, 2.0), (2.5, 4.0), (1.0, 12.0), (3.0, 3.5)][seed]
    sup = supervisor(stale_periods_warn=warn, stale_periods_error=error)
    rate = 5000.0
    last, input_ns, stale, step_ns, pub_ns = np.zeros(3), None, False, None, None
    fresh = False
    counts = {"step": 0, "hold": 0, "ramp": 0, "wait": 0, "resets": 0, "early": 0, "skip": 0}

    def soon(ref, t):
        return ref is not None and 0 <= 2 * (t - ref) < T_NS

    def du(t):
        return rate * (0.1 if pub_ns is None else min((t - pub_ns) / NS, warn * 0.1))

    def do_step(t):
        nonlocal last, stale, pub_ns
        assert sup.begin_step() is stale
        counts["resets"] += stale
        expected = np.minimum(last + du(t), 150000.0)
        np.testing.assert_allclose(sup.step_done(last + 10_000.0, t), expected, rtol=1e-12)
        last, stale, pub_ns = expected, False, t
        counts["step"] += 1

    for k in range(400):
        now = k * T_NS
        for _ in range(int(rng.random() < 0.3 * (1 + math.sin(k / 15.0))) * rng.integers(1, 3)):
            input_ns = max(input_ns or 0, now - int(rng.integers(1, T_NS)))
            counts["skip"] += fresh
            fresh = soon(step_ns, input_ns)
            due = not fresh and not soon(pub_ns, input_ns)
            counts["early"] += not due
            assert sup.input_arrived(input_ns) is due
            if due:
                step_ns = input_ns
                do_step(input_ns)
        kind = _oracle_kind(fresh, input_ns, now, warn, error)
        if kind == "step" and soon(pub_ns, now):
            kind = "wait"                              # the waiting input stays
        action = sup.tick(now)
        assert action.kind == kind, (k, now, input_ns)
        if kind == "step":
            fresh, step_ns = False, input_ns
            do_step(now)
            continue
        counts[kind] += 1
        stale = stale or kind in ("hold", "ramp")
        if kind in ("hold", "ramp") and soon(pub_ns, now):
            assert action.command is None
            counts[kind] -= 1
            counts["skip"] += 1
            continue
        if kind == "ramp":
            last = np.maximum(last - du(now), 0.0)
        if kind in ("hold", "ramp"):
            np.testing.assert_allclose(action.command, last, rtol=1e-12)
            last, pub_ns = action.command, now
        else:
            assert action.command is None
        np.testing.assert_array_equal(sup.last_command, last)
    assert (sup.steps, sup.holds, sup.ramps, sup.early_inputs, sup.skipped_cycles) == (
        counts["step"], counts["hold"], counts["ramp"], counts["early"], counts["skip"])
    # every path was taken
    assert counts["hold"] and counts["ramp"] and counts["resets"] and counts["early"]
    assert counts["skip"]


def test_exactly_k_periods_old_is_not_older_than_k():
    sup = supervisor()                                 # warn 3, error 10
    sup.input_arrived(0)
    step(sup, [0.0] * 3)
    assert sup.tick(3 * T_NS).kind == "wait"
    assert sup.tick(3 * T_NS + 1).kind == "hold"
    assert sup.tick(10 * T_NS).kind == "hold"
    assert sup.tick(10 * T_NS + 1).kind == "ramp"


def test_hold_then_ramp_down_then_resume_with_one_reset():
    sup = supervisor()
    for k in range(3):                                 # climb at the rate limit
        assert sup.input_arrived(k * T_NS) is True
        step(sup, [5000.0] * 3)
    np.testing.assert_array_equal(sup.last_command, [1500.0] * 3)
    actions = {k: sup.tick(k * T_NS) for k in range(3, 20)}
    assert [actions[k].kind for k in (3, 4, 5)] == ["wait"] * 3
    assert all(actions[k].kind == "hold" for k in range(6, 13))
    assert actions[6].log == "no state_estimate for 0.40 s: holding the last command"
    assert all(actions[k].log == "" for k in range(7, 13))
    assert actions[13].log == "no state_estimate for 1.10 s: ramping down to 0 Pa"
    ramp = [actions[k].command for k in range(13, 20)]
    np.testing.assert_array_equal(ramp, [[1000.0] * 3, [500.0] * 3] + [[0.0] * 3] * 5)
    assert sup.state == RAMPING and sup.holds == 7 and sup.ramps == 7
    assert sup.input_arrived(20 * T_NS) is True
    assert sup.begin_step() is True                    # resume: the node resets its core
    sup.step_done([700.0] * 3, 20 * T_NS)
    np.testing.assert_array_equal(sup.last_command, [500.0] * 3)
    assert sup.state == RUNNING
    assert sup.input_arrived(21 * T_NS) is True and sup.begin_step() is False


# ----------------------------------------------------------------- the final clamp
def test_clamp_holds_non_finite_limits_the_rate_and_bounds_win():
    sup = supervisor()
    sup.input_arrived(0)
    out = step(sup, [400.0, math.nan, -300.0])
    np.testing.assert_array_equal(out, [400.0, 0.0, 0.0])
    sup.input_arrived(T_NS)
    out = step(sup, [5000.0, 5000.0, math.inf])
    np.testing.assert_array_equal(out, [900.0, 500.0, 0.0])
    assert sup.bound_jumps == 0
    sup.config = config_from_values(values(pressure_max_pa=100.0), 3)
    sup.input_arrived(2 * T_NS)
    out = step(sup, [900.0, 500.0, 0.0])              # the bounds moved past the command
    np.testing.assert_array_equal(out, [100.0, 100.0, 0.0])
    assert sup.bound_jumps == 1
    np.testing.assert_array_equal(sup.last_command, out)


def test_a_failed_computation_holds_the_last_command_and_is_counted():
    sup = supervisor()
    sup.input_arrived(0)
    step(sup, [300.0] * 3)
    sup.input_arrived(T_NS)
    sup.begin_step()
    u = sup.compute_failed("solver exploded")
    np.testing.assert_array_equal(sup.step_done(u, T_NS), [300.0] * 3)
    assert sup.compute_errors == 1 and sup.last_compute_error == "solver exploded"
    assert sup.steps == 2


def test_rejected_inputs_are_counted_and_logged_once_a_second():
    sup = supervisor()
    logged = [sup.input_rejected(t) for t in (100.0, 100.5, 101.0, 101.01, 103.0)]
    assert logged == [True, False, False, True, True]
    assert sup.rejected_inputs == 5


# ----------------------------------------------------------------- diagnostics
def test_status_levels_messages_and_values():
    sup = supervisor()
    level, message, v = sup.status(0)
    assert (level, message) == (OK, "waiting for the first state_estimate")
    assert v["input_age_s"] == math.inf
    sup.input_arrived(0)
    step(sup, [100.0] * 3)
    level, message, v = sup.status(T_NS // 2, (WARN, "solver inaccurate", {"iterations": 7}))
    assert (level, message) == (WARN, "running; solver inaccurate")
    assert list(v) == ["state", "input_age_s", "steps", "holds", "commands_not_held", "ramp_downs",
                       "rejected_inputs", "compute_errors", "bound_jumps", "early_inputs",
                       "skipped_cycles", "command_pa", "setpoints_ul_s", "iterations"]
    assert v["input_age_s"] == 0.05 and v["command_pa"] == [100.0] * 3
    np.testing.assert_allclose(v["setpoints_ul_s"], [1.0, 2.0, 3.0])
    sup.tick(4 * T_NS)
    assert sup.status(4 * T_NS)[:2] == (WARN, HOLDING)
    sup.tick(11 * T_NS)
    assert sup.status(11 * T_NS, (WARN, "", {}))[:2] == (ERROR, RAMPING)


def test_setpoint_outside_the_flow_bounds_is_a_warning():
    sup = supervisor(flow_max_ul_s=[0.5, math.inf, math.inf], flow_min_ul_s=[0.0, 2.5, 0.0])
    sup.input_arrived(0)
    step(sup, [0.0] * 3)
    level, message, _ = sup.status(0)
    assert level == WARN
    assert message == ("running; line_1: setpoint 1 uL/s above flow_max 0.5 uL/s; "
                       "line_2: setpoint 2 uL/s below flow_min 2.5 uL/s")
    level, message, _ = sup.status(0, (ERROR, "solver failed", {}))
    assert level == ERROR and message.endswith("uL/s; solver failed")


# ----------------------------------------------------------------- shared configuration
def test_config_is_si_and_accepts_integers():
    cfg = config_from_values(values(pressure_max_pa=9500, flow_setpoints_ul_s=[1, 2, 3]), 3)
    assert cfg.pressure_max_pa == 9500.0 and isinstance(cfg.pressure_max_pa, float)
    np.testing.assert_array_equal(cfg.setpoints_m3_s, np.array([1.0, 2.0, 3.0]) * 1e-9)
    assert cfg.du_max_pa == 5000.0 * 0.1


@pytest.mark.parametrize("changes, match", [
    ({"flow_setpoints_ul_s": [1.0, 2.0]}, r"'flow_setpoints_ul_s' has 2 values, expected 3"),
    ({"flow_setpoints_ul_s": [True, 1.0, 1.0]}, r"'flow_setpoints_ul_s' entry must be"),
    ({"pressure_max_pa": "9.5e3"}, r"'pressure_max_pa' must be a number in Pa"),
    ({"pressure_max_pa": math.inf}, r"'pressure_max_pa' must be a number"),
    ({"pressure_rate_max_pa_s": -5.0}, r"'pressure_rate_max_pa_s' must be a number .* got -5"),
    ({"sample_time_s": 0.0}, r"'sample_time_s' must be a number in s in \[0.001, 10.0\]"),
    ({"pressure_min_pa": 5000.0, "pressure_max_pa": 4000.0},
     r"pressure_min_pa \(5000\) must be below pressure_max_pa \(4000\)"),
    ({"stale_periods_warn": 5.0, "stale_periods_error": 5.0},
     r"need 1 <= stale_periods_warn \(5\) < stale_periods_error \(5\)"),
    ({"flow_min_ul_s": [0.0, 0.0, math.inf]}, r"flow_min_ul_s .* must be below flow_max_ul_s"),
    ({"flow_max_ul_s": [1.0, -math.inf, 1.0]}, r"flow_min_ul_s .* must be below flow_max_ul_s"),
    ({"flow_min_ul_s": [0.0, 3.0, 0.0], "flow_max_ul_s": [1.0, 3.0, 1.0]},
     r"must be below flow_max_ul_s \[1.0, 3.0, 1.0\] on every line"),
])
def test_bad_shared_values_are_refused_with_the_reason(changes, match):
    with pytest.raises(ValueError, match=match):
        config_from_values(values(**changes), 3)


def test_shared_table_defaults_are_todays():
    class Limits:
        pressure_min_pa, pressure_max_pa, pressure_rate_max_pa_s = 0.0, 150000.0, 100000.0

    class Bench:
        n_lines, limits = 3, Limits()
    d = SHARED.defaults(Bench())
    assert d == {"flow_setpoints_ul_s": [0.0] * 3, "pressure_min_pa": 0.0,
                 "pressure_max_pa": 150000.0, "pressure_rate_max_pa_s": 100000.0,
                 "flow_min_ul_s": [0.0] * 3, "flow_max_ul_s": [math.inf] * 3,
                 "sample_time_s": 0.1, "stale_periods_warn": 3.0, "stale_periods_error": 10.0,
                 "resume_window_s": 60.0}


# ----------------------------------------------------------------- rate limit in time
@pytest.mark.parametrize("seed", range(6))
def test_rate_limit_holds_on_the_command_stamps_through_overruns_and_bursts(seed):
    """
    A single-threaded executor with a slow, jittery controller: each step
    takes 0.1-3 periods (an overrunning MPC), inputs come every period with
    jitter and stalls, the ticks that fall due while busy are delivered in a
    bunch afterwards, the proposed command swings between the bounds.  On
    the stamps of the published commands: no two closer than half a period,
    and every move within the rate limit times the time between them (what
    issue 15 measured: 11 MPa/s against 100 kPa/s).
    """
    rng = np.random.default_rng(seed)
    rate = 5000.0
    sup = supervisor()
    inputs = np.cumsum(rng.normal(T_NS, 0.2 * T_NS, 400).clip(T_NS // 50))
    inputs[150:160] = inputs[160]                           # a burst after a stall
    events = sorted([(int(t), 1) for t in inputs] + [(k * T_NS, 0) for k in range(420)])
    busy_until, published = 0, []
    for t, is_input in events:
        now = max(t, busy_until)                             # delivered when free
        if not is_input:
            action = sup.tick(now)
            if action.command is not None:
                published.append((now, action.command))
            continue
        if sup.input_arrived(now):
            sup.begin_step()
            done = now + int(T_NS * rng.choice([0.1, 0.3, 0.9, 1.5, 3.0]))
            u = sup.step_done(rng.choice([0.0, 150000.0], 3), done)
            published.append((done, u))
            busy_until = done
    t = np.array([p[0] for p in published])
    u = np.array([p[1] for p in published])
    dt = np.diff(t) / NS
    assert np.min(np.diff(t)) >= T_NS // 2
    assert np.all(np.abs(np.diff(u, axis=0)) <= rate * dt[:, None] * (1 + 1e-12))
    assert sup.early_inputs > 0 and sup.steps > 100
    assert np.max(np.abs(np.diff(u, axis=0))) > 0.9 * rate * 0.1  # the limit was reached


def test_a_bunch_of_late_ticks_publishes_one_hold_and_skips_the_rest():
    sup = supervisor()
    sup.input_arrived(0)
    step(sup, [500.0] * 3)
    kinds = [sup.tick(4 * T_NS + d) for d in (0, 1_000, 2_000_000)]   # delivered together
    assert [a.kind for a in kinds] == ["hold"] * 3
    assert kinds[0].command is not None and kinds[1].command is None is kinds[2].command
    assert sup.holds == 1 and sup.skipped_cycles == 2
    assert sup.input_arrived(4 * T_NS + T_NS // 4) is False          # just after the hold
    assert sup.input_arrived(5 * T_NS) is True
    assert sup.status(5 * T_NS)[2]["skipped_cycles"] == 2


def test_the_rate_window_is_the_time_since_the_last_command_capped():
    sup = supervisor(stale_periods_warn=2.0)
    assert sup.rate_window_s(123) == 0.1                   # before the first: one period
    sup.input_arrived(0)
    step(sup, [0.0] * 3)
    assert sup.rate_window_s(T_NS // 2) == 0.05
    assert sup.rate_window_s(T_NS + T_NS // 2) == 0.15
    assert sup.rate_window_s(10 * T_NS) == pytest.approx(0.2)   # capped: 2 periods
    assert sup.rate_window_s(-5) == 0.1                    # the clock went back: one period
    sup.input_arrived(int(1.5 * T_NS))
    np.testing.assert_allclose(step(sup, [10_000.0] * 3), [750.0] * 3)   # 5000 Pa/s x 0.15 s


# ----------------------------------------------------------------- bumpless start
def test_the_first_step_starts_from_the_applied_pressures_read_back_first():
    sup = supervisor()
    sup.note_applied(5 * NS, [30_000.0, 20_000.0, 10_000.0], COMMAND)
    sup.note_applied(5 * NS, [1.0, 2.0], EFFORT)           # wrong length: ignored
    sup.note_applied(5 * NS, [math.nan, 1.0, 2.0], EFFORT)  # not finite: ignored
    assert sup.adopt_applied(0) is False                   # a simulated run starting
    sup.note_applied(6 * NS, [29_000.0, 21_000.0, 9_000.0], EFFORT)
    assert sup.adopt_applied(6 * NS) is True               # the read-back wins
    assert sup.seed_source == EFFORT
    np.testing.assert_array_equal(sup.last_command, [29_000.0, 21_000.0, 9_000.0])
    sup.input_arrived(6 * NS)
    out = step(sup, [0.0, 150_000.0, 9_100.0])             # one rate-limit step from there
    np.testing.assert_allclose(out, [28_500.0, 21_500.0, 9_100.0])
    sup.note_applied(7 * NS, [0.0] * 3, EFFORT)            # after the first command: ignored
    assert sup.adopt_applied(8 * NS) is False
    np.testing.assert_allclose(sup.last_command, out)


def test_without_a_read_back_the_other_controllers_last_command_is_taken():
    sup = supervisor()
    sup.note_applied(5 * NS, [30_000.0] * 3, COMMAND)
    assert sup.adopt_applied(5 * NS + 1) and sup.seed_source == COMMAND
    fresh = supervisor()                                   # nothing seen: pressure_min_pa
    assert fresh.adopt_applied(0) is False and fresh.seed_source == ""
    np.testing.assert_array_equal(fresh.last_command, [0.0] * 3)


# ----------------------------------------------------------------- the bench's hard limits
@pytest.mark.parametrize("changes, match", [
    ({"pressure_max_pa": 1.0e6}, r"pressure_max_pa \(1e\+06 Pa\) is above the bench's hard "
                                 r"limit limits.pressure_max = 150000 Pa \(/cfg/bench.yaml"),
    ({"pressure_min_pa": -1000.0}, r"pressure_min_pa \(-1000 Pa\) is below the bench's hard "
                                   r"limit limits.pressure_min = 0 Pa"),
])
def test_pressure_bounds_beyond_the_benchs_hard_limits_are_refused(changes, match):
    from types import SimpleNamespace as NSpace
    bench = NSpace(limits=NSpace(pressure_min_pa=0.0, pressure_max_pa=150000.0),
                   source="/cfg/bench.yaml")
    with pytest.raises(ValueError, match=match):
        config_from_values(values(**changes), 3, bench)
    assert config_from_values(values(pressure_max_pa=150000.0), 3, bench).pressure_max_pa \
        == 150000.0


def test_rejected_inputs_make_the_next_status_a_warning_with_the_reason():
    sup = supervisor()
    sup.input_arrived(0)
    step(sup, [0.0] * 3)
    sup.input_rejected(1.0, "implausible: line 1 reads 1e+12 uL/s")
    sup.input_rejected(1.1, "implausible: line 2 reads -5 uL/s")
    level, message, v = sup.status(T_NS // 2)
    assert level == WARN and v["rejected_inputs"] == 2
    assert message == ("running; 2 state_estimate dropped since the last report "
                       "(implausible: line 2 reads -5 uL/s)")
    assert sup.status(T_NS // 2)[:2] == (OK, "running")       # nothing new since


def test_the_first_step_waits_a_little_for_a_reading_of_the_applied_pressures():
    sup = supervisor()                                     # error: 10 periods
    assert sup.input_arrived(10 * NS, stamp_ns=10 * NS) is False   # nothing read yet
    assert sup.tick(10 * NS + T_NS).kind == "wait"
    sup.note_applied(10 * NS, [5_000.0] * 3, EFFORT)
    assert sup.tick(10 * NS + 2 * T_NS).kind == "step"     # read: step now, from it
    assert sup.adopt_applied(10 * NS) and sup.seed_source == EFFORT
    alone = supervisor()                                   # no read-back anywhere
    assert alone.input_arrived(10 * NS, stamp_ns=10 * NS) is False
    assert alone.tick(10 * NS + 9 * T_NS).kind == "wait"
    assert alone.tick(10 * NS + 10 * T_NS).kind == "step"  # ... but not for ever
    lockstep = supervisor()                                # a simulated run from 0: no wait
    assert lockstep.input_arrived(0, stamp_ns=0) is True


# ----------------------------------------------------------------- regulators not holding
def test_regulators_not_holding_the_commands_hold_without_stepping_then_resume_with_a_reset():
    """A restarted plant or driver at 0 Pa, its command subscription not matched
    yet: no step (no wind-up), the last command held (WARN) until the
    regulators hold it, then a resume with a controller reset."""
    sup = supervisor(pressure_rate_max_pa_s=100e3)
    assert sup.input_arrived(0)
    step(sup, [4000.0] * 3, 0)
    assert sup.input_arrived(T_NS)
    step(sup, [5000.0] * 3, T_NS)
    assert not sup.note_held([4000.0] * 3)            # the one before: a command on its way
    assert sup.note_held([0.0] * 3)                   # neither: not following
    assert sup.input_arrived(2 * T_NS) is False       # fresh input, but no step
    action = sup.tick(2 * T_NS + 1)
    assert action.kind == "hold" and action.command.tolist() == [5000.0] * 3
    assert "the regulators hold [0.0, 0.0, 0.0] Pa, not the commands" in action.log
    level, message, v = sup.status(2 * T_NS + 2)
    assert level == WARN and "a restarted plant or driver" in message
    assert v["commands_not_held"] == 1 and sup.input_age_s(2 * T_NS + 2) < 0.1
    assert sup.tick(3 * T_NS).command.tolist() == [5000.0] * 3   # held, never raised
    assert sup.note_held([5000.0] * 3)                # the regulators hold it: following
    assert sup.input_arrived(4 * T_NS)
    assert sup.begin_step() is True                   # resume: the node resets
    assert sup.status(4 * T_NS)[0] == OK


def test_samples_without_held_set_points_change_nothing():
    sup = supervisor()
    assert not sup.note_held([0.0] * 3)               # before the first command
    assert sup.input_arrived(0)
    step(sup, [4000.0] * 3, 0)
    for _ in range(5):
        assert not sup.note_held(None)                # an older bag, a driver that
        assert not sup.note_held([1.0, 2.0])          # does not know: nothing
    assert sup.held_check.following
