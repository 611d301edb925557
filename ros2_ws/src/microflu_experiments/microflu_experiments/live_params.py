"""The parameters of ``live`` (the live view): one table for the descriptors,
the per-value checks, the README section and ``config/live.yaml``.

Every parameter is read-only (the window or the PNG is set up with them).
rclpy-free.
"""

from __future__ import annotations

from microflu_common.params import Param, ParamTable

#: where frames go: a matplotlib window, PNG frames, or a window when a display is there
OUTPUTS = ("auto", "window", "png")

TABLE = ParamTable("live", (
    "live: flows vs setpoints and commands vs regulator pressures while the graph runs\n"
    "A matplotlib window (uL/s, kPa), or PNG frames rewritten in place without a display."), [
    Param("output", "str", "auto", "-",
          "Where frames go: 'window' (matplotlib, needs a display), 'png' (png_path "
          "rewritten at every refresh), 'auto' (a window if a display and a GUI backend are "
          "there, else png)", read_only=True, choices=OUTPUTS,
          yaml_comment=" | ".join(OUTPUTS)),
    Param("png_path", "str", "live.png", "-",
          "PNG rewritten (atomically) at every refresh in png output", read_only=True),
    Param("window_s", "float", 60.0, "s", "Time span shown (message stamps: simulated time "
          "with use_sim_time)", range=(1.0, 86400.0), read_only=True,
          yaml_comment="s of the newest samples shown"),
    Param("refresh_period_s", "float", 0.5, "s", "Wall time between redraws",
          range=(0.05, 60.0), read_only=True, yaml_comment="s (wall) between frames"),
    Param("width_px", "int", 1400, "px", "Figure width", range=(200, 8000), read_only=True),
    Param("height_px", "int", 700, "px", "Figure height", range=(150, 8000), read_only=True),
    Param("qos_depth", "int", 1000, "messages",
          "History depth of the subscriptions: what may arrive while a frame is drawn "
          "(a replay at x20 sends 600 messages/s)", range=(10, 100000), read_only=True,
          yaml_comment="messages queued while a frame is drawn"),
])
