"""
The loop monitor (synthetic oscillation flagged, clean tracking and steps
not flagged) and the bumpless switch to the PI fallback and back.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from microflu_mpc.controller_config import ControllerConfig
from microflu_mpc.loop_monitor import (ERROR, OK, WARN, LoopGuard, LoopMonitor,
                                       MonitorSettings, SafeModeSwitch)
from microflu_mpc.pi import PIController

UL = 1e-9
DT = 0.1


def _run(monitor: LoopMonitor, flows_fn, setpoint_fn, t_end: float = 20.0, command_fn=None):
    levels = []
    for k in range(int(t_end / DT)):
        t = k * DT
        r = setpoint_fn(t)
        u = np.full(2, 3e4) if command_fn is None else command_fn(t)
        levels.append((t, monitor.update(t, r, flows_fn(t), u, False, flows_fn(t)).level))
    return levels


def test_sustained_oscillation_is_flagged_within_a_few_seconds():
    rng = np.random.default_rng(0)
    m = LoopMonitor(2)
    r = np.array([1.0, 2.0]) * UL
    levels = _run(m, lambda t: r + np.array([0.8 * math.sin(2 * math.pi * 1.0 * t) * UL
                                             * (t >= 5.0), 0.0])
                  + 0.1 * UL * rng.normal(size=2), lambda t: r)
    first = next(t for t, lv in levels if lv == ERROR)
    assert 5.0 < first <= 10.0
    assert "oscillation of the flow on line 1" in m.health.message


def test_oscillating_commands_are_flagged():
    m = LoopMonitor(2)
    r = np.array([1.0, 1.0]) * UL
    levels = _run(m, lambda t: r, lambda t: r,
                  command_fn=lambda t: np.array([3e4, 3e4 + 5e3 * (-1) ** int(t / DT)]))
    assert any(lv == ERROR for _, lv in levels)
    assert "oscillation of the command on line 2" in m.health.message


def test_clean_tracking_with_noise_and_steps_is_never_flagged():
    rng = np.random.default_rng(1)
    m = LoopMonitor(3)

    def setpoint(t):
        return np.array([1.0, 2.0, 3.0]) * UL * (1 + (t >= 10.0)) * (t < 30.0)

    def flows(t):                      # first-order steps with 4 % overshoot, and noise
        r = setpoint(t)
        t0 = 30.0 if t >= 30.0 else (10.0 if t >= 10.0 else 0.0)
        prev = setpoint(t0 - 1e-9) if t0 > 0 else np.zeros(3)
        resp = 1 - math.exp(-(t - t0) / 0.3) * (1 + 0.04 * math.sin(3 * (t - t0)))
        return prev + (r - prev) * resp + 0.1 * UL * rng.normal(size=3)

    levels = _run(m, flows, setpoint, t_end=60.0)
    assert all(lv == OK for _, lv in levels), m.health.message


def test_growing_error_with_no_constraint_is_flagged():
    m = LoopMonitor(1, MonitorSettings(settle_s=1.0))
    r = np.array([1.0]) * UL
    levels = _run(m, lambda t: r + UL * 0.05 * math.exp(0.6 * t) * np.ones(1), lambda t: r,
                  t_end=15.0)
    assert any(lv == ERROR for _, lv in levels)
    assert "tracking error growing on line 1" in m.health.message


def test_large_innovation_warns():
    m = LoopMonitor(1)
    r = np.array([1.0]) * UL
    for k in range(50):
        h = m.update(k * DT, r, r, np.ones(1), False, r + 1.0 * UL)   # 10 sigma off
    assert h.level == WARN and "innovation" in h.message


def test_settings_refuse_bad_values():
    with pytest.raises(ValueError, match="crossings must be an integer >= 2"):
        MonitorSettings(crossings=1)
    with pytest.raises(ValueError, match="window_s must be finite and > 0"):
        MonitorSettings(window_s=0.0)


def _pi(n=2):
    return PIController(np.full(n, 5e11), np.full(n, 2.5e12), DT, 0.0, 1.5e5, 1e5)


def test_switch_to_the_pi_is_bumpless_and_back_needs_permission():
    sw = SafeModeSwitch(_pi(), hold_s=1.0)
    u_prev = np.array([40e3, 50e3])
    flows, r = np.array([1.0, 2.2]) * UL, np.array([1.0, 2.0]) * UL
    bad, good = type("H", (), {"level": ERROR, "message": "x"})(), \
        type("H", (), {"level": OK, "message": ""})()
    u, event = sw.step(0.0, bad, np.array([1e3, 1e3]), u_prev, flows, r)
    assert sw.fallback and "switched to the PI fallback" in event
    # the first PI command differs from the command in force only by ki T e
    np.testing.assert_allclose(u, u_prev + 2.5e12 * DT * (r - flows), rtol=1e-12)
    for k in range(1, 40):             # clean, but no permission: stays on the PI
        u, event = sw.step(k * DT, good, u_prev, u_prev, flows, r)
    assert sw.fallback
    sw.allow_return()
    events = [sw.step(4.0 + k * DT, good, np.array([7.0, 8.0]), u_prev, flows, r)
              for k in range(15)]
    assert not sw.fallback and sw.switches == 2
    assert any(e and "switched back" in e for _, e in events)
    np.testing.assert_allclose(events[-1][0], [7.0, 8.0])


def test_guard_reports_events_and_switches_only_when_enabled():
    config = ControllerConfig(setpoints_m3_s=np.array([1.0, 1.0]) * UL,
                              flow_min_m3_s=np.zeros(2), flow_max_m3_s=np.full(2, math.inf),
                              pressure_min_pa=0.0, pressure_max_pa=1.5e5,
                              pressure_rate_max_pa_s=1e5, sample_time_s=DT,
                              stale_periods_warn=3.0, stale_periods_error=10.0)
    for fallback in (False, True):
        g = LoopGuard(2, MonitorSettings(), _pi(), fallback_enabled=fallback)
        for k in range(100):
            y = config.setpoints_m3_s + np.array([0.8 * math.sin(2 * math.pi * k * DT), 0]) * UL
            u, _ = g.step(k * DT, np.full(2, 3e4), np.full(2, 3e4), y, config, y)
        assert g.first_alarm_s is not None
        assert g.switch.fallback is fallback
        assert any("OK -> ERROR" in e for e in g.events)
        g.reset()
        assert g.monitor.health.level == OK
