"""
fit_bags end to end on simulated "rigs" (the full plant of a perturbed
bench, its sensor noise, an excitation bag), against the rig's true values:
the issue's acceptance (regulators within 5 % or the right order with a
validation fit >= 95 %, lumped resistances within 2 %, validation fit >= 95 %
on every channel), the written bench file, report and figure, and the
identify_fit command.
"""

import copy
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from microflu_common.checks import read_yaml
from microflu_experiments.identification import IdentificationError, fit_bags
from microflu_experiments.identification.cli import main
from microflu_experiments.identification.regulator import nrmse_fit
from microflu_experiments.identification.simulate import random_step_commands, \
    simulate_excitation
from microflu_plant.bench import bench_from_dict, load_bench
from microflu_plant.hydraulics import lumped_elements
from microflu_plant.simplified_model import SimplifiedModel

CONFIG = Path(__file__).resolve().parents[4] / "config"
NOMINAL = CONFIG / "bench.yaml"
DT = 0.1


def from_poles(poles):
    """``[c1..cn]`` of ``prod (1 - s / p)`` (unit DC gain)."""
    den = np.real(np.polynomial.polynomial.polyfromroots(poles))
    return [float(c) for c in (den / den[0])[1:]]


def pair(wn, zeta):
    return [complex(-zeta * wn, s * wn * np.sqrt(1 - zeta**2)) for s in (1, -1)]


def rig(regs=None, length=None, viscosity=1.0):
    doc = copy.deepcopy(read_yaml(NOMINAL, "bench"))
    for i, c in (regs or {}).items():
        doc["regulators"][i] = c
    for i, f in (length or {}).items():
        doc["lines"][i]["length"] *= f
    doc["fluid"]["viscosity"] *= viscosity
    return bench_from_dict(doc, "rig")


RIGS = {
    "faster_underdamped_longer_tube": lambda: rig({0: from_poles([-15] + pair(30, 0.25))},
                                                  {0: 1.2}),
    "slower_overdamped_shorter_tube": lambda: rig(
        {1: from_poles([-1.5, -4.0]), 2: from_poles([-2, -3, -8])}, {2: 0.85}),
    "other_orders": lambda: rig({0: from_poles([-6.0]), 1: from_poles([-6, -12, -25])},
                                {1: 1.1}),
    "viscosity_plus_10": lambda: rig(viscosity=1.1),
    "viscosity_minus_10": lambda: rig({2: from_poles([-8] + pair(15.2, 0.39))}, {1: 1.1},
                                      viscosity=0.9),
}


def excite(bench, path, n=3000, seed=11):
    u = random_step_commands(bench, n, DT, seed)
    simulate_excitation(bench, u, DT, seed + 1, path)
    return path


def check_acceptance(res, truth):
    for i, reg in enumerate(res.regulators):
        true = truth.regulators[i]
        assert reg.order == len(true), (i, reg.order, true)
        close = np.allclose(reg.coefficients, true, rtol=0.05)
        assert close or reg.validation_fit_pct[reg.order] >= 95.0
    lb = lumped_elements(truth)
    np.testing.assert_allclose(res.hydraulics.r_line, lb.r_total, rtol=0.02)
    assert res.hydraulics.r_out == pytest.approx(lb.r_out, rel=0.02)
    assert min(res.validation_fit_pct.values()) >= 95.0, res.validation_fit_pct


@pytest.mark.slow
@pytest.mark.parametrize("name", list(RIGS))
def test_acceptance_on_perturbed_rigs(tmp_path, name):
    truth = RIGS[name]()
    assert truth.pressure_noise_std_pa > 0 and truth.flowmeter_noise_std_m3_s > 0
    check_acceptance(fit_bags([excite(truth, tmp_path / "bag")], NOMINAL), truth)


def test_rig_fit_writes_a_bench_that_reproduces_its_validation(tmp_path):
    truth = RIGS["faster_underdamped_longer_tube"]()
    res = fit_bags([excite(truth, tmp_path / "bag", n=2000)], NOMINAL)
    check_acceptance(res, truth)
    paths = res.write(tmp_path / "out", NOMINAL)
    bench = load_bench(paths["bench"])
    lb = lumped_elements(bench)
    np.testing.assert_allclose(lb.r_total, res.hydraulics.r_line, rtol=1e-12)
    assert [list(c) for c in bench.regulators] == [list(r.coefficients)
                                                   for r in res.regulators]
    # the validation is that of the written file: simulate it independently
    model = SimplifiedModel(bench)
    disc = model.discretize(DT)
    s = res.series[0]
    from microflu_experiments.identification.data import load_record
    rec = load_record(tmp_path / "bag", bench.line_names)
    x = model.steady_state(rec.p[0])
    flows = []
    for k in range(len(rec)):
        flows.append(model.h_ctrl @ x)
        x = disc.f @ x + disc.g @ rec.u[k]
    split = len(rec) - len(s.t)
    q_sim = np.array(flows)[split:]
    for i, name in enumerate(bench.line_names):
        assert nrmse_fit(rec.q[split:, i], q_sim[:, i]) == pytest.approx(
            res.validation_fit_pct[f"{name}.flow"], abs=1e-9)
    text = paths["report"].read_text()
    assert "| line_1 | 3: [0.35, 0.035, 0.001] | 3: [" in text
    assert "| outlet |" in text and "not identifiable" in text
    # the residuals show the rig's sensor noise (0.1 uL/s, 50 Pa)
    flow_noise, p_noise = re.search(r"flow ([\d.]+) uL/s \(file 0.1\), regulator pressures "
                                    r"([\d.]+), ", text).groups()
    assert float(flow_noise) == pytest.approx(0.1, rel=0.1)
    assert float(p_noise) == pytest.approx(50.0, rel=0.1)
    assert paths["figure"].stat().st_size > 10_000
    head = paths["bench"].read_text().splitlines()[0]
    assert head.startswith("# Identified bench: written by identify_fit on ")


