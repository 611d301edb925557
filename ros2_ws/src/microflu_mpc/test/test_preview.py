"""
Setpoint preview (microflu_mpc.preview, ReferencePlayer.preview): the
message layout round trip and its errors, the horizon look-up, the player's
rows against what it later sets step by step (the oracle), and the MPC
anticipating a step on the simplified model.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from microflu_common.units import M3_S_PER_UL_S as UL
from microflu_mpc import preview
from microflu_mpc.mpc import MPCController, MPCSettings
from microflu_mpc.profiles import load_profile, profile_from_dict
from microflu_mpc.reference_player import ReferencePlayer
from microflu_plant.bench import load_bench
from microflu_plant.simplified_model import SimplifiedModel

CONFIG = Path(__file__).resolve().parents[4] / "config"
LINES = ["line_1", "line_2", "line_3"]


def test_layout_round_trip_in_any_column_order():
    t = np.array([0.1, 0.2, 0.3])
    q = np.arange(9.0).reshape(3, 3) * 1e-9
    dims, data = preview.layout(t, q, LINES)
    assert dims == [("step", 3, 12), ("time_s,line_1,line_2,line_3", 4, 4)]
    t2, q2 = preview.parse(dims, data, LINES)
    assert np.array_equal(t2, t) and np.array_equal(q2, q)
    t3, q3 = preview.parse(dims, data, ["line_3", "line_1", "line_2"])
    assert np.array_equal(q3, q[:, [2, 0, 1]])


@pytest.mark.parametrize("dims, data, match", [
    ([("rows", 1, 4), ("time_s,line_1,line_2,line_3", 4, 4)], [0.0] * 4, "expected dims"),
    ([("step", 2, 8), ("time_s,line_1,line_2,line_3", 4, 4)], [0.0] * 4, "do not make 2 rows"),
    ([("step", 1, 3), ("time_s,line_1,line_2", 3, 3)], [0.0] * 3,
     r"no column for lines \['line_3'\]"),
    ([("step", 2, 8), ("time_s,line_1,line_2,line_3", 4, 4)], [1.0, 0, 0, 0, 1.0, 0, 0, 0],
     "increasing"),
    ([("step", 1, 4), ("time_s,line_1,line_2,line_3", 4, 4)], [0.0, np.nan, 0, 0], "finite"),
])
def test_bad_preview_messages_are_refused_with_the_reason(dims, data, match):
    with pytest.raises(ValueError, match=match):
        preview.parse(dims, data, LINES)


def test_layout_refuses_a_wrong_shape():
    with pytest.raises(ValueError, match=r"expected \(2, 3\) finite setpoints"):
        preview.layout([0.1, 0.2], np.zeros((2, 2)), LINES)


def test_horizon_rows_look_rows_up_by_time():
    t = np.array([1.1, 1.2, 1.3])
    q = np.array([[1.0], [2.0], [3.0]])
    rows = preview.horizon_rows(t, q, 1.0, 0.1, 5, np.array([9.0]))
    assert rows[:, 0].tolist() == [1.0, 2.0, 3.0, 3.0, 3.0]    # the last row holds
    early = preview.horizon_rows(t, q, 0.8, 0.1, 4, np.array([9.0]))
    assert early[:, 0].tolist() == [9.0, 9.0, 1.0, 2.0]        # before the first row: current


@pytest.mark.parametrize("name", ["different_steps", "triangle"])
def test_player_preview_is_what_it_sets_at_each_step(name):
    """
    Oracle: play the profile in lockstep and record the setpoints of each
    step; every preview row must be the setpoint later set for its step.
    """
    profile = load_profile(CONFIG / "profiles.yaml", name)
    player = ReferencePlayer(profile, 0.1, 0.0, 0.1)
    player.start(0.0)
    oracle = ReferencePlayer(profile, 0.1, 0.0, 0.1)
    oracle.start(0.0)
    current, applied = oracle.due(0.0)[1], {}
    for k in range(int(profile.duration_s / 0.1)):
        applied[k] = list(current)
        update = oracle.due(oracle.step_time_s(k * 100_000_000))
        if update is not None:
            current = update[1]
    for k in (0, 37, 95, 99, 150, 199):
        times, values = player.preview(k * 0.1, 12)
        for t, v in zip(times, values):
            step = int(round(t / 0.1))
            if step in applied:
                np.testing.assert_array_equal(v, applied[step], err_msg=f"{name} k={k} t={t}")


def test_preview_due_once_a_sample_and_only_when_asked():
    profile = profile_from_dict("p", {"kind": "steps", "duration": 5.0,
                                      "lines": [[[0.0, 1.0], [2.0, 2.0]]]})
    player = ReferencePlayer(profile, 0.1, 0.0, 0.1)
    assert player.preview_due(0.0, 5, ["a"]) is None           # not started
    player.start(0.0)
    assert player.preview_due(0.0, 0, ["a"]) is None           # preview off
    dims, data = player.preview_due(1.8, 5, ["a"])
    t, q = preview.parse(dims, data, ["a"])
    np.testing.assert_allclose(t, [1.9, 2.0, 2.1, 2.2, 2.3])
    assert q[:, 0].tolist() == [1.0 * UL] + [2.0 * UL] * 4
    assert player.preview_due(1.85, 5, ["a"]) is None          # same sample
    assert player.preview_due(1.9, 5, ["a"]) is not None


def test_mpc_with_preview_moves_before_the_step_and_tracks_better():
    model = SimplifiedModel(load_bench(CONFIG / "bench.yaml")).discretize(0.1)
    profile = profile_from_dict("p", {"kind": "steps", "duration": 6.0,
                                      "lines": [[[0.0, 0.0], [3.0, v]] for v in (1.0, 2.0, 3.0)]})
    out = {}
    for use in (False, True):
        ctrl = MPCController(model, MPCSettings(horizon=10, du_max=10000.0))
        player = ReferencePlayer(profile, 0.1, 0.0, 0.1)
        player.start(0.0)
        x, u, us, err = np.zeros(model.f.shape[0]), np.zeros(3), [], 0.0
        for k in range(60):
            r = profile.setpoints_ul_s(k * 0.1) * UL
            y_ref = r
            if use:
                t, q = preview.parse(*player.preview_due(k * 0.1, 11, LINES), LINES)
                y_ref = preview.horizon_rows(t, q, k * 0.1, 0.1, 10, r)
            u = ctrl.step(x, y_ref, u)
            x = model.f @ x + model.g @ u
            us.append(u.copy())
            err += np.sum((model.h_ctrl @ x - profile.setpoints_ul_s((k + 1) * 0.1) * UL) ** 2)
        out[use] = (np.array(us), err)
    assert np.all(out[False][0][:30] == 0.0)           # without preview: nothing before 3 s
    assert np.all(out[True][0][25:30].max(axis=0) > 100.0)    # with: moves within 1 s before
    assert out[True][1] < 0.5 * out[False][1]
