"""The driver's parameter table and configuration rules: the table keeps every
name, default, range and read-only flag the node had; its params file is what
the table writes; the cross-parameter rules refuse with the key and the reason."""

import math
from pathlib import Path

import pytest
import yaml
from microflu_fluigent_driver.config import (DriverConfig, check_channels,
                                             parse_simulated_instrument, with_tuning)
from microflu_fluigent_driver.fluigent_params import TABLE
from microflu_plant.bench import load_bench

ROOT = Path(__file__).resolve().parents[4]
BENCH = load_bench(ROOT / "config" / "bench.yaml")
LINES = BENCH.line_names

#: the node's parameters before the table (fluigent_node.py at 9532118): name ->
#: (default on the reference bench, range, read-only); the independent record
#: (plus ``regulation``, added since with its default keeping the old behaviour)
BEFORE = {
    "pressure_channels": ([0, 1, 2], None, True),
    "sensor_channels": ([0, 1, 2], None, True),
    "instrument_serials": ([], None, True),
    "simulated_instruments": ([], None, True),
    "regulation": ("pressure", None, True),       # added with the vendor baseline
    "sensor_rate_hz": (10.0, (0.1, 1000.0), True),
    "pressure_max_pa": (150000.0, (0.0, 1.0e6), True),
    "pressure_min_pa": (0.0, (-1.0e5, 1.0e6), True),
    "pressure_rate_max_pa_s": (BENCH.limits.pressure_rate_max_pa_s, (1.0, 1.0e7), False),
    "watchdog_timeout_s": (0.5, (0.01, 60.0), False),
    "safe_pressure_pa": (0.0, (-1.0e5, 1.0e6), True),
    "reconnect_initial_s": (0.5, (0.01, 60.0), True),
    "reconnect_max_s": (10.0, (0.01, 3600.0), True),
}


def _values(**changes):
    values = TABLE.defaults(BENCH)
    values.update(changes)
    return TABLE.check(values, BENCH.n_lines)


# ----------------------------------------------------------------- the table
def test_table_keeps_every_name_default_range_and_read_only_flag():
    assert TABLE.names == list(BEFORE)
    defaults = TABLE.defaults(BENCH)
    for p in TABLE:
        default, rng, read_only = BEFORE[p.name]
        assert (defaults[p.name], p.range, p.read_only) == (default, rng, read_only), p.name


def test_params_file_holds_the_defaults():
    # that the file is what the table writes: microflu_experiments/test/test_param_docs.py
    text = (ROOT / "config" / "fluigent.yaml").read_text()
    values = yaml.safe_load(text)["/**"]["ros__parameters"]
    assert TABLE.check(values, BENCH.n_lines) == {k: TABLE.defaults(BENCH)[k] for k in values}


@pytest.mark.parametrize("name, value, match", [
    ("watchdog_timeout_s", -1.0, r"'watchdog_timeout_s' must be a number in s in \[0.01, 60.0\]"),
    ("pressure_rate_max_pa_s", math.inf, r"'pressure_rate_max_pa_s' must be a number in Pa/s"),
    ("pressure_channels", [0, 1], r"'pressure_channels' has 2 values, expected 3"),
    ("sensor_channels", [0, 1.5, 2], r"'sensor_channels' entry must be an? integer"),
    ("simulated_instruments", "LineUP:1:0:", r"'simulated_instruments' must be a list"),
    ("sensor_rate_hz", 0.0, r"'sensor_rate_hz' must be a number in Hz in \[0.1, 1000.0\]"),
])
def test_table_refuses_a_bad_value_naming_the_key(name, value, match):
    with pytest.raises(ValueError, match=match):
        TABLE.check({name: value}, BENCH.n_lines)


