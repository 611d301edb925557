"""The live view next to a graph: it starts, subscribes to the loop's topics,
and renders what a replayed bag publishes into a PNG (no display here: the
Agg output) that shows both panels' lines in the lines' colours."""

import matplotlib.image as mpimg
import numpy as np
import pytest

from microflu_common.graph import GRAPH
from microflu_experiments.bagdata import load_bag
from microflu_experiments.inprocess import Loop
from microflu_experiments.live_node import LiveNode
from microflu_experiments.replay import ReplayNode
from microflu_experiments.sim_graph import SimRun
from ros_harness import CONFIG, RosHarness

SIZE = (1200, 600)
#: matplotlib's first three cycle colours (line_1, line_2, line_3)
COLOURS = np.array([[0x1f, 0x77, 0xb4], [0xff, 0x7f, 0x0e], [0x2c, 0xa0, 0x2c]]) / 255.0


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    """20 s of different_steps with the MPC (a setpoint change at 10 s)."""
    path = tmp_path_factory.mktemp("live") / "bag"
    run = SimRun(bag=path, duration_s=20.0, seed=1, nominal_bench=CONFIG / "bench.yaml",
                 plant_bench=CONFIG / "bench.yaml", profile_file=CONFIG / "profiles.yaml",
                 profile_name="different_steps")
    Loop(GRAPH.sim("mpc"), run, lambda e: None if e.params_file is None
         else CONFIG / e.params_file, {}).execute()
    return path


def _pixels_near(img: np.ndarray, colour: np.ndarray, tol: float = 0.06) -> int:
    return int((np.abs(img[..., :3] - colour).max(axis=-1) < tol).sum())


def test_live_view_renders_a_replayed_bag(bag, tmp_path):
    png = tmp_path / "live.png"
    topics = ["/flow_rates", "/flow_setpoints", "/pressure_commands"]
    recorded = load_bag(bag)
    n_flows = len(recorded.series("flow_rates"))
    with RosHarness() as h:
        live = h.add(LiveNode, parameters={"output": "png", "png_path": str(png),
                                           "refresh_period_s": 0.1, "window_s": 30.0,
                                           "width_px": SIZE[0], "height_px": SIZE[1]})
        assert live.mode == "png" and png.exists()          # the waiting frame
        h.spin_until(lambda: all(live.count_publishers(t) == 0 for t in topics),
                     what="a quiet graph")
        replay = h.add(ReplayNode, parameters={
            "bag_path": str(bag), "rate": 20.0, "topics": topics,
            "wait_for_topics": topics, "start_delay_s": 0.2, "exit_when_done": False,
            "progress_period_s": 0.0})
        # commands and setpoints are reliable (all arrive); flows best effort
        last = recorded.series("flow_rates").t[-1]
        h.spin_until(lambda: live.buffers.received["pressure_commands"] == n_flows and
                     live.buffers.received["flow_setpoints"] == n_flows and
                     live.buffers.latest == last, timeout_s=60,
                     what=f"{n_flows} replayed commands and setpoints in the live view")
        h.spin_until(lambda: live._seen == sum(live.buffers.received.values()),
                     what="a frame with everything received")
        assert replay.player.sent >= 3 * n_flows
        assert live.buffers.received["flow_rates"] > n_flows // 2
        buffers = live.buffers
    # the view holds the bag's signals (SI), named by the messages
    assert buffers.lines == ["line_1", "line_2", "line_3"]
    t, q = buffers.series("flow", "line_2")
    fr = recorded.series("flow_rates")
    assert q[-1] == fr.velocity[-1, 1] and t[-1] == pytest.approx(fr.t[-1] - fr.t[0])
    _, sp = buffers.series("setpoint", "line_1")
    assert set(sp) == set(recorded.series("flow_setpoints").velocity[:, 0])
    assert len(set(sp)) >= 2                                   # a setpoint change shown
    # the PNG: the asked size, not blank, each line's colour in both panels
    img = mpimg.imread(png)
    assert img.shape[:2] == (SIZE[1], SIZE[0])
    assert img[..., :3].std() > 0.05
    half = SIZE[0] // 2
    for colour in COLOURS:
        assert _pixels_near(img[:, :half], colour) > 200       # commands, regulators
        assert _pixels_near(img[:, half:], colour) > 200       # flows, setpoints


def test_a_window_without_display_is_refused_with_the_way_out(tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with RosHarness() as h:
        with pytest.raises(ValueError, match=r"parameter 'output' is 'window' but there is "
                                             r"no DISPLAY / WAYLAND_DISPLAY: use output:=png"):
            h.add(LiveNode, parameters={"output": "window",
                                        "png_path": str(tmp_path / "x.png")})
