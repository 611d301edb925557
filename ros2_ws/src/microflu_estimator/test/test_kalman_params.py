"""
kalman_node's parameter table and the cross-parameter rules (no rclpy):
the defaults are the paper's simulation tuning, the per-value checks name the
key, and tuning() builds exactly what the kalman core builds by hand.
"""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml
from microflu_estimator.kalman import (initial_covariance, measurement_noise,
                                       paper_measurement_noise, paper_process_noise)
from microflu_estimator.kalman_params import (PRESSURE_NOISE_FLOOR_PA, REAL_RIG_TUNING, TABLE,
                                              TUNING_PARAMETERS, tuning)
from microflu_plant.bench import load_bench
from microflu_plant.simplified_model import SimplifiedModel

BENCH = load_bench(Path(__file__).resolve().parents[4] / "config" / "bench.yaml")
MODEL = SimplifiedModel(BENCH)
N = BENCH.n_lines


def _values(**changes):
    values = TABLE.defaults(BENCH)
    values.update(changes)
    return TABLE.check(values, N)


def test_defaults_are_the_papers_simulation_tuning():
    d = TABLE.defaults(BENCH)
    assert d["sample_time_s"] == 0.1 and d["beta"] == 1.0e-4
    assert d["r_diag_m6_s2"] == [1.0e-20] * N
    assert d["q_flow_diag_m6_s2"] == [] and d["q_pressure_diag"] == []
    assert d["initial_command_pa"] == [0.0] * N and d["command_wait_s"] == 0.02
    cfg = tuning(MODEL, _values())
    assert not cfg.pressures                              # the paper's flows-only filter
    np.testing.assert_array_equal(cfg.q, paper_process_noise(MODEL, 1.0e-4))
    np.testing.assert_array_equal(cfg.r, np.eye(N) * 1.0e-20)
    np.testing.assert_array_equal(cfg.p0, initial_covariance(MODEL, 1.0e-18, 1.0e8))
    assert (cfg.timeout_warn_s, cfg.timeout_error_s) == (0.5, 2.0)
    np.testing.assert_array_equal(cfg.initial_command, np.zeros(N))


def test_pressure_measurements_use_the_benchs_sensor_noise():
    """
    Read-backs on: R_p = (bench pressure_sensor.noise_std)^2 = (50 Pa)^2 after
    the flow block; a bench without read-back noise gets the 10 Pa floor.
    """
    d = TABLE.defaults(BENCH)
    assert d["use_pressure_measurements"] is False and d["adopt_regulator_models"] is True
    assert BENCH.pressure_noise_std_pa == 50.0
    assert d["r_pressure_diag_pa2"] == [2500.0] * N
    cfg = tuning(MODEL, _values(use_pressure_measurements=True))
    assert cfg.pressures and cfg.r.shape == (2 * N, 2 * N)
    np.testing.assert_array_equal(cfg.r[:N, :N], np.eye(N) * 1.0e-20)
    np.testing.assert_array_equal(cfg.r[N:, N:], np.eye(N) * 2500.0)
    assert not cfg.r[:N, N:].any() and not cfg.r[N:, :N].any()
    exact = dataclasses.replace(BENCH, pressure_noise_std_pa=0.0)
    assert TABLE.defaults(exact)["r_pressure_diag_pa2"] == [PRESSURE_NOISE_FLOOR_PA ** 2] * N
    with pytest.raises(ValueError, match=r"r_pressure_diag_pa2.* entry"):
        _values(r_pressure_diag_pa2=[1.0] * N)          # below the floor


def test_structural_parameters_are_read_only_and_not_tuning():
    structural = {"sample_time_s", "command_wait_s", "use_pressure_measurements"}
    assert {p.name for p in TABLE if p.read_only} == structural
    assert set(TUNING_PARAMETERS) == set(TABLE.names) - structural
    assert all(p.unit and p.description for p in TABLE)


