"""fluigent_node as the installed executable (what scripts/fluigent.sh runs),
with the fake SDK on PYTHONPATH: safe pressure + fgt_close on SIGINT, SIGTERM
and an exception; immediate, explained exit without the SDK or an instrument;
the simulated-instrument smoke test."""

import signal
import subprocess

import pytest
from fluigent_probe import Probe
from fluigent_testing import fake_env, last_set_points, read_journal  # (conftest.py: sys.path)
from ros_harness import CONFIG, RosHarness, executable

LINES = ["line_1", "line_2", "line_3"]
EXE = ("microflu_fluigent_driver", "fluigent_node")
LINEUP = {"type": "LineUP", "serial": 1001, "pressure_channels": 3, "sensor_channels": 3}


def _start(tmp_path, config, *ros_args, env=None):
    log = open(tmp_path / "node.log", "w")
    cmd = [str(executable(*EXE)), "--ros-args", "-p", f"bench_file:={CONFIG / 'bench.yaml'}",
           "-p", "pressure_rate_max_pa_s:=10000000.0", *ros_args]
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                            env=env if env is not None else fake_env(config),
                            start_new_session=True)


def _log(tmp_path):
    return (tmp_path / "node.log").read_text()


def _wait_for_pressure(harness, journal, mbar, what):
    harness.spin_until(
        lambda: last_set_points(read_journal(journal)) == {0: mbar, 1: mbar, 2: mbar},
        timeout_s=30, what=what)


def _assert_safe_and_closed(journal, mbar_before):
    j = read_journal(journal)
    assert j[-1]["call"] == "fgt_close", j[-5:]
    tail = j[-4:-1]
    assert [(e["call"], e["value"]) for e in tail] == [("fgt_set_pressure", 0.0)] * 3
    # the pressure was up until the shutdown: the zeros are the shutdown's, not a watchdog's
    before = [e["value"] for e in j[:-4] if e["call"] == "fgt_set_pressure"][-3:]
    assert before == [mbar_before] * 3, j[-10:]


@pytest.mark.parametrize("sig, simulated", [(signal.SIGINT, False), (signal.SIGTERM, True)])
def test_signal_sets_the_safe_pressure_and_closes(tmp_path, sig, simulated):
    journal = tmp_path / "journal.jsonl"
    if simulated:  # a PC without hardware: the SDK is asked to simulate the instrument
        proc = _start(tmp_path, {"journal": str(journal)},
                      "-p", "simulated_instruments:=['LineUP:1234:0:3,3']")
    else:
        proc = _start(tmp_path, {"instruments": [LINEUP], "journal": str(journal)})
    try:
        with RosHarness() as h:
            probe = Probe(h, LINES)
            probe.command = [20e3, 20e3, 20e3]
            _wait_for_pressure(h, journal, 200.0, "20 kPa on every channel")
            h.spin_until(lambda: len(probe.flows) > 3, timeout_s=10, what="flows")
            proc.send_signal(sig)
            assert proc.wait(15) == 0, _log(tmp_path)
    finally:
        if proc.poll() is None:
            proc.kill()
    _assert_safe_and_closed(journal, 200.0)
    assert "shutdown: safe pressure 0 Pa set on channels ['0: OK', '1: OK', '2: OK']; " \
           "fgt_close: OK" in _log(tmp_path)
    if simulated:
        assert "LineUP SN 1234" in _log(tmp_path)


def test_exception_sets_the_safe_pressure_and_closes(tmp_path):
    journal = tmp_path / "journal.jsonl"
    faults = [{"at_s": 1.0, "after": "first_nonzero_set", "action": "raise",
               "function": "fgt_get_sensorValue", "message": "native call crashed"}]
    proc = _start(tmp_path, {"instruments": [LINEUP], "journal": str(journal),
                             "faults": faults})
    try:
        with RosHarness() as h:
            probe = Probe(h, LINES)
            probe.command = [30e3, 30e3, 30e3]
            h.spin_until(lambda: proc.poll() is not None, timeout_s=30, what="the crash")
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode not in (0, None)
    log = _log(tmp_path)
    assert "RuntimeError: fgt_get_sensorValue: native call crashed" in log
    assert "shutdown: safe pressure 0 Pa" in log
    _assert_safe_and_closed(journal, 300.0)


def test_without_the_sdk_it_exits_at_once_saying_how_to_install(tmp_path):
    env = fake_env({})
    env["PYTHONPATH"] = env["PYTHONPATH"].split(":", 1)[1]  # the fake off the path
    proc = _start(tmp_path, {}, env=env)
    assert proc.wait(30) == 2
    log = _log(tmp_path)
    assert "cannot start: the Fluigent SDK (Python package 'Fluigent.SDK') is not importable" \
        in log
    assert "pip install 'setuptools<81' fluigent_sdk-<version>.zip" in log
    assert "Traceback" not in log


def test_without_an_instrument_it_exits_saying_what_to_check(tmp_path):
    journal = tmp_path / "journal.jsonl"
    proc = _start(tmp_path, {"journal": str(journal)})
    assert proc.wait(30) == 2
    log = _log(tmp_path)
    assert "cannot start: no Fluigent instrument found" in log and "udev" in log
    assert "simulated_instruments" in log
    calls = [e["call"] for e in read_journal(journal)]
    assert calls[-1] == "fgt_close" and "fgt_set_pressure" not in calls
