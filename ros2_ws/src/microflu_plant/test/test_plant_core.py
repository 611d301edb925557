"""
plant_node's pure parts without DDS: the sim-time schedule, the reported
texts and the parameter table (names, defaults and ranges as the node had
them before the table).
"""

from pathlib import Path

import pytest
from microflu_plant.bench import load_bench
from microflu_plant.plant_core import (LoopWatch, SimSchedule, plant_status, timeout_message,
                                       timeout_to_log)
from microflu_plant.plant_params import TABLE

BENCH = load_bench(Path(__file__).resolve().parents[4] / "config" / "bench.yaml")


# ------------------------------------------------------------ schedule
@pytest.mark.parametrize("rate", [10.0, 3.0, 7.0, 1000.0, 0.1])
def test_the_period_is_the_rounded_nanoseconds_of_one_sample(rate):
    s = SimSchedule(rate)
    assert s.period_ns == int(round(1e9 / rate))
    assert s.period_s == s.period_ns * 1e-9


def test_samples_are_whole_periods_and_the_clock_never_drifts():
    s = SimSchedule(3.0)
    for _ in range(3000):
        s.advance()
    assert s.t_ns == 3000 * 333_333_333
    assert s.next_s() == 3001 * 333_333_333 * 1e-9


def test_the_run_ends_at_sim_duration_s():
    s = SimSchedule(10.0, duration_s=1.0)
    steps = 0
    while not s.finished():
        s.advance()
        steps += 1
    assert steps == 10 and s.t_ns == 1_000_000_000
    assert not SimSchedule(10.0, duration_s=0.0).finished()


def test_unpaced_steps_are_always_due():
    s = SimSchedule(10.0, real_time_factor=0.0)
    s.start(100.0)
    assert s.wait_s(100.0) == 0.0 and s.wait_s(50.0) == 0.0


def test_paced_steps_wait_for_their_wall_time_and_the_pace_can_change():
    s = SimSchedule(10.0, real_time_factor=2.0)
    s.start(10.0)
    assert s.wait_s(10.0) == pytest.approx(0.05)
    assert s.wait_s(10.05) == 0.0
    s.advance()
    s.set_factor(0.5, 10.05)             # re-anchored at t = 0.1 s, wall 10.05
    assert s.wait_s(10.05) == pytest.approx(0.2)
    assert s.pacer.factor == 0.5


def test_a_bad_rate_is_refused():
    with pytest.raises(ValueError, match=r"'sensor_rate_hz' must be a number of Hz > 0, got 0"):
        SimSchedule(0)


# ------------------------------------------------------------ texts
def test_timeouts_are_logged_the_first_time_and_every_100th():
    assert [n for n in range(1, 401) if timeout_to_log(n)] == [1, 100, 200, 300, 400]


def test_the_timeout_message_names_the_late_topics():
    assert timeout_message(["pressure_commands", "reference_ack"], 1_200_000_000, 2.0, 3) == (
        "no answer on ['pressure_commands', 'reference_ack'] for t=1.200 s within 2.0 s; "
        "going on with the last one (3 times so far)")


@pytest.mark.parametrize("rejected, timeouts, level, message", [
    (0, 0, "OK", "running"),
    (2, 0, "WARN", "2 malformed commands dropped"),
    (0, 5, "WARN", "running; 5 lockstep timeouts"),
    (1, 4, "WARN", "1 malformed commands dropped; 4 lockstep timeouts"),
])
def test_status_warns_on_dropped_commands_and_timeouts(rejected, timeouts, level, message):
    got = plant_status("sim", 1.5, [1.0, 2.0, 3.0], rejected, timeouts)
    assert got[:2] == (level, message)
    assert got[2] == {"clock_mode": "sim", "sim_time_s": 1.5, "command_pa": [1.0, 2.0, 3.0],
                      "rejected_commands": rejected, "lockstep_timeouts": timeouts,
                      "clamped_commands": 0}


def test_the_watch_warns_once_when_the_commands_stop_and_again_after_they_resume():
    w = LoopWatch(0.5)
    assert not w.check(100.0, {})                  # no command yet: nothing to miss
    w.command(100.0)
    assert not w.check(100.5, {}) and w.problems(100.5) == []
    assert w.check(100.51, {}) and not w.check(101.0, {})     # reported once, at once
    level, message, values = plant_status("wall", None, [0.0], 0, 0,
                                          watched=(w.problems(101.25), w.values()))
    assert (level, message) == ("WARN", "no pressure_commands for 1.2 s (timeout 0.5 s): "
                                        "holding the last command; is the controller running?")
    assert values["command_stops"] == 1 and values["listeners_left"] == 0
    w.command(102.0)
    assert w.problems(102.0) == [] and not w.check(102.4, {})
    assert w.check(103.0, {}) and w.command_stops == 2