def test_identify_fit_command(tmp_path, capsys):
    truth = RIGS["other_orders"]()
    bag = excite(truth, tmp_path / "bag", n=1500)
    out = tmp_path / "ident"
    assert main([str(bag), "--bench", str(NOMINAL), "--out", str(out),
                 "--validation-fraction", "0.25"]) == 0
    printed = capsys.readouterr().out
    assert "line_1: regulator order 1" in printed and "validation fit:" in printed
    assert sorted(p.name for p in out.iterdir()) == [
        "bench_identified.yaml", "identification_report.md", "validation.png"]
    doc = yaml.safe_load((out / "bench_identified.yaml").read_text())
    assert [len(c) for c in doc["regulators"]] == [1, 3, 3]
    bench = load_bench(out / "bench_identified.yaml")
    assert SimplifiedModel(bench).n_states == 3 + 2 + 1 + 3 + 3
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".ident.")]


def test_commands_out_of_phase_with_the_measurements(tmp_path):
    """
    On a rig the excitation's timer is not in phase with the driver's:
    commands take over 40 ms after a measurement.  The sub-sample input grid
    places them right; the whole-sample alignment of lockstep would not.
    """
    from microflu_experiments.identification.data import load_record
    from microflu_experiments.identification.fit import fit_records
    truth = RIGS["faster_underdamped_longer_tube"]()
    u = random_step_commands(truth, 2000, DT, 21)
    simulate_excitation(truth, u, DT, 22, tmp_path / "bag", command_phase_s=0.04)
    rec = load_record(tmp_path / "bag", truth.line_names)
    assert rec.substeps == 10
    res = fit_records([rec], NOMINAL)
    check_acceptance(res, truth)
    for reg, true in zip(res.regulators, truth.regulators):
        np.testing.assert_allclose(reg.coefficients, true, rtol=0.02)
    rec.u_sub, rec.substeps = rec.u, 1
    naive = fit_records([rec], NOMINAL)
    c1_err = abs(naive.regulators[0].coefficients[0] / truth.regulators[0][0] - 1)
    assert c1_err > 0.2


def test_several_bags_fit_together_and_must_share_a_rate(tmp_path):
    truth = RIGS["viscosity_plus_10"]()
    bags = [excite(truth, tmp_path / f"bag{k}", n=900, seed=30 + 2 * k) for k in range(2)]
    res = fit_bags(bags, NOMINAL)
    assert res.n_samples == 1800 and res.sources == [str(b) for b in bags]
    check_acceptance(res, truth)
    assert len(res.series) == 2
    u = random_step_commands(truth, 900, 0.05, 40)
    simulate_excitation(truth, u, 0.05, 41, tmp_path / "fast")
    with pytest.raises(IdentificationError, match=r"different sample periods \[0.1, 0.05"):
        fit_bags([bags[0], tmp_path / "fast"], NOMINAL)


def test_write_refuses_a_previous_bench_of_other_lines(tmp_path):
    truth = RIGS["viscosity_plus_10"]()
    res = fit_bags([excite(truth, tmp_path / "bag", n=600)], NOMINAL)
    doc = read_yaml(NOMINAL, "bench")
    doc["lines"][2]["name"] = "oil"
    other = tmp_path / "other.yaml"
    other.write_text(yaml.safe_dump(doc))
    with pytest.raises(IdentificationError, match=r"lines \['line_1', 'line_2', 'oil'\], but "
                       r"the fit is of lines \['line_1', 'line_2', 'line_3'\]"):
        res.write(tmp_path / "out", other)
    assert not (tmp_path / "out").exists()


def test_the_previous_bench_as_path_mapping_or_bench(tmp_path):
    truth = RIGS["viscosity_minus_10"]()
    bag = excite(truth, tmp_path / "bag", n=600)
    by_path = fit_bags([bag], NOMINAL)
    by_bench = fit_bags([bag], load_bench(NOMINAL))
    by_dict = fit_bags([bag], read_yaml(NOMINAL, "bench"))
    assert by_bench.hydraulics.r_line == by_path.hydraulics.r_line
    assert by_dict.regulators[2].coefficients == by_path.regulators[2].coefficients
    assert by_dict.previous_source == "<dict>"
    with pytest.raises(IdentificationError, match="has no file to read: pass its path"):
        fit_bags([bag], bench_from_dict(read_yaml(NOMINAL, "bench"), "made in memory"))
    with pytest.raises(IdentificationError, match="missing key 'fluid.viscosity'"):
        doc = read_yaml(NOMINAL, "bench")
        del doc["fluid"]["viscosity"]
        fit_bags([bag], doc)
