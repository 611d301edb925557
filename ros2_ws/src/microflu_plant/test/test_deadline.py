"""
Sampling on absolute deadlines (plant wall mode, driver polling), with a
fake clock: the step times stay on the grid t0 + k T whatever each step and
each wake-up costs; a loop over a period late skips, it does not burst.
"""

import numpy as np
import pytest

from microflu_plant.plant_core import DeadlineClock, DeadlineLoop

T = 0.1


class FakeTime:
    """
    A monotonic clock that sleeps exactly, plus a wake-up lateness, and
    charges each step its cost.
    """

    def __init__(self, rng, late_s=0.002, cost_s=0.004):
        self.t, self.rng, self.late_s, self.cost_s = 100.0, rng, late_s, cost_s

    def clock(self):
        return self.t

    def sleep(self, s):
        self.t += s + self.rng.uniform(0.0, self.late_s)


def run(loop_steps, fake, step_cost=None):
    taken = []

    def step():
        taken.append(fake.t)
        fake.t += fake.cost_s if step_cost is None else step_cost(len(taken))
        if len(taken) == loop_steps:
            loop.stop()

    loop = DeadlineLoop(T, step, clock=fake.clock, sleep=fake.sleep)
    loop.run()
    return loop, np.array(taken)


@pytest.mark.parametrize("seed", range(3))
def test_steps_stay_on_the_grid_however_long_each_takes(seed):
    fake = FakeTime(np.random.default_rng(seed))
    loop, taken = run(500, fake)
    grid = 100.0 + T * np.arange(1, 501)
    lateness = taken - grid
    assert np.all(lateness >= 0) and lateness.max() <= fake.late_s + 1e-9
    # a relative sleep of T after each step would have drifted by 500 x (cost + lateness)
    assert taken[-1] - taken[0] == pytest.approx(499 * T, abs=fake.late_s)
    assert loop.samples == 500 and loop.deadlines.missed == 0


def test_a_long_step_skips_the_missed_deadlines_and_stays_on_the_grid():
    fake = FakeTime(np.random.default_rng(5), late_s=0.0)
    loop, taken = run(10, fake, step_cost=lambda k: 0.35 if k == 3 else 0.001)
    k = np.round((taken - 100.0) / T).astype(int)
    assert k.tolist() == [1, 2, 3, 7, 8, 9, 10, 11, 12, 13]   # 4, 5, 6 missed, no burst
    np.testing.assert_allclose(taken, 100.0 + T * k, atol=1e-9)
    assert loop.deadlines.missed == 3


def test_an_exception_stops_the_loop_and_is_reported():
    fake = FakeTime(np.random.default_rng(0))
    seen = []

    def step():
        raise RuntimeError("publisher gone")

    loop = DeadlineLoop(T, step, clock=fake.clock, sleep=fake.sleep, on_error=seen.append)
    loop.run()
    assert isinstance(loop.error, RuntimeError) and seen == [loop.error]
    assert not loop.running and loop.samples == 0


def test_the_thread_runs_and_stops():
    import threading
    done = threading.Event()
    loop = DeadlineLoop(0.01, done.set, name="t")
    loop.start()
    assert done.wait(5.0)
    loop.stop()
    assert not loop._thread.is_alive()


@pytest.mark.parametrize("period", [0.0, -1.0, float("inf"), float("nan"), "0.1"])
def test_bad_period_is_refused(period):
    with pytest.raises(ValueError, match=r"period_s must be a finite number > 0 \(s\)"):
        DeadlineClock(period, 0.0)
