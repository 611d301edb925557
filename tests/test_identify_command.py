"""The identify command's orchestration without running a graph: what it
checks before anything starts (each refusal with its reason), the processes
of the identification graph, the experiments' command lines and the side-by-
side Table 1."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import pytest
import yaml
from microflu_common.graph import GRAPH
from microflu_experiments import identify
from ros_harness import CONFIG


def _args(tmp_path, *extra):
    args = identify._parse_args(["--config-dir", str(CONFIG), "--results",
                                 str(tmp_path / "out"), *extra])
    return args


def test_prepare_builds_the_identification_graph(tmp_path):
    args = _args(tmp_path, "--plant-bench", str(CONFIG / "rigs" / "order_changed.yaml"),
                 "--set", "excitation.step_cycles=1", "--set", "plant.seed=4",
                 "--seed", "2")
    comp, specs, duration, nominal = identify._prepare(args, GRAPH)
    assert comp.start_order == ("recorder", "excitation", "plant")
    assert comp.stop_order == ("excitation", "plant", "recorder")
    plant = specs["plant"].parameters
    assert plant["bench_file"] == str((CONFIG / "rigs" / "order_changed.yaml").resolve())
    assert plant["min_listeners"] == 2 and plant["min_state_listeners"] == 1
    assert plant["seed"] == 4                      # --set wins over --seed
    assert plant["sim_duration_s"] == duration
    exc = specs["excitation"].parameters
    assert exc == {"bench_file": str(nominal), "lockstep": True, "use_sim_time": True,
                   "step_cycles": 1}
    assert specs["excitation"].params_file.resolve() == (CONFIG / "excitation.yaml").resolve()
    assert specs["recorder"].parameters["bag_path"] == str(
        (tmp_path / "out" / "identification" / "bag").resolve())
    # one cycle of the 6 levels, 4.4 s each, 2 x 20 s of PRBS, the 4.4 s end
    assert duration == pytest.approx(6 * 4.4 + 40.0 + 4.4 - 0.1)


def _bench_with_names(tmp_path, names):
    data = yaml.safe_load((CONFIG / "bench.yaml").read_text())
    for line, name in zip(data["lines"], names):
        line["name"] = name
    path = tmp_path / "renamed.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("extra, match", [
    (["--set", "excitation.hold_s=-1.0"], r"excitation: 'hold_s' must be a number in s"),
    (["--set", "excitation.step_levels_pa=[0.0,200000.0]"],
     r"excitation: step_levels_pa \[200000.0\] lie outside the pressure bounds"),
    (["--set", "excitation.sample_time_s=0.05"],
     r"excitation.sample_time_s \(0.05 s\) must be the plant's sensor period"),
    (["--set", "excitation"], r"override 'excitation' must look like node.parameter=value"),
    (["--domain-id", "300"], r"--domain-id must be 0..232, got 300"),
    (["--set", "excitation.operating_points_pa=[]"], r"an empty list cannot be passed"),
    (["--plant-bench", "/nonexistent/rig.yaml"], r"rig.yaml"),
])
def test_bad_arguments_are_refused_before_anything_starts(tmp_path, extra, match):
    with pytest.raises(identify.IdentifyError, match=match):
        identify._prepare(_args(tmp_path, *extra), GRAPH)
    assert not (tmp_path / "out").exists()


def test_a_rig_with_other_lines_is_refused(tmp_path):
    rig = _bench_with_names(tmp_path, ["a", "b", "c"])
    with pytest.raises(identify.IdentifyError, match=r"--plant-bench lines \['a', 'b', 'c'\] "
                                                     r"differ from the nominal bench's"):
        identify._prepare(_args(tmp_path, "--plant-bench", str(rig)), GRAPH)


def test_the_excitation_must_announce_the_duration_the_plant_was_set_to():
    line = "[INFO] [1.0] [excitation]: excitation ready: 972 commands over 97.100000 s on [...]"
    identify.check_announced_duration(line, 97.1 + 1e-12)
    with pytest.raises(identify.IdentifyError, match=r"announces 97.100000 s of schedule, the "
                                                     r"plant was set to stop at 30.2 s"):
        identify.check_announced_duration(line, 30.2)
    with pytest.raises(identify.IdentifyError, match="announces nothing"):
        identify.check_announced_duration("no ready line", 30.2)


def test_an_earlier_identification_is_not_overwritten(tmp_path):
    (tmp_path / "out" / "identification").mkdir(parents=True)
    with pytest.raises(identify.IdentifyError, match="holds an identification already"):
        identify._prepare(_args(tmp_path), GRAPH)


def test_main_says_what_is_wrong_in_one_line_with_status_1(tmp_path, capsys):
    code = identify.main(["--config-dir", str(CONFIG), "--results", str(tmp_path / "o"),
                          "--set", "excitation.mode=sideways"])
    assert code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("identify: excitation: 'mode' must be")


def test_the_experiments_run_the_model_on_the_identified_file(tmp_path, monkeypatch):
    calls = []

    def fake_main(argv, graph):
        calls.append(argv)
        return 0
    monkeypatch.setattr("microflu_experiments.run_experiments.main", fake_main)
    args = SimpleNamespace(results=tmp_path, seed=3, plant_bench=Path("/rig.yaml"),
                           config_dir=CONFIG, profiles="triangle", duration=5.0, domain_id=7,
                           overrides=["excitation.seed=2", "mpc.alpha=1e-6"],
                           fresh_processes=True)
    folders = identify.run_paper_experiments(args, Path("/id/bench_identified.yaml"))
    assert folders == {"nominal": tmp_path / "nominal", "identified": tmp_path / "identified"}
    nominal, identified = calls
    assert nominal[nominal.index("--controllers") + 1] == "mpc,pi"
    assert identified[identified.index("--controllers") + 1] == "mpc"
    for argv in calls:
        assert argv[argv.index("--plant-bench") + 1] == "/rig.yaml"
        assert argv[argv.index("--domain-id") + 1] == "7"
        assert "--fresh-processes" in argv
        assert "excitation.seed=2" not in argv and "mpc.alpha=1e-6" in argv
    sets = [identified[i + 1] for i, w in enumerate(identified) if w == "--set"]
    assert "mpc.bench_file=/id/bench_identified.yaml" in sets
    assert "kalman.bench_file=/id/bench_identified.yaml" in sets
    assert not any("bench_file" in w for w in nominal)


def test_a_failed_set_of_runs_stops_the_command(tmp_path, monkeypatch):
    monkeypatch.setattr("microflu_experiments.run_experiments.main", lambda argv, graph: 1)
    args = SimpleNamespace(results=tmp_path, seed=0, plant_bench=Path("/rig.yaml"),
                           config_dir=None, profiles="", duration=None, domain_id=None,
                           overrides=[])
    with pytest.raises(identify.IdentifyError, match="experiments on the nominal file failed"):
        identify.run_paper_experiments(args, Path("/id.yaml"))


def _results(folder: Path, runs):
    folder.mkdir(parents=True)
    folder.joinpath("results.json").write_text(json.dumps({"runs": [
        {"profile": p, "controller": c, "analysis": {"lines": {
            f"line_{i + 1}": {"rmse_ul_s": v} for i, v in enumerate(rmse)}}}
        for p, c, rmse in runs]}))
    return folder


def test_table_1_puts_the_three_side_by_side_and_counts_the_cells(tmp_path):
    folders = {
        "nominal": _results(tmp_path / "nominal", [
            ("steps", "mpc", [6.7, 1.4, 2.0]), ("steps", "pi", [0.33, 0.73, 0.46]),
            ("ramp", "mpc", [0.2, 0.4, 0.2]), ("ramp", "pi", [0.7, 1.9, 0.7])]),
        "identified": _results(tmp_path / "identified", [
            ("steps", "mpc", [0.25, 0.3, 0.5]), ("ramp", "mpc", [0.21, 0.45, 0.2])]),
    }
    rows = identify.rmse_table(folders)
    assert rows["steps"]["MPC identified file"] == [0.25, 0.3, 0.5]
    text = identify.table_text(rows, Path("rig.yaml"))
    assert text[1].split() == ["Reference", "controller", "RMSE", "line_1", "RMSE", "line_2",
                               "RMSE", "line_3"]
    body = [line.split() for line in text[3:9]]
    assert body[0] == ["steps", "MPC", "nominal", "file", "6.700", "1.400", "2.000"]
    assert body[1] == ["MPC", "identified", "file", "0.250", "0.300", "0.500"]
    assert body[2] == ["PI", "0.330", "0.730", "0.460"]
    assert text[-2] == "MPC nominal file below PI in 3 of 6 cells"
    assert text[-1] == "MPC identified file below PI in 5 of 6 cells"


def test_the_rig_identification_graph_and_its_command_line(capsys):
    from microflu_common.graph import main as graph_main
    hw = GRAPH.identification("hardware")
    assert hw.start_order == ("fluigent", "recorder", "excitation")
    assert hw.stop_order == ("excitation", "fluigent", "recorder")
    assert hw.node("excitation").ready_line == "excitation ready:"
    assert graph_main(["start", "identification"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [ln.split("\t")[:2] for ln in lines] == [["fluigent", "driver"],
                                                    ["recorder", "recorder"],
                                                    ["excitation", "excitation"]]
    assert graph_main(["stop", "identification"]) == 0
    assert capsys.readouterr().out.split() == ["excitation", "fluigent", "recorder"]
    with pytest.raises(ValueError, match="identification source 'rig', expected one of "
                                         r"\['hardware', 'sim'\]"):
        GRAPH.identification("rig")
    # the controllers' compositions do not change
    assert GRAPH.sim("mpc").start_order == ("recorder", "kalman", "mpc", "reference", "plant")
