"""
The PI baseline reads ``flow_rates`` directly: its screen
(:func:`microflu_common.plausibility.sample_problem`) rejects exactly the
samples the Kalman filter's gate rejects on bounds and stamp (a live stream,
the clock time base), so the PI consumes nothing the gate would not use.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from microflu_common.plausibility import sample_problem
from microflu_estimator import gate as gate_mod

RANGE, TOL, STAMP_TOL = 16.7e-9, 2.0e-9, 10**9


@pytest.mark.parametrize("seed", range(3))
def test_the_pi_screen_rejects_what_the_kalman_gate_rejects(seed):
    rng = np.random.default_rng(seed)
    gate = gate_mod.MeasurementGate(gate_mod.GateSettings(
        flow_range_m3_s=RANGE, flow_tolerance_m3_s=TOL, nis_max=math.inf,
        stamp_tolerance_ns=STAMP_TOL, error_run=10))
    now = 10 * 10**9
    gate.plausible(np.zeros(3), now, now)            # a live stream: the clock time base
    for k in range(2000):
        now += 10**8
        y = rng.choice([1e-9, 3e-9, -1.5e-9, -2.5e-9, 16e-9, 17e-9, -17e-9, 1e3], 3)
        stamp = now + int(rng.choice([0, 5 * 10**8, -9 * 10**8, 2 * 10**9, -3 * 10**9,
                                      10**15]))
        pi = sample_problem(y, stamp, now, flow_range_m3_s=RANGE, flow_tolerance_m3_s=TOL,
                            stamp_tolerance_ns=STAMP_TOL)
        assert pi == ("implausible: " + gate.plausible(y, stamp, now)).removesuffix(
            "implausible: "), (k, y, stamp)
