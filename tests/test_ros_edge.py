"""ros_edge.declare_table / table_values on a real rclpy node (no other process)."""

import math

import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter

from microflu_common import ros_edge as rc
from microflu_common.params import Param, ParamTable, PerLine

TABLE = ParamTable("demo", "A demo node.", [
    Param("topics", "strs", [], "-", "Topics to record"),
    Param("gain", "float", 1.0, "Pa/s", "Gain", range=(0.0, 10.0)),
    Param("flows_ul_s", "floats", PerLine(math.inf), "uL/s", "Per line", per_line=True,
          allow_inf=True),
    Param("diag", "floats", [], "Pa^2", "Explicit diagonal (empty = default form)"),
    Param("bench_file", "str", "", "-", "Bench", read_only=True),
])


@pytest.fixture
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def _node(context, **overrides):
    params = [Parameter(k, value=v) for k, v in overrides.items()]
    return Node("demo", context=context, parameter_overrides=params)


def test_declares_every_entry_with_its_descriptor(context):
    node = _node(context)
    values = rc.declare_table(node, TABLE, n_lines=2)
    assert values == {"topics": [], "gain": 1.0, "flows_ul_s": [math.inf, math.inf],
                      "diag": [], "bench_file": ""}
    d = node.describe_parameter("gain")
    assert d.description == "Gain [Pa/s]" and d.floating_point_range[0].to_value == 10.0
    assert node.describe_parameter("bench_file").read_only
    # every parameter is statically typed, empty lists included
    types = {name: node.describe_parameter(name).type for name in TABLE.names}
    assert types == {"topics": Parameter.Type.STRING_ARRAY.value,
                     "gain": Parameter.Type.DOUBLE.value,
                     "flows_ul_s": Parameter.Type.DOUBLE_ARRAY.value,
                     "diag": Parameter.Type.DOUBLE_ARRAY.value,
                     "bench_file": Parameter.Type.STRING.value}
    assert not any(node.describe_parameter(name).dynamic_typing for name in TABLE.names)
    assert node.get_parameter("diag").type_ == Parameter.Type.DOUBLE_ARRAY
    node.destroy_node()


def test_integers_for_doubles_are_converted_then_range_checked(context):
    node = _node(context)
    rc.declare_table(node, TABLE, n_lines=2)
    node.add_on_set_parameters_callback(rc.parameter_validator(node, TABLE, 2))
    assert node.set_parameters([Parameter("gain", value=5)])[0].successful
    assert node.get_parameter("gain").type_ == Parameter.Type.DOUBLE
    assert node.get_parameter("gain").value == 5.0
    refused = node.set_parameters([Parameter("gain", value=99999999)])[0]
    assert not refused.successful and "out of range" in refused.reason
    assert node.get_parameter("gain").value == 5.0
    wrong = node.set_parameters([Parameter("gain", value="fast")])[0]
    assert not wrong.successful and "type" in wrong.reason
    assert node.set_parameters([Parameter("flows_ul_s", value=[1, 2])])[0].successful
    assert list(node.get_parameter("flows_ul_s").value) == [1.0, 2.0]
    node.destroy_node()


def test_numbers_that_ros2_param_load_turned_into_strings_are_read(context):
    """``ros2 param load`` re-parses ``str(value)``: 2.0e-07 arrives as '2e-07'."""
    node = _node(context)
    rc.declare_table(node, TABLE, n_lines=2)
    res = node.set_parameters_atomically([Parameter("gain", value="2e-07"),
                                          Parameter("flows_ul_s", value="[inf, 1e-20]"),
                                          Parameter("diag", value="[]")])
    assert res.successful, res.reason
    assert node.get_parameter("gain").value == 2.0e-7
    assert list(node.get_parameter("flows_ul_s").value) == [math.inf, 1.0e-20]
    assert node.get_parameter("diag").type_ == Parameter.Type.DOUBLE_ARRAY
    node.destroy_node()


def test_a_read_only_empty_list_stays_read_only(context):
    table = ParamTable("demo", "A demo node.", [
        Param("serials", "ints", [], "-", "Serial numbers", read_only=True)])
    node = _node(context)
    assert rc.declare_table(node, table) == {"serials": []}
    assert node.describe_parameter("serials").read_only
    assert node.get_parameter("serials").type_ == Parameter.Type.INTEGER_ARRAY
    assert not node.set_parameters([Parameter("serials", value=[1])])[0].successful
    node.destroy_node()


