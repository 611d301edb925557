"""The live view's core: the output choice, the time-windowed buffers and
the figure (Agg), without DDS."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.image as mpimg  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402

from microflu_experiments.live_view import LiveBuffers, LiveFigure, choose_output  # noqa: E402

NAMES = ["line_1", "line_2"]


@pytest.mark.parametrize("output, env, backend, want", [
    ("png", {"DISPLAY": ":0"}, "TkAgg", ("png", "Agg")),
    ("auto", {"DISPLAY": ":0"}, "TkAgg", ("window", "TkAgg")),
    ("auto", {"WAYLAND_DISPLAY": "w"}, "QtAgg", ("window", "QtAgg")),
    ("auto", {}, "TkAgg", ("png", "Agg")),
    ("auto", {"DISPLAY": ":0"}, None, ("png", "Agg")),
    ("window", {"DISPLAY": ":0"}, "TkAgg", ("window", "TkAgg")),
])
def test_output_follows_the_display_and_the_toolkits(output, env, backend, want):
    assert choose_output(output, env, backend) == want


def test_a_window_without_a_toolkit_says_what_is_missing():
    with pytest.raises(ValueError, match=r"no GUI toolkit for matplotlib .*use output:=png"):
        choose_output("window", {"DISPLAY": ":0"}, None)


def _fill(buf, t_end, dt=0.1):
    for k in range(int(round(t_end / dt)) + 1):
        t = 100.0 + k * dt                           # stamps need not start at 0
        buf.add("flow_rates", t, NAMES, {"velocity": [k * 1e-11, 2e-9], "effort": [5e3, 6e3]})
        buf.add("pressure_commands", t, NAMES, {"velocity": [], "effort": [5.1e3, 6.1e3]})
        if k % 50 == 0:
            buf.add("flow_setpoints", t, NAMES, {"velocity": [1e-9 * (k // 50), 2e-9],
                                                 "effort": []})


def test_buffers_keep_the_window_and_one_sample_before_it():
    buf = LiveBuffers(window_s=5.0)
    _fill(buf, 20.0)
    t, q = buf.series("flow", "line_1")
    assert t[0] == pytest.approx(14.9) and t[-1] == pytest.approx(20.0)
    assert q[-1] == pytest.approx(200 * 1e-11)
    t, sp = buf.series("setpoint", "line_1")        # held from before the window
    assert t[0] <= 15.0 and sp[-1] == pytest.approx(4e-9)
    assert buf.series("regulator", "line_2")[1][-1] == 6e3
    assert buf.received == {"flow_rates": 201, "flow_setpoints": 5, "pressure_commands": 201}
    assert buf.lines == NAMES and buf.series("flow", "line_9")[0].size == 0


def test_a_message_whose_fields_do_not_match_its_names_is_not_drawn():
    buf = LiveBuffers(window_s=5.0)
    buf.add("flow_rates", 1.0, NAMES, {"velocity": [1e-9], "effort": []})
    assert buf.lines == [] and buf.received["flow_rates"] == 1


def test_buffers_refuse_an_empty_window():
    with pytest.raises(ValueError, match=r"window_s must be > 0, got 0"):
        LiveBuffers(0)


def test_figure_shows_the_newest_values_in_display_units(tmp_path):
    buf = LiveBuffers(window_s=10.0)
    fig = LiveFigure(plt, (800, 400))
    fig.draw(buf)                                   # the waiting frame
    fig.save(tmp_path / "f.png")
    _fill(buf, 20.0)
    fig.draw(buf)
    _fill(buf, 20.0)                                # again: lines updated in place
    fig.draw(buf)
    labels = [line.get_label() for ax in fig.axes for line in ax.lines]
    assert labels == ["line_1 command 5.10 kPa", "line_1 regulator 5.00 kPa",
                      "line_2 command 6.10 kPa", "line_2 regulator 6.00 kPa",
                      "line_1 flow 2.00 uL/s", "line_1 setpoint 4.00 uL/s",
                      "line_2 flow 2.00 uL/s", "line_2 setpoint 2.00 uL/s"]
    assert [t.get_text() for t in fig.axes[1].get_legend().get_texts()] == labels[4:]
    assert fig.axes[0].get_xlim() == pytest.approx((10.0, 20.0))
    img = mpimg.imread(fig.save(tmp_path / "f.png"))
    assert img.shape[:2] == (400, 800) and fig.frames == 3
    assert not (tmp_path / ".f.png.tmp").exists()
    fig.close()
