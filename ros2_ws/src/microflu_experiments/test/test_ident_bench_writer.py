"""
The identified bench file: the fitted values in the bench schema,
reproduced exactly by load_bench + lumped_elements + SimplifiedModel, YAML
1.1-safe floats, comments, and the previous file's other sections kept.
"""

from pathlib import Path

import numpy as np
import pytest
import yaml

from microflu_common.checks import read_yaml
from microflu_experiments.identification.bench_writer import bench_yaml, identified_dict
from microflu_plant.bench import BenchWarning, load_bench
from microflu_plant.hydraulics import lumped_elements
from microflu_plant.simplified_model import SimplifiedModel

CONFIG = Path(__file__).resolve().parents[4] / "config"
REGS = [[0.1, 0.003], [0.2], [0.3, 0.02, 0.0005]]


@pytest.mark.parametrize("name", ["bench.yaml", "bench_perturbed.yaml"])
def test_fitted_resistances_and_regulators_come_back_exactly(tmp_path, name):
    prev = read_yaml(CONFIG / name, "bench")
    lb = lumped_elements(load_bench(CONFIG / name))
    r_line = np.array(lb.r_total) * np.array([1.17, 0.91, 1.003])
    r_out = lb.r_out * 0.93
    doc = identified_dict(prev, REGS, r_line, r_out)
    path = tmp_path / "b.yaml"
    path.write_text(bench_yaml(doc, ["header"], {}))
    bench = load_bench(path)
    new = lumped_elements(bench)
    np.testing.assert_allclose(new.r_total, r_line, rtol=1e-12)
    assert new.r_out == pytest.approx(r_out, rel=1e-12)
    assert [list(c) for c in bench.regulators] == REGS
    model = SimplifiedModel(bench)
    assert model.n_states == 3 + 2 + 2 + 1 + 3
    # time constants I/R of each line are the previous file's
    np.testing.assert_allclose(np.array(new.l_total) / new.r_total,
                               np.array(lb.l_total) / lb.r_total, rtol=1e-12)
    # what the data cannot see is the previous file's
    old = load_bench(CONFIG / name)
    assert bench.fluid == old.fluid and bench.air == old.air and bench.limits == old.limits
    assert [ln.radius_m for ln in bench.lines] == [ln.radius_m for ln in old.lines]


def test_yaml_is_1_1_safe_commented_and_drops_tuning(tmp_path):
    prev = read_yaml(CONFIG / "bench.yaml", "bench")
    prev["controller"] = {"horizon": 10}
    lb = lumped_elements(load_bench(CONFIG / "bench.yaml"))
    with pytest.warns(BenchWarning, match="section 'controller' is tuning"):
        doc = identified_dict(prev, REGS, lb.r_total, lb.r_out)
    assert "controller" not in doc
    text = bench_yaml(doc, ["made by a test", ""], {"regulators[1]": "line_2: fitted",
                                                    "chip.outlet": "outlet note",
                                                    "lines[0]": "first line"})
    assert text.startswith("# made by a test\n#\n")
    assert "bulk_modulus: 2.5e+9" in text
    assert "- [0.2]  # line_2: fitted" in text
    assert "outlet: {height: 1.0e-4, width: 4.0e-4, length: 0.005}  # outlet note" in text
    back = yaml.safe_load(text)
    assert back == doc
    for v in back["fluid"].values():
        assert isinstance(v, float)
