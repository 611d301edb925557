"""
The graph description: entries, compositions, start/stop order, listener
counts, extra entries and the command line the shell scripts read.
"""

import re
from pathlib import Path

import pytest

from microflu_common import topics
from microflu_common.graph import GRAPH, NodeEntry, main

ROOT = Path(__file__).resolve().parents[4]
SRC = ROOT / "ros2_ws" / "src"


def _toy(**changes) -> NodeEntry:
    fields = dict(name="toy", role="controller", package=None, executable=None,
                  params_file=None, table=None, subscribes=(topics.FLOW_RATES,),
                  publishes=(topics.PRESSURE_COMMANDS, topics.FLOW_SETPOINTS),
                  module="toy_controller_node")
    fields.update(changes)
    return NodeEntry(**fields)


def test_sim_compositions_are_todays_runner_order():
    mpc, pi = GRAPH.sim("mpc"), GRAPH.sim("pi")
    assert mpc.start_order == ("recorder", "kalman", "mpc", "reference", "plant")
    assert mpc.stop_order == ("reference", "mpc", "kalman", "plant", "recorder")
    assert pi.start_order == ("recorder", "pi", "reference", "plant")
    assert pi.stop_order == ("reference", "pi", "plant", "recorder")
    # flow_rates: recorder + estimator + MPC, or recorder + PI; plant_state: recorder
    assert (mpc.listeners(topics.FLOW_RATES), pi.listeners(topics.FLOW_RATES)) == (3, 2)
    assert mpc.listeners(topics.PLANT_STATE) == pi.listeners(topics.PLANT_STATE) == 1
    assert mpc.listeners(topics.FLOW_RATES, exclude_roles=("recorder",)) == 2


def test_hardware_composition_is_the_scripts_order():
    hw = GRAPH.hardware("mpc")
    assert hw.start_order == ("fluigent", "kalman", "mpc", "recorder")
    assert hw.stop_order == ("fluigent", "mpc", "kalman", "recorder")
    assert hw.node("fluigent").ready_line
    assert GRAPH.hardware("pi", recorder=False).start_order == ("fluigent", "pi")
    with pytest.raises(KeyError, match="not in the hardware graph"):
        hw.node("plant")


def test_the_filter_comes_from_the_controllers_inputs():
    assert GRAPH.needs_filter("mpc") and not GRAPH.needs_filter("pi")
    assert [e.name for e in GRAPH.estimators_for("mpc")] == ["kalman"]
    assert GRAPH.controllers() == ("mpc", "adaptive", "pi")
    assert [e.name for e in GRAPH.estimators_for("adaptive")] == ["kalman"]
    # what the MPC subscribes, the filter publishes; each loop topic has a publisher
    sim = GRAPH.sim("mpc")
    assert set(sim.published(["estimator"])) >= {topics.STATE_ESTIMATE, topics.FLOW_ESTIMATE}
    for entry in sim.nodes:
        for t in entry.subscribes:
            if t not in (topics.PARAMETER_EVENTS, topics.DIAGNOSTICS):
                assert any(t in n.publishes for n in sim.nodes), (entry.name, t)


def test_a_controller_is_one_extra_entry():
    g = GRAPH.with_nodes(_toy())
    assert g.controllers() == ("mpc", "adaptive", "pi", "toy")
    toy = g.sim("toy")
    assert toy.start_order == ("recorder", "toy", "reference", "plant")
    assert toy.listeners(topics.FLOW_RATES) == 2
    assert "toy" not in GRAPH.names                      # the product graph is unchanged
    on_estimate = g.with_nodes(_toy(name="toy2", subscribes=(topics.STATE_ESTIMATE,)))
    assert on_estimate.sim("toy2").start_order[:3] == ("recorder", "kalman", "toy2")


@pytest.mark.parametrize("changes, message", [
    ({"role": "boss"}, "role 'boss', expected one of"),
    ({"name": "2fast"}, "expected a ROS node name"),
    ({"executable": "toy_node"}, "exactly one of executable"),
    ({"module": None, "executable": "toy_node"}, "needs its package"),
    ({"table": "no_colon"}, "expected 'package.module:ATTRIBUTE'"),
    ({"subscribes": ("flowrates",)}, r"unknown topics \['flowrates'\]"),
])
def test_bad_entries_are_refused_with_the_field(changes, message):
    with pytest.raises(ValueError, match=message):
        _toy(**changes)


def test_bad_queries_name_what_exists():
    with pytest.raises(ValueError, match="appear more than once"):
        GRAPH.with_nodes(_toy(name="mpc"))
    with pytest.raises(KeyError, match=r"unknown controller 'lqr', expected one of"):
        GRAPH.sim("lqr")
    with pytest.raises(KeyError, match="unknown node 'lqr'"):
        GRAPH.node("lqr")
    two = GRAPH.with_nodes(NodeEntry("kalman2", "estimator", "p", "e", None, None,
                                     publishes=(topics.STATE_ESTIMATE,)))
    with pytest.raises(ValueError, match="published by several estimators"):
        two.sim("mpc")
    with pytest.raises(LookupError, match="has no parameter table"):
        _toy().load_table()
    with pytest.raises(LookupError, match="not importable"):
        _toy(table="microflu_common.nothing_here:TABLE").load_table()


def test_entries_match_the_packages_entry_points_and_config():
    for e in GRAPH.entries:
        setup = (SRC / e.package / "setup.py").read_text()
        assert re.search(rf'"{e.executable} = ', setup), (e.name, "entry point")
        if e.params_file is not None:
            assert (ROOT / "config" / e.params_file).is_file(), e.params_file
            assert e.params_file == f"{e.name}.yaml"
        module = e.table.split(":")[0]
        assert module.split(".")[0] == e.package, e.table


def test_command_line_for_the_scripts(capsys):
    assert main(["start", "hardware", "--controller", "mpc"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [ln.split("\t")[0] for ln in lines] == ["fluigent", "kalman", "mpc", "recorder"]
    assert lines[0].split("\t")[1:] == ["driver", "Fluigent bench:"]
    assert main(["stop", "hardware", "--no-recorder"]) == 0
    assert capsys.readouterr().out.split() == ["fluigent", "mpc", "kalman"]
    assert main(["node", "pi"]) == 0
    assert capsys.readouterr().out.split() == ["microflu_mpc", "pi_node"]
    assert main(["list"]) == 0
    assert len(capsys.readouterr().out.splitlines()) == len(GRAPH.entries)
    assert main(["start", "sim", "--controller", "lqr"]) == 2
    assert "unknown controller 'lqr'" in capsys.readouterr().err
