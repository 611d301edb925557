"""
The analysis reads bags it did not write: a step experiment written with
rosbags' own rosbag2 writer (metadata versions 8 and 9, its own schemas and
CDR serializer), with known answers computed here.
"""

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from microflu_experiments.analysis import Limits, analyze_bag

STORE = get_typestore(Stores.ROS2_JAZZY)
JS = "sensor_msgs/msg/JointState"
LINES = ["line_1", "line_2"]


def joint(t: float, names, *, velocity=(), effort=()) -> bytes:
    T = STORE.types["builtin_interfaces/msg/Time"]
    H = STORE.types["std_msgs/msg/Header"]
    ns = int(round(t * 1e9))
    msg = STORE.types[JS](header=H(stamp=T(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=""),
                          name=list(names), position=np.array([]),
                          velocity=np.ascontiguousarray(velocity, dtype=float),
                          effort=np.ascontiguousarray(effort, dtype=float))
    return bytes(STORE.serialize_cdr(msg, JS))


@pytest.fixture(params=[8, 9])
def rosbags_bag(tmp_path, request):
    """
    First-order responses y = r (1 - exp(-t/tau)) to steps at 0 s and 5 s,
    setpoints published with reversed name order, commands with one jump.
    """
    rng = np.random.default_rng(1)
    t = np.round(np.arange(0, 10.0001, 0.1), 10)
    r = np.where(t[:, None] < 5, [1e-9, 2e-9], [3e-9, 1e-9])
    tau = np.array([0.3, 0.6])
    y = np.empty_like(r)
    y[t < 5] = r[t < 5] * (1 - np.exp(-t[t < 5, None] / tau))
    y5 = [1e-9, 2e-9] * (1 - np.exp(-5 / tau))
    y[t >= 5] = r[t >= 5] + (y5 - r[t >= 5]) * np.exp(-(t[t >= 5, None] - 5) / tau)
    y += rng.normal(0, 1e-12, y.shape)
    u = np.where(t[:, None] < 5, [1e4, 2e4], [9e4, 2e4])     # an 80 kPa jump on line 1
    path = tmp_path / f"rosbags_v{request.param}"
    with Writer(path, version=request.param, storage_plugin=StoragePlugin.MCAP) as w:
        c = {name: w.add_connection(name, JS, typestore=STORE)
             for name in ("/flow_rates", "/flow_setpoints", "/pressure_commands")}
        for k, tk in enumerate(t):
            ns = int(round(tk * 1e9)) + 1_000
            w.write(c["/flow_rates"], ns, joint(tk, LINES, velocity=y[k]))
            w.write(c["/flow_setpoints"], ns + 1, joint(tk, LINES[::-1], velocity=r[k][::-1]))
            w.write(c["/pressure_commands"], ns + 2, joint(tk, LINES, effort=u[k]))
    return path, t, y, r, tau


def test_analysis_of_a_rosbags_written_bag(rosbags_bag):
    path, t, y, r, tau = rosbags_bag
    limits = Limits.constant(0.0, 1.5e5, 1.0e5, "test")
    a = analyze_bag(path, source="flow_rates", limits=limits)
    assert a.complete
    expected = np.sqrt(np.mean((y - r) ** 2, axis=0))
    np.testing.assert_allclose([a.rmse_m3_s[n] for n in LINES], expected, rtol=1e-12)
    for i, name in enumerate(LINES):
        steps = a.lines[name].steps
        assert [s.t_change_s for s in steps] == [0.0, 5.0]
        # first-order: 2 % settling after tau*ln(50), on the 0.1 s sample grid
        first = steps[0].settling_time_s
        assert first == pytest.approx(np.ceil(tau[i] * np.log(50) / 0.1 - 1e-6) * 0.1,
                                      abs=0.1 + 1e-9)
        assert steps[0].overshoot_pct < 0.5
    v = a.lines["line_1"].violations
    assert (v.too_fast, v.above_max, v.below_min) == (1, 0, 0)
    assert v.worst_rate_pa_s == pytest.approx(8e5)          # 80 kPa in 0.1 s
    assert a.lines["line_2"].violations.total == 0
    assert "no controller reported solve_time_ms" in a.report()