# ----------------------------------------------------------------- the rules
def test_config_from_the_defaults():
    cfg = DriverConfig.from_values(_values(), LINES)
    assert cfg.line_names == tuple(LINES) and cfg.n_lines == 3
    assert cfg.pressure_channels == cfg.sensor_channels == (0, 1, 2)
    assert cfg.instrument_serials == () and cfg.simulated == ()
    lim = cfg.limits
    assert (lim.pressure_min_pa, lim.pressure_max_pa, lim.rate_max_pa_s) == (0.0, 150e3, 1e5)
    assert (lim.safe_pressure_pa, lim.watchdog_timeout_s, lim.max_step_s) == (0.0, 0.5, 0.25)
    b = cfg.backoff()
    assert [b.next_delay() for _ in range(3)] == [0.5, 1.0, 2.0]


def test_a_slow_rate_allows_longer_steps_and_the_backoff_cap_is_at_least_the_start():
    cfg = DriverConfig.from_values(_values(sensor_rate_hz=2.0, reconnect_initial_s=5.0,
                                           reconnect_max_s=1.0), LINES)
    assert cfg.limits.max_step_s == 1.25  # 2.5 periods
    b = cfg.backoff()
    assert [b.next_delay() for _ in range(2)] == [5.0, 5.0]


def test_simulated_instruments_are_parsed():
    cfg = DriverConfig.from_values(_values(simulated_instruments=["LineUP:1234:0:3,3"],
                                           instrument_serials=[1234]), LINES)
    (sim,) = cfg.simulated
    assert (sim.type_name, sim.serial, sim.version, sim.config) == ("LineUP", 1234, 0, (3, 3))
    assert cfg.instrument_serials == (1234,)


@pytest.mark.parametrize("changes, match", [
    (dict(pressure_channels=[0, 0, 1]), r"'pressure_channels' lists a channel twice: \[0, 0, 1\]"),
    (dict(sensor_channels=[0, -1, 1]), r"'sensor_channels' has negative channel indices"),
    (dict(simulated_instruments=["LineUP:x:0:3,3"]), r"'LineUP:x:0:3,3': expected 'TYPE:SERIAL"),
    (dict(pressure_min_pa=2e3, pressure_max_pa=1e3),
     r"pressure_min_pa \(2000.0\) must be below pressure_max_pa \(1000.0\)"),
    (dict(safe_pressure_pa=2e5), r"safe_pressure_pa \(200000.0\) must lie in \[pressure_min_pa"),
])
def test_rules_across_parameters_refuse_with_the_reason(changes, match):
    with pytest.raises(ValueError, match=match):
        DriverConfig.from_values(_values(**changes), LINES)


def test_channel_check_wants_one_per_line():
    with pytest.raises(ValueError, match=r"'x' has 2 entries, expected 3 \(one SDK channel"):
        check_channels("x", [0, 1], LINES)
    assert check_channels("x", [2, 0, 1], LINES) == (2, 0, 1)


def test_simulated_instrument_spec_parsing():
    assert parse_simulated_instrument("MFCS_EZ:12:0:4,0") == ("MFCS_EZ", 12, 0, [4, 0])
    assert parse_simulated_instrument("LineUP:1:2:") == ("LineUP", 1, 2, [])
    with pytest.raises(ValueError, match=r"serial must be in \[1, 65535\]"):
        parse_simulated_instrument("LineUP:0:0:1")
    with pytest.raises(ValueError, match="expected 'TYPE:SERIAL:VERSION"):
        parse_simulated_instrument("LineUP:1:0")


def test_tuning_changes_only_the_live_parameters():
    lim = DriverConfig.from_values(_values(), LINES).limits
    out = with_tuning(lim, {"pressure_rate_max_pa_s": 5000, "watchdog_timeout_s": 0.2,
                            "pressure_max_pa": 1.0}, 3)
    assert (out.rate_max_pa_s, out.watchdog_timeout_s) == (5000.0, 0.2)
    assert out.pressure_max_pa.tolist() == [150e3] * 3
    with pytest.raises(ValueError, match="rate_max_pa_s must be a finite number > 0"):
        with_tuning(lim, {"pressure_rate_max_pa_s": 0.0}, 3)
