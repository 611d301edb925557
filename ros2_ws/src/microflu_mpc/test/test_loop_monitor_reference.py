"""
The loop monitor's incremental window (running count of limited steps, the
finite innovations kept as the window slides) gives the verdicts of a
straightforward implementation that rescans the whole window every step:
the same level, reasons and innovation ratio (to the last bit) at every
step of random runs that raise every kind of alarm.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from microflu_mpc.controller_config import ControllerConfig
from microflu_mpc.loop_monitor import OK, WARN, ERROR, Health, LoopGuard, LoopMonitor, \
    MonitorSettings, _mean, _mean_rows, _Rows
from microflu_mpc.pi import PIController

UL = 1e-9
KINDS = ("sustained oscillation of the flow", "sustained oscillation of the command",
         "tracking error growing", "flow innovation")


class _ReferenceMonitor:
    """The monitor as first written: every step rescans its whole window."""

    def __init__(self, n: int, s: MonitorSettings):
        self.n, self.s = n, s
        self.side = {k: np.zeros(n, dtype=int) for k in ("flow", "command")}
        self.times = {k: [[] for _ in range(n)] for k in ("flow", "command")}
        self.hist: list = []
        self.r_last = self.u_last = None
        self.t_change = -math.inf

    def _cross(self, kind, t, value, a):
        side = np.where(value > a, 1, np.where(value < -a, -1, 0))
        for i, sd in enumerate(side):
            if sd != 0 and sd == -self.side[kind][i]:
                self.times[kind][i].append(t)
            if sd != 0:
                self.side[kind][i] = sd

    def update(self, t, r, flows, u, limited, y_hat):
        s = self.s
        r, u = np.asarray(r, float), np.asarray(u, float)
        if self.r_last is None or not np.array_equal(r, self.r_last):
            self.t_change = t
        self.r_last = r.copy()
        if self.u_last is not None:
            self._cross("command", t, u - self.u_last, s.command_swing_pa / 2.0)
        self.u_last = u.copy()
        if flows is not None:
            e = np.asarray(flows, float) - r
            self._cross("flow", t, e, s.amplitude_m3_s)
            innov = (np.nan if y_hat is None else
                     float(np.mean(((flows - y_hat) / s.flow_noise_std_m3_s) ** 2)))
            self.hist.append((t, np.abs(e), bool(limited), innov))
        while self.hist and self.hist[0][0] < t - s.window_s:
            self.hist.pop(0)
        return self._judge(t)

    def _judge(self, t):
        s, reasons, level = self.s, [], OK
        for kind in ("flow", "command"):
            for q in self.times[kind]:
                while q and q[0] < t - s.window_s:
                    q.pop(0)
            counts = [len(q) for q in self.times[kind]]
            worst = int(np.argmax(counts))
            if counts[worst] >= s.crossings:
                level = ERROR
                reasons.append(f"sustained oscillation of the {kind} on line {worst + 1}: "
                               f"{counts[worst]} swings in {s.window_s:g} s")
        hist = list(self.hist)
        if not (t - self.t_change < s.settle_s + s.window_s or len(hist) < 10
                or any(h[2] for h in hist)):
            half = len(hist) // 2
            first = np.mean([h[1] for h in hist[:half]], axis=0)
            second = np.mean([h[1] for h in hist[half:]], axis=0)
            bad = (second > s.growth_ratio * first) & (second > s.amplitude_m3_s)
            if bad.any():
                i = int(np.argmax(np.where(bad, second, 0.0)))
                level = ERROR
                reasons.append(f"tracking error growing on line {i + 1} ({first[i] * 1e9:.2f}"
                               f" -> {second[i] * 1e9:.2f} uL/s) with no constraint active")
        innov = [h[3] for h in self.hist if np.isfinite(h[3])]
        ratio = float(np.mean(innov)) if innov else 0.0
        if len(innov) >= 5 and ratio > s.innovation_ratio:
            level = max(level, WARN)
            reasons.append(f"flow innovation {ratio:.3g} times its noise variance "
                           f"(limit {s.innovation_ratio:g})")
        return Health(level, tuple(reasons), ratio)


def _random_run(seed: int, n: int = 3, steps: int = 1500):
    """Per step (t, r, flows, u, limited, y_hat): phases of oscillation, growth, bad fits."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.5, 3.0, n) * UL
    u = np.full(n, 3e4)
    t, growth = 0.0, 0.0
    for k in range(steps):
        phase = (k // 100) % 5            # 0 clean, 1 oscillating, 2 growing, 3 bad fit, 4 swings
        t += 0.1 + rng.uniform(-0.02, 0.02)
        if phase in (0, 4) and rng.random() < 0.02:
            r = rng.uniform(0.5, 3.0, n) * UL
        growth = growth * 1.07 + 0.005 * UL if phase == 2 else 0.0
        y = r + 0.1 * UL * rng.normal(size=n)
        y[0] += growth
        if phase == 1:
            y[1] += 0.8 * UL * math.sin(2 * math.pi * 0.9 * t)
        y_hat = y + 1e-10 * rng.normal(size=n) * (8.0 if phase == 3 else 1.0)
        if phase == 4:
            u = u + rng.choice([-1.0, 1.0], n) * rng.uniform(0, 4e3, n)
        else:
            u = u + rng.normal(0.0, 100.0, n)
        if rng.random() < 0.03:
            y[rng.integers(n)] = np.nan
        flows = None if rng.random() < 0.03 else y
        yield (t, r.copy(), flows, u.copy(), bool(phase != 2 and rng.random() < 0.02),
               None if rng.random() < 0.05 else y_hat)


@pytest.mark.parametrize("seed", range(4))
def test_incremental_window_gives_the_reference_verdicts(seed):
    s = MonitorSettings()
    fast, ref = LoopMonitor(3, s), _ReferenceMonitor(3, s)
    seen = set()
    for step in _random_run(seed):
        got, want = fast.update(*step), ref.update(*step)
        assert (got.level, got.reasons) == (want.level, want.reasons), step[0]
        assert got.innovation_ratio == want.innovation_ratio      # bit for bit
        seen.update(kind for reason in got.reasons for kind in KINDS if reason.startswith(kind))
    assert seen == set(KINDS)          # the random runs raised every kind of alarm


def _reference_limited(u, u_before, c: ControllerConfig) -> bool:
    tol = 1.0
    at = np.any(u <= c.pressure_min_pa + tol) or np.any(u >= c.pressure_max_pa - tol)
    if u_before is not None:
        at = at or bool(np.any(np.abs(u - u_before) >= c.du_max_pa - tol))
    r = c.setpoints_m3_s
    return bool(at or np.any(r < c.flow_min_m3_s) or np.any(r > c.flow_max_m3_s))


def test_limited_matches_the_reference():
    rng = np.random.default_rng(7)
    pi = PIController(np.full(2, 5e11), np.full(2, 2.5e12), 0.1, 0.0, 1.5e5, 1e5)
    guard = LoopGuard(2, MonitorSettings(), pi)
    u_before = None
    for _ in range(500):
        c = ControllerConfig(setpoints_m3_s=rng.uniform(-0.5, 3.5, 2) * UL,
                             pressure_min_pa=0.0, pressure_max_pa=1e5,
                             pressure_rate_max_pa_s=1e4, sample_time_s=0.1,
                             stale_periods_warn=2.0, stale_periods_error=5.0,
                             flow_min_m3_s=np.zeros(2), flow_max_m3_s=np.full(2, 3 * UL))
        u = rng.choice([0.5, 5e4, 1e5 - 0.5], 2) + rng.choice([0.0, 0.0, 999.5], 2)
        assert guard.limited(u, c) == _reference_limited(u, u_before, c)
        guard._u_before = u_before = u.copy()


def test_a_long_window_gives_the_reference_verdicts():
    """200 steps in the window: its buffer grows past its first capacity."""
    s = MonitorSettings(window_s=20.0, settle_s=1.0)
    fast, ref = LoopMonitor(3, s), _ReferenceMonitor(3, s)
    for step in _random_run(5, steps=800):
        got, want = fast.update(*step), ref.update(*step)
        assert (got.level, got.reasons, got.innovation_ratio) == \
            (want.level, want.reasons, want.innovation_ratio), step[0]


def test_window_rows_and_means_are_those_of_the_rows_stacked_afresh():
    rng = np.random.default_rng(3)
    rows, kept = _Rows(2, capacity=4), []
    for _ in range(400):
        if kept and rng.random() < 0.45:
            rows.popleft()
            kept.pop(0)
        else:
            kept.append(np.abs(rng.normal(size=2)) * 10.0 ** rng.integers(-12, -8))
            rows.append(kept[-1])
        assert np.array_equal(rows.view(), np.array(kept).reshape(-1, 2))
        if kept:
            half = len(kept) // 2 or 1
            assert np.array_equal(_mean_rows(rows.view()[:half]),
                                  np.mean(kept[:half], axis=0))
            assert _mean(rows.view()[:, 0]) == float(np.mean([k[0] for k in kept]))
