"""Active-set diagnostics on a hand-made plan (N = 2 steps, 2 lines)."""

import math

import numpy as np

from microflu_mpc.active_set import KINDS, active_masks, summarize

B = {"u_min": np.array([0.0, 0.0]), "u_max": np.array([100.0, 100.0]),
     "du_max": np.array([10.0, 10.0]), "y_min": np.array([0.0, 0.0]) * 1e-9,
     "y_max": np.array([2.0, math.inf]) * 1e-9}


def test_counts_and_the_first_step():
    u_traj = np.array([[100.0, 5.0], [0.0, 50.0]])        # u_max[0] now, u_min[0] next
    du = np.array([[10.0, -10.0], [-3.0, 0.0]])           # du_max[0], du_min[1] now
    y_pred = np.array([[2.5, 1.0], [-0.1, 1e6]])          # y_max[0] now (beyond), y_min[0] next
    counts, now = summarize(active_masks(u_traj, du, y_pred, B))
    assert list(counts) == list(KINDS)
    assert counts == {"u_min": 1, "u_max": 1, "du_min": 1, "du_max": 1, "y_min": 1, "y_max": 1}
    assert now == ("u_max[0]", "du_min[1]", "du_max[0]", "y_max[0]")


def test_tolerance_and_nothing_active():
    # within 1e-6 of the span (100 Pa -> 1e-4 Pa) counts; 1e-3 Pa away does not
    u_traj = np.array([[100.0 - 5e-5, 50.0], [100.0 - 1e-3, 50.0]])
    counts, now = summarize(active_masks(u_traj, np.zeros((2, 2)), np.ones((2, 2)), B))
    assert counts["u_max"] == 1 and now == ("u_max[0]",)
    counts, now = summarize(active_masks(np.full((2, 2), 50.0), np.zeros((2, 2)),
                                         np.ones((2, 2)), B))
    assert not any(counts.values()) and now == ()
