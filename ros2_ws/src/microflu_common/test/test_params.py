"""Parameter tables: checks, defaults and the documents they generate."""

import math

import pytest
import yaml

from microflu_common.params import FromBench, Param, ParamTable, PerLine, yaml_value


class _Bench:
    n_lines = 3
    pressure_max_pa = 150000.0


TABLE = ParamTable("demo", "A demo node.\nSecond line.", [
    Param("gain", "float", 2.0, "Pa/s", "Loop gain", range=(0.0, 10.0)),
    Param("horizon", "int", 10, "steps", "Horizon", range=(1, 200)),
    Param("mode", "str", "wall", "-", "Clock", choices=("wall", "sim")),
    Param("flag", "bool", False, "-", "A switch"),
    Param("limit_pa", "float", FromBench(lambda b: b.pressure_max_pa, "limits.pressure_max"),
          "Pa", "Upper bound"),
    Param("flow_max_ul_s", "floats", PerLine(math.inf), "uL/s", "Per line", per_line=True,
          allow_inf=True),
])


def test_defaults_resolve_per_line_and_bench():
    d = TABLE.defaults(_Bench())
    assert d["limit_pa"] == 150000.0
    assert d["flow_max_ul_s"] == [math.inf] * 3
    assert TABLE.defaults(n_lines=2)["flow_max_ul_s"] == [math.inf] * 2


def test_check_accepts_ints_for_floats_and_returns_floats():
    out = TABLE.check({"gain": 3, "flow_max_ul_s": [1, math.inf, 2]}, n_lines=3)
    assert out == {"gain": 3.0, "flow_max_ul_s": [1.0, math.inf, 2.0]}
    assert isinstance(out["gain"], float)


@pytest.mark.parametrize("name, value, match", [
    ("gain", "3", r"'gain' must be a number in Pa/s in \[0.0, 10.0\], got '3'"),
    ("gain", 11.0, r"'gain' must be a number .* got 11.0"),
    ("gain", math.nan, r"'gain' must be a number"),
    ("gain", True, r"'gain' must be a number"),
    ("horizon", 2.5, r"'horizon' must be an integer in steps"),
    ("mode", "lockstep", r"'mode' must be a string one of \['wall', 'sim'\]"),
    ("flag", 1, r"'flag' must be a true/false"),
    ("flow_max_ul_s", [1.0, 2.0], r"'flow_max_ul_s' has 2 values, expected 3 \(one per line"),
    ("flow_max_ul_s", "1,2,3", r"'flow_max_ul_s' must be a list of numbers"),
    ("flow_max_ul_s", [1.0, math.nan, 2.0], r"'flow_max_ul_s' entry must be"),
    ("presure_max", 1.0, r"unknown parameter 'presure_max' for demo"),
])
def test_check_names_the_key_and_the_expected_value(name, value, match):
    with pytest.raises(ValueError, match=match):
        TABLE.check({name: value}, n_lines=3)


def test_unknown_name_suggests_the_close_one():
    with pytest.raises(ValueError, match=r"did you mean \['limit_pa'\]"):
        TABLE.check({"limt_pa": 1.0})


def test_table_refuses_duplicates_and_missing_units():
    with pytest.raises(ValueError, match=r"lists \['a'\] twice"):
        ParamTable("x", "", [Param("a", "int", 1, "-", ""), Param("a", "int", 1, "-", "")])
    with pytest.raises(ValueError, match="needs a unit"):
        Param("a", "int", 1, "", "")
    with pytest.raises(ValueError, match="type must be one of"):
        Param("a", "double", 1, "-", "")


def test_yaml_round_trips_through_pyyaml():
    text = TABLE.yaml(bench=_Bench())
    loaded = yaml.safe_load(text)["/**"]["ros__parameters"]
    assert loaded == TABLE.defaults(_Bench())
    assert text.startswith("# A demo node.\n# Second line.\n/**:\n")


def test_yaml_writes_per_line_values_commented_out_without_a_bench():
    text = TABLE.yaml()
    assert "    # flow_max_ul_s: [.inf]" in text
    assert "flow_max_ul_s" not in yaml.safe_load(text)["/**"]["ros__parameters"]


@pytest.mark.parametrize("value", [1.0e-20, 2.0e-07, 2.5e9, 1.5e12, 0.1, 150000.0, -3.0e-5,
                                   math.inf, -math.inf, 0.0])
def test_yaml_floats_read_back_as_the_same_float(value):
    text = yaml_value(value)
    back = yaml.safe_load(f"v: {text}")["v"]
    assert isinstance(back, float) and back == value, text


def test_markdown_lists_every_parameter_with_unit_and_range():
    md = TABLE.markdown()
    for p in TABLE:
        assert f"| `{p.name}` |" in md
    assert "| bench `limits.pressure_max` | Pa |" in md
    assert "| `gain` | float | `2.0` | Pa/s | 0.0 … 10.0 | Loop gain |" in md
