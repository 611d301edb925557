"""
Regulator pressure read-back noise (bench ``pressure_sensor.noise_std``):
an optional section, its own generator (the flow-noise draws never change),
and exact pressures when it is 0 or absent.
"""

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml
from microflu_plant.bench import BenchError, bench_from_dict, load_bench
from microflu_plant.full_model import FullModel
from microflu_plant.simulator import SimulatedBench

CONFIG = Path(__file__).resolve().parents[4] / "config"
GOOD = yaml.safe_load((CONFIG / "bench.yaml").read_text())
U = np.array([2.0e4, 1.0e4, 3.0e4])


def _without_section():
    data = copy.deepcopy(GOOD)
    data.pop("pressure_sensor", None)
    return data


def test_an_older_bench_file_without_the_section_loads_with_exact_pressures():
    bench = bench_from_dict(_without_section())
    assert bench.pressure_noise_std_pa == 0.0


def test_the_config_benches_carry_the_pressure_noise():
    for name in ("bench.yaml", "bench_perturbed.yaml"):
        assert load_bench(CONFIG / name).pressure_noise_std_pa == 50.0


@pytest.mark.parametrize("value, match", [
    (-1.0, r"'pressure_sensor.noise_std' must be >= 0, got -1.0"),
    ("loud", r"pressure_sensor.noise_std"),
])
def test_a_bad_pressure_noise_names_its_key(value, match):
    data = _without_section()
    data["pressure_sensor"] = {"noise_std": value}
    with pytest.raises(BenchError, match=match):
        bench_from_dict(data)


def _run(bench, seed, n=40, **kwargs):
    sim = SimulatedBench(FullModel(bench), 1.0e-10, seed, **kwargs)
    flows, pressures, truth = [], [], []
    for _ in range(n):
        sim.advance(U, 0.1)
        q, p = sim.measure()
        flows.append(q)
        pressures.append(p)
        truth.append(sim.model.regulator_pressures(sim.state))
    return np.array(flows), np.array(pressures), np.array(truth)


def test_flow_noise_draws_do_not_depend_on_the_pressure_noise():
    bench = bench_from_dict(_without_section())
    q0, p0, truth = _run(bench, seed=3)
    q1, p1, _ = _run(bench, seed=3, pressure_noise_std_pa=50.0)
    np.testing.assert_array_equal(q0, q1)          # same flow stream, bit for bit
    np.testing.assert_array_equal(p0, truth)       # 0: exact read-back
    assert not np.array_equal(p1, truth)


def test_pressure_noise_has_the_stated_spread_and_follows_the_seed():
    bench = bench_from_dict(_without_section())
    _, p, truth = _run(bench, seed=5, n=1500, pressure_noise_std_pa=50.0)
    err = p - truth
    assert err.std() == pytest.approx(50.0, rel=0.05)
    assert abs(err.mean()) < 5.0
    _, p_again, _ = _run(bench, seed=5, n=1500, pressure_noise_std_pa=50.0)
    np.testing.assert_array_equal(p, p_again)
    sim = SimulatedBench(FullModel(bench), 0.0, 5, pressure_noise_std_pa=50.0)
    sim.advance(U, 0.1)
    first = sim.measure()[1]
    sim.reset()
    sim.advance(U, 0.1)
    np.testing.assert_array_equal(sim.measure()[1], first)   # reset re-seeds both streams


def test_a_negative_pressure_noise_is_refused():
    bench = bench_from_dict(_without_section())
    with pytest.raises(ValueError, match="pressure_noise_std_pa must be >= 0, got -2.0"):
        SimulatedBench(FullModel(bench), 0.0, pressure_noise_std_pa=-2.0)