def test_an_unset_override_of_a_list_is_its_empty_list(context):
    """The ROS params parser reads ``diag: []`` as an unset value."""
    node = Node("demo", context=context,
                parameter_overrides=[Parameter("diag", Parameter.Type.NOT_SET, None),
                                     Parameter("gain", value=7)])
    values = rc.declare_table(node, TABLE, n_lines=2)
    assert values["diag"] == [] and values["gain"] == 7.0
    assert node.get_parameter("diag").type_ == Parameter.Type.DOUBLE_ARRAY
    node.destroy_node()


def test_overrides_of_empty_lists_and_integers_for_floats(context):
    node = _node(context, topics=["flow_rates"], gain=3, diag=[1.0e-20, 2.0e-20])
    values = rc.declare_table(node, TABLE, n_lines=2)
    assert values["topics"] == ["flow_rates"] and values["gain"] == 3.0
    assert isinstance(values["gain"], float) and values["diag"] == [1.0e-20, 2.0e-20]
    node.destroy_node()


def test_bad_start_values_name_the_key(context):
    node = _node(context, flows_ul_s=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match=r"'flows_ul_s' has 3 values, expected 2"):
        rc.declare_table(node, TABLE, n_lines=2)
    node.destroy_node()
    node = _node(context, gain=11.0)
    with pytest.raises(ValueError, match="gain"):
        rc.declare_table(node, TABLE, n_lines=2)
    node.destroy_node()


def test_an_empty_list_can_be_set_and_emptied_again(context):
    node = _node(context)
    rc.declare_table(node, TABLE, n_lines=2)
    assert node.set_parameters([Parameter("diag", value=[1.0, 2.0])])[0].successful
    assert node.set_parameters([Parameter("diag", Parameter.Type.BOOL_ARRAY, [])])[0].successful
    assert rc.table_values(node, TABLE, n_lines=2)["diag"] == []
    with pytest.raises(ValueError, match=r"'diag' entry must be a number in Pa\^2"):
        rc.table_values(node, TABLE, [Parameter("diag", value=["a"])], n_lines=2)
    node.destroy_node()


def test_table_values_checks_a_proposed_change(context):
    node = _node(context)
    rc.declare_table(node, TABLE, n_lines=2)
    ok = rc.table_values(node, TABLE, [Parameter("gain", value=4)], n_lines=2)
    assert ok["gain"] == 4.0 and node.get_parameter("gain").value == 1.0
    with pytest.raises(ValueError, match=r"'gain' must be a number in Pa/s"):
        rc.table_values(node, TABLE, [Parameter("gain", value="fast")], n_lines=2)
    node.destroy_node()


def test_an_unknown_override_is_refused_naming_the_closest_parameter(context):
    node = _node(context, gian=3.0)
    with pytest.raises(ValueError, match=r"/demo has no parameter 'gian' \(did you mean 'gain'\?\)"):
        rc.declare_table(node, TABLE, n_lines=2)
    node.destroy_node()


def test_ros_own_and_qos_overrides_are_not_unknown(context):
    node = _node(context, use_sim_time=True, **{"qos_overrides./flow_rates.subscription.depth": 5})
    assert rc.declare_table(node, TABLE, n_lines=2)["gain"] == 1.0
    node.destroy_node()


@pytest.mark.parametrize("args, message", [
    (["-p", "presure_max_pa:=1.0"], r"has no parameter 'presure_max_pa' \(did you mean "
                                    r"'pressure_max_pa'"),
    (["-p", "alpha:=-1.0"], r"parameter 'alpha'.* out of range"),
    (["-p", "horizon:=ten"], r"'horizon' must be an integer in steps in \[1, 200\], got 'ten'"),
    (["--params-file", "/nonexistent/mpc.yaml"], r"Couldn't parse params file"),
])
def test_a_node_with_bad_start_values_exits_2_with_one_line(args, message):
    import re
    import subprocess
    from ros_harness import CONFIG, executable
    proc = subprocess.run([str(executable("microflu_mpc", "mpc_node")), "--ros-args",
                           "-p", f"bench_file:={CONFIG / 'bench.yaml'}", *args],
                          capture_output=True, text=True, timeout=60)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("[microflu] cannot start")]
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert len(lines) == 1 and re.search(message, lines[0]), proc.stdout
    assert "Traceback" not in proc.stdout + proc.stderr
