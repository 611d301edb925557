"""``ros2 param dump`` -> ``--params-file`` -> dump again, on every node of the graph.

The dump is made the way ros2cli's ``ros2 param dump`` (Jazzy,
``ros2param/verb/dump.py``) makes it: ``list_parameters`` and
``get_parameters`` through the node's parameter services, each value through
``rclpy.parameter.parameter_value_to_python``, dotted names nested, then
``yaml.dump(..., default_flow_style=False)``.  The node is started again on
that file (parsed by rcl, as ``--params-file`` is) and dumped again: both
files must be identical, and every parameter keeps its declared type.  Also
checks what ``ros2 param set`` sends for an integer on a double parameter.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from fluigent_testing import fake_sdk, rig  # the fake SDK (conftest.py puts it on sys.path)
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType
from rclpy.parameter import PARAMETER_SEPARATOR_STRING, get_parameter_value, \
    parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from ros_harness import CONFIG, RosHarness

from microflu_common.graph import GRAPH
from microflu_estimator.kalman_node import KalmanNode
from microflu_experiments.bag import BagWriter, TopicInfo
from microflu_experiments.excitation_node import ExcitationNode
from microflu_experiments.live_node import LiveNode
from microflu_experiments.msgdefs import full_definition
from microflu_experiments.recorder_node import RecorderNode
from microflu_experiments.replay import ReplayNode
from microflu_fluigent_driver.fluigent_node import FluigentNode
from microflu_mpc.adaptive_node import AdaptiveNode
from microflu_mpc.mpc_node import MPCNode
from microflu_mpc.pi_node import PINode
from microflu_mpc.reference_node import ReferenceNode
from microflu_plant.plant_node import PlantNode

CLASSES = {"plant": PlantNode, "fluigent": FluigentNode, "kalman": KalmanNode,
           "mpc": MPCNode, "pi": PINode, "reference": ReferenceNode,
           "recorder": RecorderNode, "excitation": ExcitationNode, "replay": ReplayNode,
           "adaptive": AdaptiveNode, "live": LiveNode}
JS = "sensor_msgs/msg/JointState"


def test_every_graph_node_is_covered():
    assert sorted(CLASSES) == sorted(e.name for e in GRAPH.entries if e.table)


def _insert(d: dict, key: str, value) -> None:
    head, sep, rest = key.partition(PARAMETER_SEPARATOR_STRING)
    if sep:
        _insert(d.setdefault(head, {}), rest, value)
    else:
        d[key] = value


def _call(h: RosHarness, future):
    h.spin_until(future.done, 20.0, "a parameter service answer")
    return future.result()


def ros2_param_dump(h: RosHarness, fqn: str) -> str:
    """What ``ros2 param dump <fqn>`` prints."""
    client = AsyncParameterClient(h.node("dump_client"), fqn)
    assert client.wait_for_services(timeout_sec=20.0), f"no parameter services on {fqn}"
    names = sorted(_call(h, client.list_parameters()).result.names)
    values = _call(h, client.get_parameters(names)).values
    params: dict = {}
    for name, value in zip(names, values):
        _insert(params, name, parameter_value_to_python(value))
    return yaml.dump({fqn: {"ros__parameters": params}}, default_flow_style=False)


def _types(node) -> dict:
    return {n: node.describe_parameter(n).type for n in sorted(node._parameters)}


def _start(h: RosHarness, name: str, params_file, extra: dict):
    kwargs = {"sdk": fake_sdk} if name == "fluigent" else {}
    return h.add(CLASSES[name], parameters=extra, cli_args=["--ros-args", "--params-file",
                                                            str(params_file)], **kwargs)


@pytest.fixture
def small_bag(tmp_path):
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    T, H = store.types["builtin_interfaces/msg/Time"], store.types["std_msgs/msg/Header"]
    path = tmp_path / "small"
    with BagWriter(path) as w:
        w.add_topic(TopicInfo("/flow_rates", JS, full_definition(JS)))
        for k in range(5):
            t = 10**9 + k * 10**8
            m = store.types[JS](header=H(stamp=T(sec=t // 10**9, nanosec=t % 10**9),
                                         frame_id=""), name=["line_1"], position=np.array([]),
                                velocity=np.array([float(k)]), effort=np.array([]))
            w.write("/flow_rates", bytes(store.serialize_cdr(m, JS)), t, t)
    return path


@pytest.mark.parametrize("name", sorted(CLASSES))
def test_dump_load_dump_gives_the_same_file(name, tmp_path, small_bag):
    entry = GRAPH.node(name)
    extra = {"bench_file": str(CONFIG / "bench.yaml")} \
        if name not in ("recorder", "replay", "live") else {}
    if name == "replay":
        extra["bag_path"] = str(small_bag)
    if name == "recorder":
        extra["bag_root"] = str(tmp_path)
    if name == "live":
        extra["png_path"] = str(tmp_path / "live.png")
    rig.reset()
    if name == "fluigent":
        rig.add_instrument("LineUP", 1001, pressure_channels=3, sensor_channels=3)
    with RosHarness() as h:
        node = _start(h, name, CONFIG / entry.params_file, extra)
        first = ros2_param_dump(h, node.get_fully_qualified_name())
        types = _types(node)
    dumped = tmp_path / "dump.yaml"
    dumped.write_text(first)
    assert "null" not in first, first
    rig.reset()
    if name == "fluigent":
        rig.add_instrument("LineUP", 1001, pressure_channels=3, sensor_channels=3)
    with RosHarness() as h:
        node = _start(h, name, dumped, {})
        second = ros2_param_dump(h, node.get_fully_qualified_name())
        assert _types(node) == types
    rig.reset()
    assert second == first


def _ros2_param_set(h: RosHarness, fqn: str, name: str, text: str):
    """What ``ros2 param set <fqn> <name> <text>`` sends and gets back."""
    client = AsyncParameterClient(h.node("set_client"), fqn)
    assert client.wait_for_services(timeout_sec=20.0)
    msg = ParameterMsg(name=name, value=get_parameter_value(text))
    return _call(h, client.set_parameters([msg])).results[0]


def test_an_integer_on_a_double_is_converted_and_range_checked():
    with RosHarness() as h:
        node = h.add(MPCNode, parameters={"bench_file": str(CONFIG / "bench.yaml")})
        fqn = node.get_fully_qualified_name()
        refused = _ros2_param_set(h, fqn, "pressure_max_pa", "99999999")
        assert not refused.successful and "pressure_max_pa" in refused.reason
        assert node.get_parameter("pressure_max_pa").value != 99999999
        assert _ros2_param_set(h, fqn, "alpha", "5").successful
        assert node.get_parameter("alpha").value == 5.0
        assert node.describe_parameter("alpha").type == ParameterType.PARAMETER_DOUBLE
        # the upstream bug: `ros2 param set` sends 1e-20 as a string; read as the number
        assert _ros2_param_set(h, fqn, "alpha", "1e-9").successful
        assert node.get_parameter("alpha").value == 1.0e-9
        bad = _ros2_param_set(h, fqn, "alpha", "fast")
        assert not bad.successful and "type" in bad.reason
