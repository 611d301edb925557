"""The live view's core (no rclpy): time-windowed buffers of the loop's
signals and the figure drawn from them, for :mod:`.live_node`.

Layout, as the experiment figure (:mod:`.figures`): **left** the pressure
references sent (``pressure_commands``, solid steps) and the regulators'
read-back (``flow_rates`` effort, dotted), kPa gauge; **right** the measured
flows (``flow_rates`` velocity, solid) and the setpoints
(``flow_setpoints``, dashed steps), uL/s.  One colour per line, time in s
since the first message (header stamps: simulated time in a simulation),
the last ``window_s`` shown; the legend gives each signal's newest value.

Output: a matplotlib window (a GUI backend and a display), else the Agg
backend writing a PNG at every refresh, atomically (write, then rename), so
a viewer or a web page can reload it (:func:`choose_output`).
"""

from __future__ import annotations

import importlib.util
import os
from collections import deque
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from microflu_common.topics import FLOW_RATES, FLOW_SETPOINTS, PRESSURE_COMMANDS
from microflu_common.units import PA_PER_KPA, UL_S_PER_M3_S

#: (topic, JointState field) of each signal the view shows
SIGNALS = {"flow": (FLOW_RATES, "velocity"), "regulator": (FLOW_RATES, "effort"),
           "setpoint": (FLOW_SETPOINTS, "velocity"), "command": (PRESSURE_COMMANDS, "effort")}
#: GUI backends tried for a window, in order, with the module each needs
GUI_BACKENDS = (("TkAgg", "tkinter"), ("QtAgg", "PyQt5"), ("QtAgg", "PySide6"),
                ("GTK3Agg", "gi"))
DPI = 100


def gui_backend() -> str | None:
    """A matplotlib GUI backend whose toolkit is installed (None if none)."""
    for backend, module in GUI_BACKENDS:
        if importlib.util.find_spec(module) is not None:
            return backend
    return None


def choose_output(output: str, env: Mapping[str, str] | None = None,
                  backend: str | None = None) -> tuple[str, str]:
    """``(mode, matplotlib backend)`` for the ``output`` parameter: ``window``
    with a GUI backend, or ``png`` with Agg.

    Raises
    ------
    ValueError
        ``window`` asked for without a display or without a GUI toolkit (the
        message says which is missing and suggests ``output:=png``).
    """
    env = os.environ if env is None else env
    display = bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))
    if output == "png":
        return "png", "Agg"
    if display and backend:
        return "window", backend
    if output == "window":
        missing = "no DISPLAY / WAYLAND_DISPLAY" if not display else \
            "no GUI toolkit for matplotlib (tkinter, PyQt5, PySide6 or gi)"
        raise ValueError(f"parameter 'output' is 'window' but there is {missing}: use "
                         "output:=png (frames written to png_path)")
    return "png", "Agg"