def test_the_watch_tells_each_listener_leaving_once():
    w = LoopWatch(0.5)
    assert not w.check(0.0, {"flow_rates": 3, "plant_state": 1})
    assert not w.check(0.1, {"flow_rates": 4, "plant_state": 1})    # one more: fine
    assert w.check(0.2, {"flow_rates": 2, "plant_state": 0})
    assert w.problems(0.2) == ["2 listener(s) of flow_rates left (4 -> 2)",
                               "1 listener(s) of plant_state left (1 -> 0)"]
    assert w.problems(0.3) == [] and w.values()["listeners_left"] == 3
    assert not w.check(0.3, {"flow_rates": 3, "plant_state": 1})    # back: no news
    assert [w.graph_due(t) for t in (5.0, 5.5, 5.99, 6.0, 6.2, 3.0)] == [
        True, False, False, True, False, True]           # once a second; a clock going back
    with pytest.raises(ValueError, match=r"command_timeout_s must be > 0 \(s\), got 0"):
        LoopWatch(0)


def test_wall_mode_reports_no_sim_time():
    assert plant_status("wall", None, [0.0], 0, 0)[2]["sim_time_s"] == ""


# ------------------------------------------------------------ parameters
#: the node's parameters as it declared them before the table (the oracle):
#: name -> (default, range, read_only)
BEFORE = {
    "sensor_rate_hz": (10.0, (0.1, 1000.0), True),
    "noise_std_m3_s": (1.0e-10, (0.0, 1.0e-6), False),
    "seed": (0, (0, 2**31 - 1), True),
    "clock_mode": ("wall", None, True),
    "lockstep": (True, None, True),
    "start_wait_s": (0.5, (0.0, 60.0), True),
    "min_listeners": (1, (1, 100), True),
    "min_state_listeners": (0, (0, 100), True),
    "lockstep_ack_topics": ([], None, True),
    "lockstep_timeout_s": (2.0, (0.001, 60.0), False),
    "real_time_factor": (0.0, (0.0, 1.0e6), False),
    "sim_duration_s": (0.0, (0.0, 1.0e7), False),
    "max_substep_s": (0.02, (1.0e-5, 1.0), True),
    "command_timeout_s": (0.5, (0.01, 3600.0), True),      # added with the loop watch
    "initial_command_pa": ([0.0, 0.0, 0.0], None, False),
}


def test_the_table_keeps_every_name_default_range_and_read_only_flag():
    assert TABLE.names == list(BEFORE)
    defaults = TABLE.defaults(BENCH)
    for name, (default, rng, read_only) in BEFORE.items():
        assert defaults[name] == default, name
        assert TABLE[name].range == rng, name
        assert TABLE[name].read_only == read_only, name
    assert TABLE["noise_std_m3_s"].default.get(BENCH) == BENCH.flowmeter_noise_std_m3_s


@pytest.mark.parametrize("values, match", [
    ({"clock_mode": "sims"}, r"'clock_mode' must be a string one of \['wall', 'sim'\], "
                             r"got 'sims'"),
    ({"initial_command_pa": [1.0, 2.0]}, r"'initial_command_pa' has 2 values, expected 3 "
                                         r"\(one per line, Pa gauge\)"),
    ({"initial_command_pa": [1.0, float("nan"), 2.0]},
     r"'initial_command_pa' entry must be a number in Pa gauge, got nan"),
    ({"lockstep_timeout_s": 0.0}, r"'lockstep_timeout_s' must be a number in s in "
                                  r"\[0\.001, 60\.0\], got 0\.0"),
    ({"real_time_factor": -1.0}, r"'real_time_factor' must be a number in \[0\.0, "),
    ({"lockstep_ack_topics": "reference_ack"}, r"'lockstep_ack_topics' must be a list of "
                                               r"strings"),
])
def test_bad_values_are_refused_with_the_key_and_the_expected_value(values, match):
    with pytest.raises(ValueError, match=match):
        TABLE.check(values, n_lines=3)


def test_integers_are_accepted_where_a_number_is_expected():
    assert TABLE.check({"sensor_rate_hz": 20, "initial_command_pa": [1, 2, 3]}, n_lines=3) == {
        "sensor_rate_hz": 20.0, "initial_command_pa": [1.0, 2.0, 3.0]}
