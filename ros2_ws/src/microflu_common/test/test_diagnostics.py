"""
The diagnostic_updater semantics of microflu_common.diagnostics (no rclpy).

Expected values are worked out by hand from diagnostic_updater's Jazzy
``_update_functions.py`` (FrequencyStatus, TimeStampStatus) and
``_diagnostic_status_wrapper.py`` (mergeSummary).
"""

import math

import numpy as np
import pytest

from microflu_common import diagnostics as d


def test_names_follow_node_colon_task():
    assert d.status_name("mpc", "flow controller") == "mpc: flow controller"


def test_frequency_window_levels_and_keys():
    f = d.FrequencyStatus(10.0, 10.0, tolerance=0.1, window_size=2, now_s=0.0)
    for _ in range(10):
        f.tick()
    s = f.run(1.0)                  # 10 events over the 1 s since the start
    assert (s.level, s.message) == (d.OK, "Desired frequency met")
    assert s.values == {"Events in window": "10", "Events since startup": "10",
                        "Duration of window (s)": "1.000000",
                        "Actual frequency (Hz)": "10.000000",
                        "Target frequency (Hz)": "10.000000",
                        "Minimum acceptable frequency (Hz)": "9.000000",
                        "Maximum acceptable frequency (Hz)": "11.000000"}
    for _ in range(5):
        f.tick()
    s = f.run(2.0)                  # window of 2 updates: 15 events in 2 s
    assert (s.level, s.message, s.values["Actual frequency (Hz)"]) == \
        (d.WARN, "Frequency too low.", "7.500000")
    s = f.run(3.0)                  # since t = 1: 5 events in 2 s
    assert s.level == d.WARN and s.values["Events in window"] == "5"
    s = f.run(4.0)                  # since t = 2: none
    assert (s.level, s.message) == (d.ERROR, "No events recorded.")
    for _ in range(40):
        f.tick()
    s = f.run(5.0)                  # since t = 3: 40 events in 2 s
    assert (s.level, s.message) == (d.WARN, "Frequency too high.")


def test_frequency_without_upper_bound_has_no_max_keys():
    f = d.FrequencyStatus(1.0, None, now_s=0.0)
    f.tick()
    s = f.run(0.5)
    assert s.level == d.OK and "Maximum acceptable frequency (Hz)" not in s.values
    assert "Target frequency (Hz)" not in s.values
    with pytest.raises(ValueError, match="window_size must be >= 1"):
        d.FrequencyStatus(1.0, window_size=0)


def test_timestamp_delays():
    t = d.TimeStampStatus(min_acceptable=-1.0, max_acceptable=5.0)
    s = t.run()
    assert (s.level, s.message) == (d.WARN, "No data since last update.")
    t.tick(9.5, 10.0)
    t.tick(9.0, 10.0)
    s = t.run()
    assert (s.level, s.message) == (d.OK, "Timestamps are reasonable.")
    assert s.values["Earliest timestamp delay:"] == "0.500000"
    assert s.values["Latest timestamp delay:"] == "1.000000"
    t.tick(2.0, 10.0)               # 8 s old
    s = t.run()
    assert (s.level, s.message) == (d.ERROR, "Timestamps too far in past seen.")
    assert s.values["Late diagnostic update count:"] == "1"
    t.tick(12.0, 10.0)              # 2 s in the future
    t.tick(0.0, 10.0)
    s = t.run()
    assert (s.level, s.message) == (d.ERROR, "Zero timestamp seen.")
    assert (s.values["Early diagnostic update count:"],
            s.values["Zero seen diagnostic update count:"]) == ("1", "1")


def test_topic_status_merges_both_like_composite_task():
    ts = d.TopicStatus("/flow_rates", 10.0, 10.0, window_size=1, now_s=0.0)
    assert ts.task == "/flow_rates topic status"
    for k in range(10):
        ts.tick(0.1 * (k + 1), stamp_s=0.1 * (k + 1) - 0.01)
    s = ts.run(1.0)
    assert (s.level, s.message) == (d.OK, "Desired frequency met; Timestamps are reasonable.")
    s = ts.run(2.0)                 # no message: frequency ERROR, stamps WARN
    assert (s.level, s.message) == (d.ERROR, "No events recorded.; No data since last update.")
    assert "Actual frequency (Hz)" in s.values and "Latest timestamp delay:" in s.values
    headerless = d.TopicStatus("/x", 1.0, stamped=False, now_s=0.0)
    headerless.tick(0.5)
    assert headerless.run(1.0).message == "Desired frequency met"


def test_merge_rules():
    s = d.Summary(d.OK, "")
    s.merge(d.WARN, "a")
    s.merge(d.OK, "ignored")
    s.merge(d.ERROR, "b")
    assert (s.level, s.message) == (d.ERROR, "a; b")


def test_quantile_window_matches_numpy_over_every_sample():
    rng = np.random.default_rng(3)
    x = rng.exponential(2.0, 5000)
    w = d.QuantileWindow(10000)
    for v in x:
        w.add(v)
    for q in (0.5, 0.95, 0.99, 1.0):
        assert w.quantile(q) == pytest.approx(np.percentile(x, 100 * q), rel=1e-12)
    assert w.mean() == pytest.approx(x.mean())
    small = d.QuantileWindow(100)
    for v in x:
        small.add(v)
    assert small.count == 5000 and len(small) == 100
    assert small.quantile(0.99) == pytest.approx(np.percentile(x[-100:], 99))
    assert math.isnan(d.QuantileWindow(5).quantile(0.5))
    vals = d.solve_time_values(w)
    assert vals["solve_time_count"] == 5000
    assert vals["solve_time_p99_ms"] == pytest.approx(np.percentile(x, 99))
    assert d.solve_time_values(d.QuantileWindow(5))["solve_time_p99_ms"] == ""


def test_startup_waits_without_error():
    assert d.startup_status(3.0, "measurement") == (d.OK, "waiting for first measurement")
    assert d.startup_status(30.0, "measurement") == \
        (d.WARN, "waiting for first measurement for 30 s")
