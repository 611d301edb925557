"""
The excitation schedule (microflu_experiments.excitation): bounds, rate
limit, holds long enough to settle, uncorrelated lines, seeds, refusals.
"""

import numpy as np
import pytest
from microflu_experiments.excitation import (ExcitationDesign, PAPER_LEVELS_PA,
                                             design_schedule)

T = 0.1


def _design(**kw):
    base = dict(n_lines=3, sample_time_s=T)
    base.update(kw)
    return ExcitationDesign(**base)


@pytest.fixture(scope="module")
def default_schedule():
    return design_schedule(_design())


@pytest.fixture(scope="module")
def two_sample_prbs():
    return design_schedule(_design(prbs_switch_s=0.2))


def test_every_command_within_the_bounds_and_the_rate_limit(default_schedule):
    d = _design()
    u = default_schedule.commands_pa
    assert u.min() >= d.pressure_min_pa and u.max() <= d.pressure_max_pa
    moves = np.abs(np.diff(np.vstack([np.full(3, d.safe_pressure_pa), u]), axis=0))
    assert moves.max() <= d.pressure_rate_max_pa_s * T * (1 + 1e-12)
    # the paper's range is used, on every line
    np.testing.assert_array_equal(u.min(axis=0), 0.0)
    np.testing.assert_array_equal(u.max(axis=0), 140.0e3)   # below the limit: not saturated


def test_ends_at_the_safe_pressure_after_a_hold(default_schedule):
    d = _design()
    end = next(p for p in default_schedule.phases if p.name == "end")
    tail = default_schedule.commands_pa[-int(d.hold_s / T):]
    np.testing.assert_array_equal(tail, d.safe_pressure_pa)
    assert end.stop == default_schedule.n_samples
    assert default_schedule.duration_s == pytest.approx((default_schedule.n_samples - 1) * T)
    np.testing.assert_array_equal(default_schedule.command_at(1e9), d.safe_pressure_pa)


def _holds(u, phase):
    """(length in samples, level) of each run of equal commands in ``phase``."""
    seg = u[phase.start:phase.stop]
    change = np.flatnonzero(np.diff(seg) != 0) + 1
    edges = np.concatenate([[0], change, [len(seg)]])
    return [(b - a, seg[a]) for a, b in zip(edges[:-1], edges[1:])]


def test_every_step_level_is_reached_and_held_for_hold_s(default_schedule):
    d = _design()
    steps = next(p for p in default_schedule.phases if p.name == "steps")
    for line in range(3):
        holds = _holds(default_schedule.commands_pa[:, line], steps)
        levels = [level for n, level in holds if n >= round(d.hold_s / T)]
        # each level visited step_cycles times (a repeat merges two holds)
        assert set(levels) == set(PAPER_LEVELS_PA)
        assert len(levels) >= len(PAPER_LEVELS_PA) * d.step_cycles - 3


def test_lines_are_uncorrelated_in_the_prbs_phase_and_switch_at_the_interval(
        default_schedule, two_sample_prbs):
    for schedule, switch in ((default_schedule, 1), (two_sample_prbs, 2)):
        prbs = next(p for p in schedule.phases if p.name == "prbs")
        seg = schedule.targets_pa[prbs.start:prbs.stop]
        n = int(20.0 / T)
        for block in (seg[:n], seg[n:2 * n]):
            centred = block - block.mean(axis=0)
            corr = np.corrcoef(centred.T)
            assert np.max(np.abs(corr[np.triu_indices(3, 1)])) < 0.35
            switches = np.flatnonzero(np.diff(block[:, 0]) != 0) + 1
            assert np.all(switches % switch == 0)
        np.testing.assert_allclose(np.unique(seg[:n]), [30.0e3, 50.0e3])
        np.testing.assert_allclose(np.unique(seg[n:]), [90.0e3, 110.0e3])
    # with a 2-sample interval the rate limit still lets the commands reach both levels;
    # with one sample it shapes the swing (10 kPa per sample) and stays within them
    prbs = two_sample_prbs.phases[1]
    u = two_sample_prbs.commands_pa[prbs.start + 20:prbs.start + 200]   # after the ramp in
    assert u.min() == 30.0e3 and u.max() == 50.0e3
    prbs = default_schedule.phases[1]
    u = default_schedule.commands_pa[prbs.start + 20:prbs.start + 200]
    assert u.min() >= 30.0e3 and u.max() <= 50.0e3 and len(np.unique(u)) == 3


