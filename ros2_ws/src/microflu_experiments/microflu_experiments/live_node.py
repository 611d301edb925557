"""``live`` (node name ``live``): the bench while it runs -- flows against
setpoints (uL/s) and pressure commands against the regulators' read-back
(kPa) -- in a matplotlib window, or as a PNG rewritten at every refresh when
there is no display (``output``; :mod:`.live_params`).  Buffers, layout and
the choice of output are in :mod:`.live_view`; this node subscribes
``flow_rates`` (sensor-data QoS), ``flow_setpoints`` and
``pressure_commands`` (reliable), relative names, ``qos_depth`` deep (a
frame takes a few hundred ms to draw; nothing is lost meanwhile), and
redraws on a wall timer when something new came.  Closing the window stops the node.

    scripts/live.sh                       # next to a running graph
    scripts/live.sh -p output:=png -p png_path:=/tmp/live.png
"""

from __future__ import annotations

import math
import os
import time
from functools import partial

import matplotlib
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState

from microflu_common import ros_edge as rc

from .live_params import TABLE
from .live_view import LiveBuffers, LiveFigure, choose_output, gui_backend

#: wall period of the GUI event processing (window output)
EVENTS_PERIOD_S = 0.05


class LiveNode(Node):
    def __init__(self, **kwargs):
        super().__init__("live", **kwargs)
        v = rc.declare_table(self, TABLE)
        self.add_on_set_parameters_callback(rc.parameter_validator(self, TABLE))
        self.mode, backend = choose_output(v["output"], backend=gui_backend())
        import matplotlib.pyplot as plt
        plt.switch_backend(backend)
        matplotlib.rcParams["figure.max_open_warning"] = 0
        self.png_path = os.path.abspath(os.path.expanduser(v["png_path"]))
        self.buffers = LiveBuffers(v["window_s"])
        self.figure = LiveFigure(plt, (v["width_px"], v["height_px"]),
                                 title=f"microflu live {self.get_fully_qualified_name()}")
        self.closed = False
        self._seen = -1                 # messages drawn in the last frame
        self._drawn = -math.inf         # when it was done (monotonic s)
        self.refresh_period_s = v["refresh_period_s"]
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        if self.mode == "window":
            self.figure.fig.canvas.mpl_connect("close_event", self._on_close)
            plt.show(block=False)
            self.create_timer(EVENTS_PERIOD_S, self._events, clock=steady)
        for topic, qos in ((rc.FLOW_RATES, rc.SENSOR_QOS), (rc.FLOW_SETPOINTS, rc.COMMAND_QOS),
                           (rc.PRESSURE_COMMANDS, rc.COMMAND_QOS)):
            deep = QoSProfile(history=qos.history, depth=v["qos_depth"],
                              reliability=qos.reliability, durability=qos.durability)
            self.create_subscription(JointState, topic, partial(self._on_joint_state, topic),
                                     deep)
        self.create_timer(v["refresh_period_s"], self.refresh, clock=steady)
        self.diagnostics = rc.Diagnostics(self, self._status, "live view")
        self.create_timer(1.0, self.diagnostics.update, clock=steady)
        where = "a window" if self.mode == "window" else self.png_path
        self.get_logger().info(f"live view of {self.get_namespace()} to {where} "
                               f"(last {v['window_s']:g} s, every {v['refresh_period_s']:g} s)")
        self.refresh()

    def _on_joint_state(self, topic: str, msg: JointState) -> None:
        self.buffers.add(topic, rc.stamp_to_seconds(msg.header.stamp), list(msg.name),
                         {"velocity": msg.velocity, "effort": msg.effort})

    def refresh(self) -> None:
        """Redraw (and write the PNG) if anything came since the last frame and
        ``refresh_period_s`` has passed since it was done: a slow frame leaves
        the executor time for the queued messages."""
        seen = sum(self.buffers.received.values())
        if seen == self._seen or self.closed or \
                time.monotonic() - self._drawn < self.refresh_period_s:
            return
        self._seen = seen
        self.figure.draw(self.buffers)
        if self.mode == "png":
            self.figure.save(self.png_path)
        else:
            self.figure.fig.canvas.draw_idle()
        self._drawn = time.monotonic()

    def _events(self) -> None:
        if not self.closed:
            self.figure.fig.canvas.flush_events()

    def _on_close(self, _event) -> None:
        self.closed = True
        self.get_logger().info("window closed: stopping")
        self.context.try_shutdown()

    def _status(self):
        counts = {f"received {t}": n for t, n in self.buffers.received.items()}
        if not any(self.buffers.received.values()):
            return rc.WARN, "waiting for flow_rates, flow_setpoints, pressure_commands", counts
        return rc.OK, f"{self.figure.frames} frames to {self.mode}", counts

    def destroy_node(self):
        self.figure.close()
        return super().destroy_node()


def main(args=None):
    raise SystemExit(rc.run_node(LiveNode, args))


if __name__ == "__main__":
    main()
