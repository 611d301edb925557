"""
``adaptive_node`` (node name ``adaptive``): the paper's MPC with online
identification of the regulator models.

Everything :mod:`microflu_mpc.mpc_node` does (same topics, same parameters,
the loop monitor and its PI fallback), plus the core
:class:`microflu_mpc.adaptive.AdaptiveMPC`: each step feeds the measured
regulator pressures of the estimate's stamp (``flow_rates.effort``, Pa gauge;
a message without finite pressures for every line: no update at that step) and
the command applied since the last step to the per-line estimators
(:mod:`microflu_mpc.adaptation`), and when they have moved enough and are
stable the prediction model is rebuilt (bumplessly, once the command is out:
``after_command``; the next command uses it) and the models are
published on ``regulator_model`` (std_msgs/Float64MultiArray,
:mod:`microflu_common.regulator_model`, reliable + transient local: the filter
adopts them, a late subscriber gets the last one; the recorder's default
topics do not include it yet, but the coefficients are in the recorded
``/diagnostics`` and in every rebuild's log line on ``/rosout``). The bench
file's models are published at start. A rebuild also lets the PI fallback hand
control back (the model was re-identified).

Own parameters (:data:`microflu_mpc.adaptive_params.OWN`): ``adaptation_*``.
Diagnostics add, per line, ``<line>.coefficients`` (c1.. in s^k),
``<line>.gain``, ``<line>.excitation_pa``, ``<line>.information_kpa2``,
``<line>.updates``, ``<line>.rejected``, and ``model_rebuilds``.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
from std_msgs.msg import Float64MultiArray

from microflu_common import ros_edge as rc
from microflu_common.topics import REGULATOR_MODEL

from . import adaptive_params
from .adaptation import adapted_model
from .adaptive import AdaptiveMPC
from .adaptive_params import adaptation_settings, core_options
from .controller_config import ControllerConfig
from .matching import CACHE_SIZE
from .mpc_node import MPCNode
from .mpc_settings import guard_from_values


class AdaptiveNode(MPCNode):
    TABLE = adaptive_params.TABLE

    def __init__(self, **kwargs):
        self.core: AdaptiveMPC | None = None
        self._pressures: OrderedDict[int, np.ndarray] = OrderedDict()
        super().__init__("adaptive", **kwargs)
        self.model_pub = self.create_publisher(Float64MultiArray, REGULATOR_MODEL,
                                               rc.LATCHED_QOS)
        self._publish_models(self.core.adaptation.models, "bench file")

    # ------------------------------------------------------------ parameters
    def check_parameters(self, config: ControllerConfig, values: dict) -> None:
        super().check_parameters(config, values)
        adaptation_settings(values)

    def apply_parameters(self, config: ControllerConfig, values: dict, changed: set) -> None:
        settings, adaptation = self._settings(config, values), adaptation_settings(values)
        if self.core is None:
            self.guard = guard_from_values(values, config, self.bench)
            self.core = AdaptiveMPC(self.bench, config.sample_time_s, settings, adaptation,
                                    **core_options(values))
            self.controller = self.core.controller
            self.model = adapted_model(self.bench, self.core.adaptation.models)  # state names
            return
        self.guard = guard_from_values(values, config, self.bench, self.guard)
        if "loop_monitor_reset" in changed and values["loop_monitor_reset"]:
            self.guard.reset()
        if self.core.configure(settings, adaptation, config.sample_time_s,
                               **core_options(values)):
            self.get_logger().info(f"MPC matrices rebuilt: N={settings.horizon}, "
                                   f"alpha={settings.alpha:g}")

    # ------------------------------------------------------------ control
    def _on_measurement(self, msg) -> None:
        stamp = rc.stamp_to_ns(msg.header.stamp)
        try:
            p = rc.joint_state_field(msg, "effort", self.line_names)
        except ValueError:
            p = None                  # no (usable) pressures: the flows still count
        if p is not None:
            self._pressures[stamp] = np.asarray(p, float)
            while len(self._pressures) > CACHE_SIZE:
                self._pressures.popitem(last=False)
        super()._on_measurement(msg)

    def compute_command(self, inp: np.ndarray, config: ControllerConfig,
                        u_prev: np.ndarray) -> np.ndarray:
        y_meas = self.matcher.measurement(self._estimate_stamp_ns)
        p = self._pressures.get(self._estimate_stamp_ns)
        u = self.core.control(inp, config.setpoints_m3_s, u_prev, y_meas=y_meas, p_meas=p)
        return self.guarded(u, inp, y_meas, config, u_prev)

    def after_command(self) -> None:
        """Update the estimates on the sample just answered, and rebuild if due (20-40 ms)."""
        if self.core.adapt():
            self._publish_models(self.core.published, "online estimate")
            self.guard.switch.allow_return()

    def _publish_models(self, models, source: str) -> None:
        self.model_pub.publish(rc.regulator_model_msg(self.line_names, models))
        self.get_logger().info(
            f"regulator models ({source}, rebuild {self.core.adaptation.rebuilds}): " + "; ".join(
                f"{n} g={m.gain:.3g} c=[{', '.join(f'{c:.4g}' for c in m.coefficients)}]"
                for n, m in zip(self.line_names, models)))

    def controller_diagnostics(self):
        level, message, values = super().controller_diagnostics()
        values.update(self.core.adaptation.diagnostics())
        values["adaptation_enabled"] = self.core.enabled
        values["cautious"] = self.core.cautious
        return level, message, values


def main(args=None):
    raise SystemExit(rc.run_node(AdaptiveNode, args))


if __name__ == "__main__":
    main()
