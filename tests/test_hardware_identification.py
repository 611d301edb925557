"""The rig's identification experiment on the fake SDK, as a lab runs it:
``scripts/hardware_graph.sh --identification`` starts fluigent_node, the
recorder and the excitation node node by node (wall clock, like the rig),
the excitation plays a cut-down schedule of steps and PRBS open loop and
exits, the script stops the graph (driver to the safe pressure, recorder
last) and fits the bag with identify_fit.  The fake's channels are backed
by the project's plant model on config/bench.yaml, so the fit must find the
bench's lumped resistances and a model that explains the held-out data.  The
regulator coefficients are not compared with the bench's: on the wall clock
the driver applies each command when it arrives (milliseconds late, tens of
milliseconds on a loaded machine), and the fit rightly absorbs that delay
into the regulator (seen: 3rd order, c1 0.44 s against 0.35 s, at load 14)."""

import re
import subprocess

import pytest
from fluigent_testing import fake_env, read_journal  # the fake SDK (conftest.py: sys.path)
from microflu_plant.bench import load_bench
from microflu_plant.hydraulics import lumped_elements
from ros_harness import CONFIG, ROOT

SCRIPT = ROOT / "scripts" / "hardware_graph.sh"
#: a schedule of ~26 s: two step levels held 4 s, one cycle, 14 s of PRBS
SHORT_SCHEDULE = ("-p step_levels_pa:=[0.0,60000.0,120000.0] -p hold_s:=4.0 "
                  "-p step_cycles:=1 -p operating_points_pa:=[60000.0] "
                  "-p prbs_duration_s:=14.0")


def _fake_rig_env(journal):
    env = fake_env({
        "instruments": [{"type": "LineUP", "serial": 1001, "pressure_channels": 3,
                         "sensor_channels": 3, "pressure_max_mbar": 2000.0}],
        "plant": {"bench_file": str(CONFIG / "bench.yaml"), "noise_std_m3_s": 1.0e-10,
                  "seed": 0},
        "journal": str(journal)})
    env["EXCITATION_ARGS"] = SHORT_SCHEDULE
    return env


@pytest.mark.slow  # ~40 s: the schedule runs on the wall clock, as on the rig
def test_identification_on_the_fake_rig_ends_with_a_fitted_bench(tmp_path):
    run_dir, journal = tmp_path / "run", tmp_path / "journal.jsonl"
    with open(tmp_path / "graph.log", "w") as log:
        proc = subprocess.run(["bash", str(SCRIPT), "--identification", "--run-dir",
                               str(run_dir)], stdout=log, stderr=subprocess.STDOUT,
                              env=_fake_rig_env(journal), timeout=240,
                              start_new_session=True)
    out = (tmp_path / "graph.log").read_text()
    assert proc.returncode == 0, out[-4000:]
    assert "Traceback" not in out, out[max(out.find("Traceback") - 500, 0):][:6000]
    # the excitation ended the run; driver stopped before the recorder
    assert out.index("excitation done; stopping the graph") < out.index("stopping fluigent") \
        < out.index("stopping recorder")
    # the rig saw the steps (mbar on the SDK side), then the safe pressure and fgt_close
    j = read_journal(journal)
    sent = [e["value"] for e in j if e["call"] == "fgt_set_pressure"]
    assert max(sent) == pytest.approx(1200.0, abs=1.0) and max(sent) <= 1500.0
    assert j[-1]["call"] == "fgt_close"
    # the fit wrote a bench that loads, with the bench's orders and resistances
    fitted = run_dir / "identified" / "bench_identified.yaml"
    assert fitted.exists(), out[-3000:]
    assert (run_dir / "identified" / "identification_report.md").exists()
    truth, found = load_bench(CONFIG / "bench.yaml"), load_bench(fitted)
    r_true, r_found = lumped_elements(truth), lumped_elements(found)
    for a, b in zip(r_found.r_total + (r_found.r_out,), r_true.r_total + (r_true.r_out,)):
        assert a == pytest.approx(b, rel=0.02)
    report = (run_dir / "identified" / "identification_report.md").read_text()
    fits = re.findall(r"^\| line_\d\.(?:pressure|flow) \| ([\d.]+) \|$", report, re.M)
    assert len(fits) == 6 and min(map(float, fits)) >= 90.0, fits
