"""RealTimePacer: the wall-clock schedule of a paced simulation."""

import pytest
from microflu_plant.simulator import RealTimePacer


@pytest.mark.parametrize("factor", [0.5, 1.0, 4.0])
def test_each_sample_is_due_at_its_scaled_wall_time(factor):
    pacer = RealTimePacer(factor, period_s=0.1)
    pacer.start(sim_s=0.0, wall_s=100.0)
    for k in range(1, 20):
        t = 0.1 * k
        assert not pacer.due(t, 100.0 + t / factor - 1e-6)
        assert pacer.due(t, 100.0 + t / factor)
    assert pacer.reanchors == 0


def test_zero_factor_never_waits_and_needs_no_start():
    pacer = RealTimePacer(0.0, period_s=0.1)
    assert all(pacer.due(0.1 * k, 0.0) for k in range(100))


def test_a_late_step_reanchors_instead_of_bursting():
    pacer = RealTimePacer(1.0, period_s=0.1)
    pacer.start(0.0, 0.0)
    assert pacer.due(0.1, 0.1)
    assert pacer.due(0.2, 1.0)            # 0.8 s late: taken, and re-anchored
    assert pacer.reanchors == 1
    assert not pacer.due(0.3, 1.05)       # no catch-up: 0.3 is due at 1.1 now
    assert pacer.due(0.3, 1.1)


def test_slightly_late_steps_catch_up_without_reanchoring():
    pacer = RealTimePacer(1.0, period_s=0.1)
    pacer.start(0.0, 0.0)
    assert pacer.due(0.1, 0.15)           # half a period late: keeps the schedule
    assert pacer.due(0.2, 0.2)
    assert pacer.reanchors == 0


def test_changing_the_factor_reanchors_at_the_present():
    pacer = RealTimePacer(1.0, period_s=0.1)
    pacer.start(0.0, 0.0)
    pacer.set_factor(10.0, sim_s=1.0, wall_s=1.0)
    assert not pacer.due(1.1, 1.009)
    assert pacer.due(1.1, 1.01)


@pytest.mark.parametrize("factor", [-1.0, float("nan"), float("inf")])
def test_bad_factor_is_refused_with_the_rule(factor):
    with pytest.raises(ValueError, match=r"finite number >= 0 \(0 = as fast as possible"):
        RealTimePacer(factor, period_s=0.1)
    pacer = RealTimePacer(1.0, period_s=0.1)
    with pytest.raises(ValueError, match="finite number >= 0"):
        pacer.set_factor(factor, 0.0, 0.0)
    assert pacer.factor == 1.0


def test_bad_period_and_missing_start_are_refused():
    with pytest.raises(ValueError, match=r"period_s must be a finite number > 0, got 0"):
        RealTimePacer(1.0, period_s=0.0)
    with pytest.raises(ValueError, match=r"start\(\) must be called"):
        RealTimePacer(1.0, period_s=0.1).due(0.1, 0.0)


def test_seconds_until_is_the_wait_to_the_due_time():
    pacer = RealTimePacer(2.0, period_s=0.1)
    pacer.start(1.0, 50.0)
    assert pacer.seconds_until(1.2, 50.0) == pytest.approx(0.1)
    assert pacer.seconds_until(1.2, 50.3) == 0.0
    assert RealTimePacer(0.0, period_s=0.1).seconds_until(5.0, 0.0) == 0.0
    with pytest.raises(ValueError, match=r"start\(\) must be called before seconds_until"):
        RealTimePacer(1.0, period_s=0.1).seconds_until(0.1, 0.0)
