"""
``reference_node``: plays a setpoint profile into a controller.

It sets the controller's ``flow_setpoints_ul_s`` (first its ``pressure_max_pa``
when the profile has ``pressure_max``) through ``<controller_node>/set_parameters``,
exactly what ``ros2 param set /mpc flow_setpoints_ul_s "[1.0, 2.0, 3.0]"`` calls,
so a profile and a person take the same path (``-p controller_node:=pi`` swaps
the controller).  ``steps`` profiles send one request per change, ``ramp``
profiles one every ``ramp_update_period_s`` and at each breakpoint; with
``preview_steps`` > 0 the coming setpoints go out on ``setpoint_preview``.
Time is the node clock; what is due when is
:class:`microflu_mpc.reference_player.ReferencePlayer`'s.  A refused request, a
missing service or no answer within ``response_timeout_s`` is logged and counted
on ``/diagnostics``.  With ``lockstep:=true`` it plays in step with the loop,
answering ``flow_setpoints`` with ``reference_ack`` (:mod:`microflu_common.lockstep`).
"""

from __future__ import annotations

import os
import time

from rcl_interfaces.srv import SetParameters
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header

from microflu_common import ros_edge as rc
from microflu_common.units import ns_to_s
from microflu_plant.bench import load_bench

from .controller_params import FLOW_SETPOINTS_PARAM, PRESSURE_MAX_PARAM
from .profiles import load_profile
from .reference_params import TABLE
from .reference_player import PLAYING, WAITING, ReferencePlayer, RequestBook, reference_status

_WAIT_POLL_S = 0.05
_MAX_PLAY_POLL_S = 0.02


