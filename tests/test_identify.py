"""The identification end to end (issue 12): excitation through the graph on
a simulated rig whose regulator orders differ from the file's -> bag -> fit
-> a bench file that kalman_node and mpc_node load; and bad data gets one
line, status 2 and no bench file."""

from __future__ import annotations

import json

import numpy as np
import pytest
from microflu_estimator.kalman_node import KalmanNode
from microflu_experiments import identify
from microflu_mpc.mpc_node import MPCNode
from microflu_plant.bench import load_bench
from microflu_plant.hydraulics import lumped_elements
from ros_harness import CONFIG, RosHarness

RIG = CONFIG / "rigs" / "order_changed.yaml"
#: a shorter excitation than the default (one cycle of steps, 2 x 10 s of PRBS): ~45 s simulated
SHORT = ["--set", "excitation.step_cycles=1", "--set", "excitation.prbs_duration_s=10.0"]


@pytest.fixture(scope="module")
def identified(tmp_path_factory):
    out = tmp_path_factory.mktemp("identify") / "run"
    code = identify.main(["--config-dir", str(CONFIG), "--plant-bench", str(RIG),
                          "--results", str(out), "--no-experiments", *SHORT])
    assert code == 0
    return out


def test_the_run_leaves_the_bag_the_bench_file_and_the_report(identified):
    assert (identified / "identification" / "bag" / "metadata.yaml").is_file()
    for name in ("bench_identified.yaml", "identification_report.md", "validation.png",
                 "identification.json"):
        assert (identified / name).is_file(), name
    assert not (identified / "nominal").exists()       # --no-experiments


def test_the_fit_finds_the_rigs_orders_and_resistances(identified):
    fit = json.loads((identified / "identification.json").read_text())
    truth = load_bench(RIG)
    assert [r["order"] for r in fit["regulators"]] == truth.regulator_orders == [2, 3, 3]
    for found, true in zip(fit["regulators"], truth.regulators):
        np.testing.assert_allclose(found["coefficients"], true, rtol=0.05)
    lumped = lumped_elements(truth)
    np.testing.assert_allclose(fit["r_line_pa_s_m3"], lumped.r_total, rtol=0.02)
    assert fit["r_out_pa_s_m3"] == pytest.approx(lumped.r_out, rel=0.02)
    assert min(fit["validation_fit_pct"].values()) >= 95.0


def test_kalman_and_mpc_nodes_run_on_the_identified_bench(identified):
    path = identified / "bench_identified.yaml"
    bench = load_bench(path)
    fit = json.loads((identified / "identification.json").read_text())
    # the file reproduces the fitted resistances the simplified model uses
    np.testing.assert_allclose(lumped_elements(bench).r_total, fit["r_line_pa_s_m3"],
                               rtol=1e-9)
    with RosHarness() as h:
        kalman = h.add(KalmanNode, parameters={"bench_file": str(path)})
        mpc = h.add(MPCNode, parameters={"bench_file": str(path)})
        assert kalman.model.bench.regulator_orders == [2, 3, 3]
        assert mpc.model.bench.regulator_orders == [2, 3, 3]
        # 3 line flows + q_out + p_junction + the regulator states
        assert kalman.model.n_states == mpc.model.n_states == 3 + 2 + 8


def test_data_without_excitation_is_refused_in_one_line_with_status_2(tmp_path, capsys):
    out = tmp_path / "flat"
    code = identify.main(["--config-dir", str(CONFIG), "--results", str(out),
                          "--no-experiments", "--set", "excitation.step_levels_pa=[0.0,5.0]",
                          "--set", "excitation.operating_points_pa=[20.0]",
                          "--set", "excitation.prbs_amplitude_pa=10.0",
                          "--set", "excitation.prbs_duration_s=5.0",
                          "--set", "excitation.hold_s=10.0", "--set", "excitation.step_cycles=1"])
    assert code == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and err[0].startswith("identify: ")
    assert "line_1" in err[0]
    assert not (out / "bench_identified.yaml").exists()
    assert (out / "identification" / "bag").is_dir()      # the bag is kept to look at
