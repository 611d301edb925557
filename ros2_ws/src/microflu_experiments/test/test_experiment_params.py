"""
The recorder's and the replay's parameter tables keep every name, default,
range and read-only flag the nodes declared before the tables (written out
here from those declarations), and their values check as the nodes expect.
"""

import math

import pytest

from microflu_experiments.recorder_params import TABLE as RECORDER
from microflu_experiments.replay_params import TABLE as REPLAY

#: name: (default, range, type) as declared by hand before the tables; every
#: parameter of both nodes was read-only
RECORDER_BEFORE = {
    "topics": (["flow_rates", "pressure_commands", "plant_state", "state_estimate",
                "flow_estimate", "flow_setpoints", "setpoint_preview", "regulator_model",
                "/diagnostics", "/rosout", "/parameter_events"], None, "strs"),
    "bag_path": ("", None, "str"),
    "bag_root": (".", None, "str"),
    "bag_prefix": ("microflu", None, "str"),
    "chunk_size_bytes": (786432, (1024, 1 << 30), "int"),
    "compression": ("none", None, "str"),
    "flush_period_s": (0.5, (0.01, 1.0), "float"),
    "fsync": (False, None, "bool"),
    "qos_depth": (100, (1, 100000), "int"),
    "discovery_period_s": (0.5, (0.05, 60.0), "float"),
    "wake_topics": (["pressure_commands"], None, "strs"),
    "idle_drain_period_s": (0.25, (0.01, 1.0), "float"),
    "custom_data": ([], None, "strs"),
}
REPLAY_BEFORE = {
    "bag_path": ("", None, "str"),
    "rate": (1.0, (1.0e-3, 1.0e4), "float"),
    "start_offset_s": (0.0, (0.0, 1.0e9), "float"),
    "topics": ([], None, "strs"),
    "loop": (False, None, "bool"),
    "publish_clock": (False, None, "bool"),
    "clock_rate_hz": (100.0, (0.1, 10000.0), "float"),
    "start_delay_s": (1.0, (0.0, 3600.0), "float"),
    "wait_for_topics": ([], None, "strs"),
    "wait_timeout_s": (10.0, (0.0, 3600.0), "float"),
    "exit_when_done": (True, None, "bool"),
    "progress_period_s": (5.0, (0.0, 3600.0), "float"),
    "qos_depth": (100, (1, 100000), "int"),
}


@pytest.mark.parametrize("table, before", [(RECORDER, RECORDER_BEFORE),
                                           (REPLAY, REPLAY_BEFORE)])
def test_tables_keep_the_declarations(table, before):
    assert table.names == list(before)                  # same names, same order
    defaults = table.defaults()
    for name, (default, rng, kind) in before.items():
        p = table[name]
        assert (defaults[name], p.range, p.type, p.read_only) == (default, rng, kind, True), name


def test_compression_choices_are_the_writers():
    assert RECORDER["compression"].choices == ("none", "lz4", "zstd")


@pytest.mark.parametrize("table, name, value, match", [
    (RECORDER, "flush_period_s", 2.0, r"'flush_period_s' must be a number in s in "
                                      r"\[0.01, 1.0\], got 2.0"),
    (RECORDER, "qos_depth", 0, r"'qos_depth' must be an integer in messages"),
    (RECORDER, "topics", "flow_rates", r"'topics' must be a list of strings"),
    (RECORDER, "custom_data", [1], r"'custom_data' entry must be a string, got 1"),
    (REPLAY, "rate", 0.0, r"'rate' must be a number in \[0.001, 10000.0\], got 0.0"),
    (REPLAY, "rate", math.inf, r"'rate' must be a number"),
    (REPLAY, "wait_for_topics", ["/a", 2], r"'wait_for_topics' entry must be a string"),
])
def test_values_are_checked_by_name(table, name, value, match):
    with pytest.raises(ValueError, match=match):
        table.check({name: value})


def test_integers_pass_for_floats():
    assert REPLAY.check({"rate": 10, "start_offset_s": 5}) == {"rate": 10.0,
                                                               "start_offset_s": 5.0}