def test_step_levels_of_the_lines_are_independent(default_schedule):
    steps = next(p for p in default_schedule.phases if p.name == "steps")
    u = default_schedule.targets_pa[steps.start:steps.stop]
    assert not np.array_equal(u[:, 0], u[:, 1]) and not np.array_equal(u[:, 1], u[:, 2])
    # the steady map needs combinations: the (line 1, line 2) level pairs span the grid
    assert len({(a, b) for a, b in u[:, :2]}) >= 8


def test_the_same_seed_gives_the_same_schedule_another_seed_another():
    a = design_schedule(_design(seed=4)).commands_pa
    np.testing.assert_array_equal(a, design_schedule(_design(seed=4)).commands_pa)
    assert not np.array_equal(a, design_schedule(_design(seed=5)).commands_pa)


def test_one_at_a_time_moves_a_single_line_and_holds_the_others_low():
    d = _design(mode="one_at_a_time", step_cycles=1, prbs_duration_s=4.0)
    s = design_schedule(d)
    steps, prbs = s.phases[:2]
    # at every sample at most one line is off its resting value
    off = s.targets_pa[steps.start:steps.stop] != d.pressure_min_pa
    assert off.sum(axis=1).max() == 1
    seg = s.targets_pa[prbs.start:prbs.stop]
    for op_block in np.split(seg, len(d.operating_points_pa)):
        rest = np.median(op_block)
        assert (op_block != rest).sum(axis=1).max() == 1
    steps = s.targets_pa[s.phases[0].start:s.phases[0].stop]
    third = len(steps) // 3
    np.testing.assert_array_equal(steps[:third, 1:], d.pressure_min_pa)
    assert len(np.unique(steps[:third, 0])) == len(PAPER_LEVELS_PA)
    assert s.n_samples > design_schedule(_design(step_cycles=1, prbs_duration_s=4.0)).n_samples


def test_a_narrow_bench_range_bounds_the_commands():
    d = _design(pressure_max_pa=60.0e3, step_levels_pa=(0.0, 20.0e3, 60.0e3),
                operating_points_pa=(30.0e3,), pressure_rate_max_pa_s=20.0e3)
    s = design_schedule(d)
    assert s.commands_pa.max() == 60.0e3
    assert np.abs(np.diff(s.commands_pa, axis=0)).max() <= 2.0e3 * (1 + 1e-12)
    # holds last the ramp at the slower rate plus hold_s: 60 kPa / 20 kPa/s + 3 s
    steps = s.phases[0]
    assert (steps.stop - steps.start) == 3 * 2 * 60


@pytest.mark.parametrize("kw, match", [
    (dict(step_levels_pa=(0.0, 200.0e3)), r"step_levels_pa \[200000.0\] lie outside the "
                                          r"pressure bounds \[0, 150000\] Pa"),
    (dict(step_levels_pa=(5.0e3, 5.0e3)), "step_levels_pa needs at least two distinct"),
    (dict(operating_points_pa=(145.0e3,)), r"operating_points_pa \[145000.0\] \+- "
                                           "prbs_amplitude_pa 10000 leave"),
    (dict(prbs_switch_s=0.15), r"prbs_switch_s \(0.15 s\) must be a whole number of samples"),
    (dict(mode="sideways"), "mode must be one of"),
    (dict(hold_s=0.0), "hold_s must be at least one sample"),
    (dict(pressure_rate_max_pa_s=0.0), "pressure_rate_max_pa_s must be a finite number > 0"),
    (dict(pressure_min_pa=10.0, pressure_max_pa=5.0), "must be below pressure_max_pa"),
    (dict(safe_pressure_pa=-1.0), r"safe_pressure_pa \(-1\) must lie within"),
    (dict(step_cycles=0), "step_cycles must be an integer >= 1"),
    (dict(seed=-3), "seed must be an integer >= 0"),
    (dict(n_lines=0), "n_lines must be an integer >= 1"),
])
def test_bad_designs_are_refused_with_the_reason(kw, match):
    with pytest.raises(ValueError, match=match):
        _design(**kw)


def test_no_operating_points_means_no_prbs_phase():
    s = design_schedule(_design(operating_points_pa=()))
    assert [p.name for p in s.phases] == ["steps", "end"]
    assert s.phase_at(0.0) == "steps" and s.phase_at(1e9) == "end"
