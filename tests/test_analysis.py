"""Analysis of recorded experiments: the RMSE from the bag equals the one
computed in the test from the plant's own states; the figure is produced;
constraint violations follow the recorded parameter events; the MPC's solve
times come from /diagnostics; the ``analyze`` command."""

import json
import struct
import subprocess
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from rclpy.parameter import Parameter

from microflu_plant.plant_node import PlantNode
from microflu_experiments.analysis import analyze_bag, step_response
from microflu_experiments.figures import DEFAULT_SIZE_PX, plot_analysis
from microflu_experiments.recorder_node import RecorderNode
from experiment_loop import StepCommander, capture_plant, run_mpc_loop
from ros_harness import CONFIG, RosHarness, executable

BENCH = str(CONFIG / "bench.yaml")
PROFILE = [(0.0, [10000.0, 8000.0, 6000.0]), (8.0, [20000.0, 5000.0, 9000.0])]
SIM_S = 16.0


def run_step_experiment(bag: Path, profile, sim_s: float, before_start=None):
    """plant (sim lockstep) + step commander + recorder; returns what the test
    saw directly: the plant's samples and the commander's outputs."""
    with RosHarness() as h:
        rec = h.add(RecorderNode, parameters={"bag_path": str(bag), "use_sim_time": True})
        h.spin_for(0.5)
        extra = before_start(h) if before_start else None
        cmd = StepCommander(BENCH, profile, context=h.context)
        h.executor.add_node(cmd)
        h.nodes.append(cmd)
        # discovery under load can take seconds: the recorder must hear the
        # commander's first setpoint, and the plant waits for both listeners
        h.spin_until(lambda: cmd.sp_pub.get_subscription_count() >= 1, timeout_s=30,
                     what="the recorder subscribed to the commander's setpoints")
        plant = h.add(PlantNode, parameters={"bench_file": BENCH, "clock_mode": "sim",
                                             "lockstep": True, "start_wait_s": 0.5,
                                             "min_listeners": 2, "min_state_listeners": 1,
                                             "sim_duration_s": sim_s})
        seen = capture_plant(plant)
        if extra is not None:
            extra["during"](h, plant)
        h.spin_until(lambda: plant.sim_time_ns >= sim_s * 1e9 - 1, timeout_s=120,
                     what=f"{sim_s} s simulated")
        h.spin_for(0.5)
        rec.close()
    return seen, cmd


@pytest.fixture(scope="module")
def step_run(tmp_path_factory):
    bag = tmp_path_factory.mktemp("step") / "step_run"
    seen, cmd = run_step_experiment(bag, PROFILE, SIM_S)
    return bag, seen, cmd


def expected_rmse(samples, cmd) -> np.ndarray:
    """RMSE per line of the plant's samples against the commander's setpoint
    at each sample time (the setpoint it published for that time)."""
    t = np.array([s[0] for s in samples])
    y = np.vstack([s[1] for s in samples])
    r = np.vstack([cmd.gain @ cmd.command_at(ti) for ti in t])
    return np.sqrt(np.mean((y - r) ** 2, axis=0))


@pytest.mark.parametrize("source,key", [("plant_state", "truth"), ("flow_rates", "measured")])
def test_rmse_from_the_bag_equals_the_plants_own(step_run, source, key):
    bag, seen, cmd = step_run
    a = analyze_bag(bag, source=source)
    assert a.complete and a.source == source and source in a.source_description
    expected = expected_rmse(seen[key], cmd)
    got = np.array([a.rmse_m3_s[n] for n in cmd.line_names])
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    assert all(m.samples == len(seen[key]) for m in a.lines.values())
    print(f"{source}: RMSE uL/s {np.round(got * 1e9, 4).tolist()}, expected "
          f"{np.round(expected * 1e9, 4).tolist()}")


