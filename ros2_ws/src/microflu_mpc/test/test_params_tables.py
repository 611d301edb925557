"""
The parameter tables of mpc_node, pi_node and reference_node keep every
name, default, range and read-only flag the nodes declared before the tables,
and the params files in config/ are what the tables write.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml
from microflu_plant.bench import load_bench

from microflu_mpc import mpc_params, pi_params, reference_params

CONFIG = Path(__file__).resolve().parents[4] / "config"
BENCH = load_bench(CONFIG / "bench.yaml")
INF = math.inf

#: name: (default on the reference bench, range, read-only), as declared before the tables
SHARED = {
    "flow_setpoints_ul_s": ([0.0] * 3, None, False),
    "pressure_min_pa": (0.0, (-1.0e5, 1.0e7), False),
    "pressure_max_pa": (150000.0, (-1.0e5, 1.0e7), False),
    "pressure_rate_max_pa_s": (100000.0, (1.0e-3, 1.0e8), False),
    "flow_min_ul_s": ([0.0] * 3, None, False),
    "flow_max_ul_s": ([INF] * 3, None, False),
    "sample_time_s": (0.1, (1.0e-3, 10.0), False),
    "stale_periods_warn": (3.0, (1.0, 1.0e6), False),
    "stale_periods_error": (10.0, (1.0, 1.0e6), False),
    "resume_window_s": (60.0, (0.0, 1.0e9), True),
}
#: the loop monitor and PI fallback of the MPC controllers (issue 13)
MONITOR = {
    "loop_monitor_enabled": (True, None, False),
    "loop_monitor_window_s": (4.0, (0.5, 600.0), False),
    "loop_monitor_amplitude_ul_s": (0.3, (1.0e-3, 100.0), False),
    "loop_monitor_crossings": (6, (2, 1000), False),
    "loop_monitor_command_swing_pa": (3000.0, (1.0, 1.0e6), False),
    "loop_monitor_growth_ratio": (3.0, (1.01, 1.0e3), False),
    "loop_monitor_settle_s": (3.0, (0.0, 600.0), False),
    "loop_monitor_innovation_ratio": (25.0, (1.0, 1.0e9), False),
    "loop_monitor_reset": (False, None, False),
    "fallback_enabled": (False, None, False),
    "fallback_hold_s": (10.0, (0.0, 3600.0), False),
    "fallback_kp_pa_s_m3": ([5.0e11, 8.5e10, 5.0e11], (0.0, INF), False),
    "fallback_ki_pa_m3": ([2.5e12, 1.5e12, 2.5e12], (0.0, INF), False),
}
EXPECTED = {
    "mpc": (mpc_params.TABLE, dict(SHARED, **MONITOR, **{
        "horizon": (10, (1, 200), False),
        "alpha": (1.0e-7, (1.0e-15, 1.0e6), False),
        "flow_bound_penalty": (1.0e3, (1.0e-3, 1.0e9), False),
        "offset_filter_time_s": (1.0, (1.0e-3, INF), False),
        "qp_solver": ("daqp", None, True),
        "use_preview": (False, None, False)})),
    "pi": (pi_params.TABLE, dict(SHARED, **{
        "kp_pa_s_m3": ([5.0e11] * 3, (0.0, INF), False),
        "ki_pa_m3": ([2.5e12] * 3, (0.0, INF), False),
        "flow_range_ul_s": (16.7, (1.0e-3, 1.0e6), False),
        "flow_tolerance_ul_s": (2.0, (0.0, 1.0e6), False),
        "stamp_tolerance_s": (1.0, (1.0e-3, 1.0e6), False)})),
    "reference": (reference_params.TABLE, {
        "profile_file": ("", None, True),
        "profile_name": ("different_steps", None, True),
        "controller_node": ("mpc", None, True),
        "ramp_update_period_s": (0.1, (0.001, 60.0), True),
        "start_time_s": (0.0, (0.0, 1.0e10), True),
        "response_timeout_s": (5.0, (0.01, 600.0), False),
        "lockstep": (False, None, True),
        "sample_time_s": (0.1, (1.0e-4, 60.0), True),
        "preview_steps": (0, (0, 10000), True)}),
}


@pytest.mark.parametrize("node", sorted(EXPECTED))
def test_tables_keep_names_defaults_ranges_and_read_only(node):
    table, expected = EXPECTED[node]
    assert table.names == list(expected)
    assert table.node == node
    defaults = table.defaults(BENCH)
    for name, (default, rng, read_only) in expected.items():
        assert defaults[name] == default, name
        assert table[name].range == rng, name
        assert table[name].read_only is read_only, name


def test_qp_solver_choices_are_the_back_ends_and_others_are_refused():
    param = mpc_params.TABLE["qp_solver"]
    assert param.choices == ("daqp", "osqp")
    assert param.check("osqp") == "osqp"
    with pytest.raises(ValueError, match=r"qp_solver"):
        param.check("qpoases")


@pytest.mark.parametrize("node, values", [("mpc", {}), ("pi", pi_params.PAPER_GAINS),
                                          ("reference", {})])
def test_params_files_hold_the_defaults_or_the_papers_gains(node, values):
    # that each file is what its table writes: microflu_experiments/test/test_param_docs.py
    table = EXPECTED[node][0]
    text = (CONFIG / f"{node}.yaml").read_text()
    loaded = yaml.safe_load(text)["/**"]["ros__parameters"]
    want = {**table.defaults(BENCH), **values}
    assert table.check(loaded, BENCH.n_lines) == {k: want[k] for k in loaded}


def test_params_values_are_checked_by_the_table():
    with pytest.raises(ValueError, match=r"'horizon' must be an integer in steps in \[1, 200\]"):
        mpc_params.TABLE.check({"horizon": 2.5})
    with pytest.raises(ValueError, match=r"'kp_pa_s_m3' has 2 values, expected 3"):
        pi_params.TABLE.check({"kp_pa_s_m3": [1.0, 2.0]}, n_lines=3)
    with pytest.raises(ValueError, match=r"'offset_filter_time_s' must be a number in s"):
        mpc_params.TABLE.check({"offset_filter_time_s": math.nan})
    assert mpc_params.TABLE.check({"offset_filter_time_s": INF}) == {"offset_filter_time_s": INF}