def test_the_real_rig_tuning_in_the_doc_is_accepted():
    rig = yaml.safe_load(REAL_RIG_TUNING)
    cfg = tuning(MODEL, _values(**rig))
    np.testing.assert_array_equal(np.diag(cfg.q), rig["q_flow_diag_m6_s2"]
                                  + rig["q_pressure_diag"])
    assert "q_flow_diag_m6_s2: [50.0e-20" in TABLE.yaml(bench=BENCH)


def test_tuning_equals_the_core_built_by_hand():
    rng = np.random.default_rng(3)
    r = list(rng.uniform(1e-21, 1e-19, N))
    values = _values(beta=3.0e-3, r_diag_m6_s2=r, initial_flow_variance_m6_s2=2.0e-18,
                     initial_pressure_variance=4.0e7, initial_command_pa=[1.0e3] * N,
                     use_pressure_measurements=True)
    cfg = tuning(MODEL, values)
    np.testing.assert_array_equal(cfg.q, paper_process_noise(MODEL, 3.0e-3))
    np.testing.assert_array_equal(cfg.r, measurement_noise(
        MODEL, paper_measurement_noise(MODEL, r), values["r_pressure_diag_pa2"]))
    np.testing.assert_array_equal(cfg.p0, initial_covariance(MODEL, 2.0e-18, 4.0e7))


@pytest.mark.parametrize("changes, match", [
    ({"beta": 0.0}, r"beta must be finite and > 0, got 0.0"),
    ({"r_diag_m6_s2": [1e-20, -1e-20, 1e-20]}, r"r_diag .* must be > 0"),
    ({"q_flow_diag_m6_s2": [1e-20] * 3}, r"q_flow_diag .* must be 4 numbers"),
    ({"q_pressure_diag": [-1.0] * 9}, r"q_pressure_diag .* must be >= 0"),
    ({"initial_pressure_variance": 0.0}, r"initial pressure_variance must be finite and > 0"),
    ({"measurement_timeout_warn_s": 1.0, "measurement_timeout_error_s": 0.5},
     r"need 0 < measurement_timeout_warn_s \(1.0\) <= measurement_timeout_error_s \(0.5\)"),
])
def test_cross_parameter_rules_name_the_key(changes, match):
    with pytest.raises(ValueError, match=match):
        tuning(MODEL, _values(**changes))


def test_initial_command_must_match_the_inputs():
    """
    The core's own check, for values that did not go through the table
    (one command per model input).
    """
    with pytest.raises(ValueError, match=rf"initial_command_pa must be {N} finite pressures"):
        tuning(MODEL, {**_values(), "initial_command_pa": [0.0] * (N - 1)})


@pytest.mark.parametrize("name, value, match", [
    ("r_diag_m6_s2", [1e-20] * (N - 1), rf"'r_diag_m6_s2' has {N - 1} values, expected {N}"),
    ("initial_command_pa", [0.0, float("inf"), 0.0], r"'initial_command_pa' entry must be"),
    ("q_pressure_diag", "paper", r"'q_pressure_diag' must be a list of numbers"),
    ("sample_time_s", 0.0, r"'sample_time_s' must be a number in s in \[1.0e-4, 100.0\], got 0.0"),
    ("command_wait_s", 11.0, r"'command_wait_s' must be a number in s in \[0.0, 10.0\]"),
    ("betta", 1.0, r"unknown parameter 'betta' for kalman \(did you mean \['beta'\]"),
])
def test_per_value_checks_name_the_key_and_the_expected_value(name, value, match):
    with pytest.raises(ValueError, match=match):
        TABLE.check({name: value}, N)


def test_yaml_reads_back_as_the_defaults():
    text = TABLE.yaml(bench=BENCH)
    loaded = yaml.safe_load(text)["/**"]["ros__parameters"]
    expected = {k: v for k, v in TABLE.defaults(BENCH).items()
                if k not in ("q_flow_diag_m6_s2", "q_pressure_diag")}   # commented out
    assert loaded == expected
    assert "# q_flow_diag_m6_s2: []" in text