class LiveBuffers:
    """The last ``window_s`` (message time) of every signal in :data:`SIGNALS`,
    per line name, in SI.  Lines are named by the messages (first seen first)."""

    def __init__(self, window_s: float):
        if not window_s > 0:
            raise ValueError(f"window_s must be > 0, got {window_s}")
        self.window_s = float(window_s)
        self.lines: list[str] = []
        self.t0: float | None = None
        self.latest: float | None = None
        self.received = {topic: 0 for topic, _ in SIGNALS.values()}
        self._data = {key: {} for key in SIGNALS}

    def add(self, topic: str, t_s: float, names: Sequence[str],
            fields: Mapping[str, Sequence[float]]) -> None:
        """One JointState: stamp ``t_s`` (s), ``names``, ``fields`` (velocity,
        effort: SI, one value per name or empty)."""
        self.received[topic] = self.received.get(topic, 0) + 1
        self.t0 = t_s if self.t0 is None else min(self.t0, t_s)
        self.latest = t_s if self.latest is None else max(self.latest, t_s)
        for key, (sig_topic, field) in SIGNALS.items():
            values = fields.get(field, ())
            if sig_topic != topic or len(values) != len(names):
                continue
            for name, v in zip(names, values):
                if name not in self.lines:
                    self.lines.append(name)
                self._data[key].setdefault(name, deque()).append((t_s, float(v)))
        self._trim()

    def _trim(self) -> None:
        # one sample before the window is kept: a step drawn from it starts at the edge
        start = self.latest - self.window_s
        for per_line in self._data.values():
            for q in per_line.values():
                while len(q) > 1 and q[1][0] < start:
                    q.popleft()

    def series(self, key: str, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(time since the first message in s, values in SI) of one signal."""
        q = self._data[key].get(name)
        if not q:
            return np.zeros(0), np.zeros(0)
        arr = np.array(q)
        return arr[:, 0] - self.t0, arr[:, 1]


class LiveFigure:
    """The figure (see the module docstring), redrawn from :class:`LiveBuffers`.

    ``plt`` is ``matplotlib.pyplot`` with the chosen backend already set.  The
    lines are created once and updated in place (a frame is the rendering,
    not the building of the figure); legends and layout are rebuilt only
    when a line appears.
    """

    #: (signal, axis, scale from SI, line style, drawn as held steps, unit)
    STYLE = (("command", 0, 1.0 / PA_PER_KPA, "-", True, "kPa"),
             ("regulator", 0, 1.0 / PA_PER_KPA, ":", False, "kPa"),
             ("flow", 1, UL_S_PER_M3_S, "-", False, "uL/s"),
             ("setpoint", 1, UL_S_PER_M3_S, "--", True, "uL/s"))

    def __init__(self, plt, size_px: tuple[int, int] = (1400, 700), title: str = "microflu"):
        self.plt = plt
        self.title = title
        self.fig, axes = plt.subplots(1, 2, figsize=(size_px[0] / DPI, size_px[1] / DPI),
                                      dpi=DPI)
        self.axes = list(axes)
        self.colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        self._lines: dict[tuple[str, str], object] = {}
        self._legends: list = [None, None]
        self.frames = 0
        self.axes[0].set(xlabel="time (s)", ylabel="pressure (kPa gauge)",
                         title="Commands (solid) and regulator pressures (dotted)")
        self.axes[1].set(xlabel="time (s)", ylabel="flow rate (uL/s)",
                         title="Flows (solid) and setpoints (dashed)")
        for ax in self.axes:
            ax.grid(True, alpha=0.3)

    def draw(self, buf: LiveBuffers) -> None:
        """Update every line from ``buf`` (the canvas renders it on save/draw)."""
        now = 0.0 if buf.latest is None else buf.latest - buf.t0
        added = False
        for i, name in enumerate(buf.lines):
            for key, axis, scale, style, step, unit in self.STYLE:
                t, v = buf.series(key, name)
                if not len(t):
                    continue
                if step:           # held until the next value, and up to now
                    t, v = np.r_[t, now], np.r_[v, v[-1]]
                line = self._lines.get((key, name))
                if line is None:
                    (line,) = self.axes[axis].plot(
                        [], [], ls=style, lw=1.3, color=self.colors[i % len(self.colors)],
                        drawstyle="steps-post" if step else "default")
                    self._lines[(key, name)] = line
                    added = True
                line.set_data(t, v * scale)
                line.set_label(f"{name} {key} {v[-1] * scale:.2f} {unit}")
        for k, ax in enumerate(self.axes):
            ax.set_xlim(max(now - buf.window_s, 0.0), max(now, 1e-3))
            ax.relim()
            ax.autoscale_view(scalex=False)
            self._legend(k, ax, rebuild=added)
        waiting = "" if buf.latest is not None else " -- waiting for messages"
        self.fig.suptitle(f"{self.title}: t = {now:.1f} s{waiting}", fontsize=10)
        if added or self.frames == 0:
            self.fig.tight_layout()
        self.frames += 1

    def _legend(self, k: int, ax, rebuild: bool) -> None:
        if not ax.lines:
            return
        if rebuild or self._legends[k] is None:
            self._legends[k] = ax.legend(fontsize=7, loc="upper left")
            return
        for text, line in zip(self._legends[k].get_texts(), ax.lines):
            text.set_text(line.get_label())

    def save(self, path) -> Path:
        """Write the frame as a PNG, atomically (a reader never sees half a file)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp")
        self.fig.savefig(tmp, dpi=DPI, format="png")
        os.replace(tmp, path)
        return path

    def close(self) -> None:
        self.plt.close(self.fig)