def test_step_metrics_from_the_true_flows(step_run):
    bag, seen, cmd = step_run
    a = analyze_bag(bag, source="plant_state")
    t = np.array([s[0] for s in seen["truth"]])
    y = np.vstack([s[1] for s in seen["truth"]])
    for i, name in enumerate(cmd.line_names):
        steps = a.lines[name].steps
        assert [s.t_change_s for s in steps] == [0.0, 8.0]
        r1, r2 = cmd.gain @ PROFILE[0][1], cmd.gain @ PROFILE[1][1]
        assert steps[1].from_m3_s == pytest.approx(r1[i]) and \
            steps[1].to_m3_s == pytest.approx(r2[i])
        settle, over, _ = step_response(t, y[:, i], 8.0, SIM_S + 1e-9, r1[i], r2[i])
        assert steps[1].settling_time_s == pytest.approx(settle)
        assert steps[1].overshoot_pct == pytest.approx(over)
        assert 0 < steps[1].settling_time_s < 3.0      # the open-loop plant settles
        v = a.lines[name].violations
        assert v is not None and v.total == 0          # within the bench limits


def png_size(path: Path) -> tuple[int, int]:
    with open(path, "rb") as f:
        head = f.read(24)
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


def test_figure_is_written_in_the_papers_layout(step_run, tmp_path):
    bag, _, _ = step_run
    png = plot_analysis(analyze_bag(bag, source="plant_state"), tmp_path / "fig.png")
    assert png_size(png) == DEFAULT_SIZE_PX
    img = mpimg.imread(png)[..., :3]
    assert img.shape[:2] == (DEFAULT_SIZE_PX[1], DEFAULT_SIZE_PX[0])
    ink = np.any(img < 0.9, axis=2)
    assert ink.mean() > 0.02                            # not blank
    # both panels carry curves: coloured pixels in the left and the right half
    coloured = (img.max(axis=2) - img.min(axis=2)) > 0.3
    w = img.shape[1]
    assert coloured[:, : w // 2].sum() > 500 and coloured[:, w // 2:].sum() > 500


def test_violations_follow_the_recorded_parameter_events(tmp_path):
    """A controller-like node lowers pressure_max_pa at ~2 s; the commander
    jumps faster than the rate limit and above the new maximum at 5 s."""
    profile = [(0.0, [20000.0, 8000.0, 6000.0]), (5.0, [30000.0, 40000.0, 6000.0])]
    holder = {}

    def before_start(h):
        ctrl = h.node("fake_controller")
        h.spin_until(lambda: ctrl.count_subscribers("/parameter_events") >= 1,
                     what="recorder on /parameter_events")
        h.spin_for(0.5)
        ctrl.declare_parameter("pressure_min_pa", 0.0)
        ctrl.declare_parameter("pressure_max_pa", 150000.0)
        ctrl.declare_parameter("pressure_rate_max_pa_s", 100000.0)
        holder["ctrl"] = ctrl

        def during(h, plant):
            h.spin_until(lambda: plant.sim_time_ns >= 2e9, timeout_s=60, what="t = 2 s")
            ctrl.set_parameters([Parameter("pressure_max_pa", value=25000.0)])
        return {"during": during}

    bag = tmp_path / "violations"
    _, cmd = run_step_experiment(bag, profile, 10.0, before_start)
    a = analyze_bag(bag, source="flow_rates")
    assert "parameter events of /fake_controller" in a.limits.source
    sent_u = np.vstack([u for _, u, _ in cmd.sent])
    sent_t = np.array([t for t, _, _ in cmd.sent])
    for i, name in enumerate(cmd.line_names):
        v = a.lines[name].violations
        above = int(np.sum((sent_u[:, i] > 25000.0) & (sent_t >= 2.5)))
        jumps = np.abs(np.diff(sent_u[:, i])) / np.diff(sent_t) > 100000.0 * (1 + 1e-6)
        assert (v.above_max, v.too_fast, v.below_min) == (above, int(jumps.sum()), 0), name
    assert a.lines["line_1"].violations.above_max == 51       # 30 kPa from 5 s to 10 s
    assert a.lines["line_2"].violations.too_fast == 1         # 8 -> 40 kPa in 0.1 s
    assert a.lines["line_3"].violations.total == 0
    assert "above max" in a.report()


def test_mpc_loop_solve_times_and_limits(tmp_path):
    bag = tmp_path / "mpc"
    with RosHarness() as h:
        run_mpc_loop(h, BENCH, str(bag), 12.0,
                     setpoints=((0.0, [1.0, 2.0, 3.0]), (6.0, [2.0, 2.0, 2.0])))
    a = analyze_bag(bag, source="plant_state")
    st = [s for s in a.solve_times if s.status == "mpc: flow controller"]
    # every solve of the 12 s at 10 Hz, not the ~12 one-second diagnostics snapshots
    assert st and st[0].n > 60 and 0 < st[0].mean_ms <= st[0].p99_ms <= st[0].max_ms < 1000
    assert "parameter events of /mpc" in a.limits.source
    assert all(m.violations.total == 0 for m in a.lines.values())
    assert [s.t_change_s for s in a.lines["line_1"].steps] == pytest.approx([0.0, 6.0],
                                                                           abs=0.25)
    print(a.report())


def test_analyze_command(step_run, tmp_path):
    bag, _, cmd = step_run
    exe = str(executable("microflu_experiments", "analyze"))
    out = subprocess.run([exe, str(bag), "--source", "plant_state", "--png",
                          str(tmp_path / "a.png"), "--json", str(tmp_path / "a.json"),
                          "--progress-period", "1e-6"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "[analyze]" in out.stderr and "s left" in out.stderr     # progress lines
    assert "true flows" in out.stdout and "RMSE uL/s" in out.stdout
    lib = analyze_bag(bag, source="plant_state")
    doc = json.loads((tmp_path / "a.json").read_text())
    for name in cmd.line_names:
        assert doc["lines"][name]["rmse_m3_s"] == pytest.approx(lib.rmse_m3_s[name],
                                                                rel=1e-12)
        assert f"{lib.rmse_ul_s[name]:.3f}" in out.stdout
    assert png_size(tmp_path / "a.png") == DEFAULT_SIZE_PX
    info = subprocess.run([exe, str(bag), "--info"], capture_output=True, text=True,
                          timeout=60)
    assert info.returncode == 0 and "/flow_setpoints" in info.stdout
    bad = subprocess.run([exe, str(tmp_path / "missing")], capture_output=True, text=True,
                         timeout=60)
    assert bad.returncode == 2 and "does not exist" in bad.stderr
    no_truth = subprocess.run([exe, str(bag), "--source", "plant_state", "--start", "5",
                               "--end", "1", "--no-png"], capture_output=True, text=True,
                              timeout=60)
    assert no_truth.returncode == 2 and "empty analysis window" in no_truth.stderr


def test_analyze_csv_of_a_recorded_run_matches_its_report(step_run, tmp_path):
    """The CSV of a bag recorded by the node graph (no estimator: its column is
    empty) reloads with the csv module (no pandas here) and gives the JSON
    report's RMSE to 1e-9 uL/s; bag2csv writes the same files."""
    import csv
    bag, _, cmd = step_run
    out = subprocess.run([str(executable("microflu_experiments", "analyze")), str(bag),
                          "--csv", str(tmp_path / "run"), "--json", str(tmp_path / "a.json"),
                          "--no-png"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    doc = json.loads((tmp_path / "a.json").read_text())
    with open(tmp_path / "run_timeseries.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["time_s", "stamp_s", "line", "setpoint_ul_s", "flow_ul_s",
                             "estimate_ul_s", "true_flow_ul_s", "command_kpa",
                             "regulator_pressure_kpa"]
    assert {r["estimate_ul_s"] for r in rows} == {""}
    for name in cmd.line_names:
        e = np.array([float(r["flow_ul_s"]) - float(r["setpoint_ul_s"]) for r in rows
                      if r["line"] == name and r["setpoint_ul_s"]])
        assert abs(np.sqrt(np.mean(e**2)) - doc["lines"][name]["rmse_ul_s"]) < 1e-9
        assert max(float(r["command_kpa"]) for r in rows if r["line"] == name) < 30.0  # kPa
    again = subprocess.run([str(executable("microflu_experiments", "bag2csv")), str(bag),
                            "--out-dir", str(tmp_path / "b")], capture_output=True,
                           text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    assert (tmp_path / "b" / f"{bag.name}_timeseries.csv").read_text() == \
        (tmp_path / "run_timeseries.csv").read_text()


def test_missing_topics_are_clear_errors(tmp_path):
    from microflu_experiments.bag import BagError, BagWriter
    with BagWriter(tmp_path / "empty"):
        pass
    with pytest.raises(BagError, match="no flow_setpoints messages"):
        analyze_bag(tmp_path / "empty")
    with pytest.raises(ValueError, match="source must be one of"):
        analyze_bag(tmp_path / "empty", source="wishful")
