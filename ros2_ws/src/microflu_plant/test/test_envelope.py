"""
The simulated regulators' range: absurd but finite commands are clamped to
the bench's hard limits (counted, said which), in-range ones pass bit for
bit, and the model integrates the clamped command.
"""

import numpy as np
import pytest
from microflu_plant.bench import load_bench
from microflu_plant.envelope import CommandEnvelope
from microflu_plant.full_model import FullModel
from microflu_plant.plant_core import plant_status
from microflu_plant.simulator import SimulatedBench
from pathlib import Path

BENCH = load_bench(Path(__file__).resolve().parents[4] / "config" / "bench.yaml")


def _envelope() -> CommandEnvelope:
    return CommandEnvelope(BENCH.limits.pressure_min_pa, BENCH.limits.pressure_max_pa)


def test_absurd_commands_are_clamped_to_the_bench_limits_and_counted():
    env = _envelope()
    assert (BENCH.limits.pressure_min_pa, BENCH.limits.pressure_max_pa) == (0.0, 150_000.0)
    out = env.apply(np.array([1e9, 4321.5, -1e6]))
    assert out.tolist() == [150_000.0, 4321.5, 0.0] and env.clamped
    assert env.clamped_commands == 1
    assert env.last_clamp == ("command [1e+09, 4321.5, -1e+06] Pa clamped to the regulators' "
                              "range [0, 150000] Pa")
    u = np.array([0.0, 150_000.0, 7777.777])          # the range ends are inside
    assert np.array_equal(env.apply(u), u) and not env.clamped
    assert env.clamped_commands == 1


def test_the_model_sees_the_clamped_command():
    """An absurd command and the range end drive the plant identically."""
    runs = []
    for u in ([1e9, -1e6, 5000.0], [150_000.0, 0.0, 5000.0]):
        sim = SimulatedBench(FullModel(BENCH), 0.0, 0)
        sim.advance(_envelope().apply(np.array(u)), 0.5)
        runs.append(sim.state.copy())
    assert np.array_equal(runs[0], runs[1]) and np.all(np.isfinite(runs[0]))


@pytest.mark.parametrize("lo, hi", [(0.0, 0.0), (1.0, -1.0), (0.0, float("inf"))])
def test_a_bad_range_is_refused(lo, hi):
    with pytest.raises(ValueError, match="the regulators' range needs finite p_min_pa < p_max_pa"):
        CommandEnvelope(lo, hi)


def test_clamps_make_the_plant_warn():
    level, message, values = plant_status("sim", 1.0, [0.0], 0, 0, 3, "command [1e9] Pa clamped")
    assert level == "WARN" and values["clamped_commands"] == 3
    assert message == ("3 commands clamped to the regulators' range "
                       "(last: command [1e9] Pa clamped)")
    assert plant_status("sim", 1.0, [0.0], 1, 2, 3, "x")[1] == (
        "1 malformed commands dropped; 3 commands clamped to the regulators' range (last: x); "
        "2 lockstep timeouts")
    assert plant_status("sim", 1.0, [0.0], 0, 0)[:2] == ("OK", "running")
