"""Bench file validation: every bad input names its key; nothing is built."""

import copy
import dataclasses
from pathlib import Path

import pytest
import yaml
from microflu_plant.bench import BenchError, BenchWarning, bench_from_dict, load_bench

BENCH_FILE = Path(__file__).resolve().parents[4] / "config" / "bench.yaml"
GOOD = yaml.safe_load(BENCH_FILE.read_text())


def _with(edit):
    data = copy.deepcopy(GOOD)
    edit(data)
    return data


def test_reference_bench_loads():
    bench = load_bench(BENCH_FILE)
    assert bench.n_lines == 3
    assert bench.line_names == ["line_1", "line_2", "line_3"]
    assert bench.regulator_orders == [3, 2, 3]
    assert bench.ignored_sections == ()


def test_tuning_sections_of_an_older_bench_file_are_not_read_and_say_where_they_went():
    def edit(d):
        d["controller"] = {"sample_time": 0.1, "horizon": 10}
        d["pi_baseline"] = [{"kp": 1.0, "ki": 2.0}]
    with pytest.warns(BenchWarning) as caught:
        bench = bench_from_dict(_with(edit))
    messages = [str(w.message) for w in caught]
    assert len(messages) == 2
    assert "section 'controller' is tuning" in messages[0] and "config/mpc.yaml" in messages[0]
    assert "section 'pi_baseline'" in messages[1] and "kp_pa_s_m3" in messages[1]
    assert bench.ignored_sections == ("controller", "pi_baseline")
    # the physics are those of the same file without the sections
    assert dataclasses.replace(bench, ignored_sections=()) == \
        bench_from_dict(_with(lambda d: None))


@pytest.mark.parametrize("n_lines", [1, 2, 5])
def test_any_number_of_lines(n_lines):
    def edit(d):
        d["lines"] = [dict(d["lines"][0]) for _ in range(n_lines)]
        d["chip"]["inlets"] = [dict(d["chip"]["inlets"][0]) for _ in range(n_lines)]
        d["regulators"] = [[0.25, 0.015]] * n_lines
    bench = bench_from_dict(_with(edit))
    assert bench.n_lines == n_lines
    assert bench.regulator_orders == [2] * n_lines


@pytest.mark.parametrize("edit, match", [
    (lambda d: d["lines"][1].pop("radius"), r"missing key 'lines\[1\]\.radius'"),
    (lambda d: d["lines"][0].update(length=-0.4), r"'lines\[0\]\.length' must be > 0"),
    (lambda d: d["chip"]["inlets"][2].update(height=3.0e-4),
     r"chip\.inlets\[2\]': height .* > width"),
    (lambda d: d["regulators"].__setitem__(1, []), r"'regulators\[1\]' has no coefficients"),
    (lambda d: d["fluid"].update(bulk_modulus="2.5e9"),
     r"'fluid\.bulk_modulus' must be a number, got '2\.5e9'.*signed exponent"),
    (lambda d: d["air"].update(gamma=1.0), r"'air\.gamma' must be > 1"),
    (lambda d: d["chip"]["inlets"].pop(), r"'chip\.inlets' has 2 entries but 'lines' has 3"),
    (lambda d: d["regulators"].append([1.0]), r"'regulators' has 4 entries"),
    (lambda d: d["regulators"][0].__setitem__(2, 0.0), r"highest-order coefficient must be > 0"),
    (lambda d: d["regulators"][0].__setitem__(0, "fast"), r"'regulators\[0\]\[0\]' must be"),
    (lambda d: d["limits"].update(pressure_min=2.0e5), r"must be below 'limits\.pressure_max'"),
    (lambda d: d.pop("flow_meter"), r"missing section 'flow_meter'"),
    (lambda d: d["lines"][0].update(name="line_2"), r"names must be unique"),
])
def test_bad_bench_names_the_key(edit, match):
    with pytest.raises(BenchError, match=match):
        bench_from_dict(_with(edit), "bench.yaml")


def test_unreadable_and_non_yaml_files(tmp_path):
    with pytest.raises(BenchError, match="cannot read bench file"):
        load_bench(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("lines: [unclosed\n")
    with pytest.raises(BenchError, match="not valid YAML"):
        load_bench(bad)
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    with pytest.raises(BenchError, match="must be a YAML mapping"):
        load_bench(empty)