class ReferenceNode(Node):
    def __init__(self, **kwargs):
        super().__init__("reference", **kwargs)
        bench = load_bench(rc.declare_bench_file(self))
        v = rc.declare_table(self, TABLE, bench=bench)
        profile_file = v["profile_file"] or rc.default_config_file("microflu_mpc",
                                                                   "profiles.yaml")
        if not profile_file:
            raise ValueError("parameter 'profile_file' is empty and microflu_mpc's "
                             "share/config/profiles.yaml is not installed: pass "
                             "-p profile_file:=/path/to/profiles.yaml")
        self.controller, self.profile_name = v["controller_node"], v["profile_name"]
        if not self.controller.strip("/"):
            raise ValueError("parameter 'controller_node' is empty: give the controller's "
                             "node name, e.g. mpc or pi")
        self.lockstep, self.ramp_period_s = v["lockstep"], v["ramp_update_period_s"]
        self.response_timeout_s = v["response_timeout_s"]
        self.profile = load_profile(os.path.expanduser(profile_file), self.profile_name,
                                    n_lines=bench.n_lines)
        self.player = ReferencePlayer(self.profile, self.ramp_period_s,
                                      v["start_time_s"], v["sample_time_s"])
        self.requests = RequestBook()
        self.add_on_set_parameters_callback(rc.parameter_validator(self, TABLE))
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.client = self.create_client(SetParameters,
                                         self.controller.rstrip("/") + "/set_parameters")
        self.service_name = self.client.service_name
        self.last_play_time_s: float | None = None     # node clock of the last check
        self._wait_started = time.monotonic()
        self._last_wait_log = 0.0
        self.line_names, self.preview_steps = bench.line_names, v["preview_steps"]
        self.preview_pub = self.create_publisher(Float64MultiArray, rc.SETPOINT_PREVIEW,
                                                 rc.COMMAND_QOS)
        if self.lockstep:
            self.ack_pub = self.create_publisher(Header, rc.REFERENCE_ACK, rc.COMMAND_QOS)
            self.create_subscription(JointState, rc.FLOW_SETPOINTS, self._on_controller_step,
                                     rc.COMMAND_QOS)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._wait_timer = self.create_timer(_WAIT_POLL_S, self._wait_for_service, clock=wall)
        self._play_timer = None
        self.diagnostics = rc.Diagnostics(self, self._diagnostic_status, "setpoint profile")
        self.create_timer(1.0, self._housekeeping, clock=wall)
        cap = self.profile.pressure_max_pa
        pmax = "" if cap is None else f", pressure cap {cap:g} Pa"
        self.get_logger().info(
            f"profile '{self.profile_name}' ({self.profile.kind}, "
            f"{self.profile.duration_s:g} s, {len(self.schedule)} updates{pmax}) for "
            f"{self.service_name}; waiting for the service")

    # the player's and the request book's state, on the node (tests)
    schedule = property(lambda self: self.player.schedule)
    state = property(lambda self: self.player.state)
    t0_s = property(lambda self: self.player.t0_s)
    requests_sent = property(lambda self: self.requests.sent)
    failures = property(lambda self: self.requests.failures)
    last_failure = property(lambda self: self.requests.last_failure)
    pending = property(lambda self: len(self.requests))

    def _apply_parameters(self, params) -> None:
        self.response_timeout_s = float(self.get_parameter("response_timeout_s").value)

    def _now_s(self) -> float:
        return ns_to_s(self.get_clock().now().nanoseconds)

    @property
    def profile_time_s(self) -> float | None:
        return self.player.profile_time_s(self._now_s())

    # ------------------------------------------------------------ start
    def _wait_for_service(self) -> None:
        if not self.client.service_is_ready():
            now = time.monotonic()
            if now - self._last_wait_log > 10.0:
                if self._last_wait_log:
                    self.get_logger().warning(
                        f"still waiting for {self.service_name} "
                        f"({now - self._wait_started:.0f} s)")
                self._last_wait_log = now
            return
        self._wait_timer.cancel()
        found = self._now_s()
        late = self.player.start(found)
        if late:
            self.get_logger().warning(
                f"{self.service_name} appeared at {found:.3f} s, after start_time_s = "
                f"{self.player.start_time_s:.3f} s: the profile starts {late:.3f} s late")
        self.get_logger().info(f"{self.service_name} found; profile time 0 = node-clock "
                               f"{self.t0_s:.3f} s")
        cap = self.profile.pressure_max_pa
        if cap is not None:
            self._send(Parameter(PRESSURE_MAX_PARAM, Parameter.Type.DOUBLE, float(cap)),
                       f"{PRESSURE_MAX_PARAM}={cap:g}")
        if self.lockstep:
            self._play_at(self._now_s() - self.t0_s)
            return
        period = min(self.ramp_period_s, _MAX_PLAY_POLL_S)
        self._play_timer = self.create_timer(period, self._play)
        self._play()

    # ------------------------------------------------------------ play
    def _on_controller_step(self, msg: JointState) -> None:
        """lockstep: the controller stepped at ``stamp``; prepare its next step."""
        if self.state == WAITING:
            return
        stamp = msg.header.stamp
        rid = None
        if self.state == PLAYING:
            self._publish_preview(ns_to_s(rc.stamp_to_ns(stamp)))
            rid = self._play_at(self.player.step_time_s(rc.stamp_to_ns(stamp)))
        if rid is None:
            self.ack_pub.publish(Header(stamp=stamp))
        else:
            self.requests.hold_ack(rid, stamp)

    def _play(self) -> None:
        if self.state == PLAYING:
            self._publish_preview(self._now_s())
            self._play_at(self._now_s() - self.t0_s)

    def _publish_preview(self, now_s: float) -> None:
        parts = self.player.preview_due(now_s, self.preview_steps, self.line_names)
        if parts is not None:
            self.preview_pub.publish(rc.multiarray(*parts))

    def _play_at(self, t: float) -> int | None:
        """
        Send the setpoints due at profile time ``t`` if they are new;
        return the request id, or None if nothing was sent.
        """
        self.last_play_time_s = self._now_s()
        rid = None
        update = self.player.due(t)
        if update is not None:
            t_update, values = update
            rid = self._send(Parameter(FLOW_SETPOINTS_PARAM, Parameter.Type.DOUBLE_ARRAY,
                                       values),
                             f"{FLOW_SETPOINTS_PARAM}={values} (profile t={t_update:g} s)")
        if self.state != PLAYING:
            if self._play_timer is not None:
                self._play_timer.cancel()
            self.get_logger().info(f"profile '{self.profile_name}' finished at profile "
                                   f"t={t:.3f} s ({self.requests_sent} requests, "
                                   f"{self.failures} failed)")
        return rid

    def _send(self, parameter: Parameter, what: str) -> int | None:
        """
        Call the controller's set_parameters; the request id, or None if
        the service is gone (counted as a failure).
        """
        self.requests.count()
        if not self.client.service_is_ready():
            self._fail(what, f"{self.service_name} is not available")
            return None
        future = self.client.call_async(
            SetParameters.Request(parameters=[parameter.to_parameter_msg()]))
        rid = self.requests.add(future, time.monotonic(), what)
        future.add_done_callback(lambda f, rid=rid: self._on_response(rid, f))
        return rid

    def _on_response(self, rid: int, future) -> None:
        self._acknowledge(rid)
        what = self.requests.answered(rid)
        if what is None or future.cancelled():       # None: already counted as timed out
            return
        exc = future.exception()
        if exc is not None:
            self._fail(what, f"the call raised {exc!r}")
            return
        reasons = [r.reason or "no reason given" for r in future.result().results
                   if not r.successful]
        if reasons:
            self._fail(what, "; ".join(reasons))

    def _acknowledge(self, rid: int) -> None:
        stamp = self.requests.pop_ack(rid)
        if stamp is not None:
            self.ack_pub.publish(Header(stamp=stamp))

    def _fail(self, what: str, reason: str) -> None:
        self.requests.fail(what, reason)
        self.get_logger().error(f"{self.service_name} refused {what}: {reason} "
                                f"({self.failures} failures so far)")

    # ------------------------------------------------------------ health
    def _housekeeping(self) -> None:
        for rid, future, what in self.requests.expired(time.monotonic(),
                                                       self.response_timeout_s):
            self._acknowledge(rid)       # a lost answer must not stall the plant
            self.client.remove_pending_request(future)
            future.cancel()
            self._fail(what, f"no answer within {self.response_timeout_s:g} s")
        self.diagnostics.update()

    def _diagnostic_status(self):
        level, message, values = reference_status(
            self.player, self.requests, profile_name=self.profile_name,
            service_name=self.service_name, now_s=self._now_s())
        return bytes([level]), message, values


def main(args=None):
    raise SystemExit(rc.run_node(ReferenceNode, args))


if __name__ == "__main__":
    main()
