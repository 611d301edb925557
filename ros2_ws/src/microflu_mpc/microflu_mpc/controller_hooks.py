"""
The controller nodes' subclass contract (rclpy-free): what
:class:`microflu_mpc.controller_node.ControllerNode` calls and a controller
(``mpc_node``, ``pi_node``, a new one) overrides.

A class attribute ``TABLE`` (shared + own parameters) and the hooks below.
``values`` is the dict of every parameter of ``TABLE`` (checked, after the
proposed change), ``config`` the :class:`ControllerConfig` built from it,
``changed`` the names that changed (all of them on the first call, from
``__init__``, before any publisher, timer or subscription exists: build the
core there).  ``compute_command`` gets the new input and returns one pressure
per line (Pa); the base clamps and publishes it; a ``ValueError`` it raises is
logged, counted and the last command is held.
"""

from __future__ import annotations

import numpy as np

from .controller_config import ControllerConfig


class ControllerHooks:
    """The hooks, with their defaults (see the module docstring)."""

    def check_parameters(self, config: ControllerConfig, values: dict) -> None:
        """Raise ValueError(reason) if the proposed parameter set is invalid."""

    def apply_parameters(self, config: ControllerConfig, values: dict, changed: set) -> None:
        """Make the (validated) parameters effective; build the core on the first call."""

    def parse_input(self, msg) -> np.ndarray:
        """Convert an input message to the array ``compute_command`` expects."""
        raise NotImplementedError

    def compute_command(self, inp: np.ndarray, config: ControllerConfig,
                        u_prev: np.ndarray) -> np.ndarray:
        """One control step: new input -> pressure references (Pa, one per line)."""
        raise NotImplementedError

    def after_command(self) -> None:
        """
        Called right after a computed command went out: work that must not
        delay it (the adaptive controller's identification and rebuilds).
        """

    def reset_controller(self) -> None:
        """
        Called when inputs resume after a stale period, and before the
        first step of a controller that starts from the applied pressures
        (``last_command``): restart bumplessly from there.
        """

    def controller_diagnostics(self) -> tuple[int, str, dict]:
        """
        (level, message, key-values) added to the node's diagnostics
        (level: ``diagnostic_msgs/DiagnosticStatus`` byte or int).
        """
        return 0, "", {}
