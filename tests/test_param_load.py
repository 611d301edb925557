"""scripts/param_load.sh: an all-or-nothing ``ros2 param load`` on a running node."""

import subprocess

from ros_harness import CONFIG, ROOT, RosHarness

from microflu_mpc.mpc_node import MPCNode


def _load(h: RosHarness, fqn: str, path) -> subprocess.CompletedProcess:
    proc = subprocess.Popen([str(ROOT / "scripts" / "param_load.sh"), fqn, str(path),
                             "--timeout", "5"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    h.spin_until(lambda: proc.poll() is not None, 60.0, "param_load to finish")
    out, err = proc.communicate()
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def test_a_file_is_set_whole_or_not_at_all(tmp_path):
    with RosHarness() as h:
        mpc = h.add(MPCNode, parameters={"bench_file": str(CONFIG / "bench.yaml")})
        before = {n: mpc.get_parameter(n).value for n in ("alpha", "horizon",
                                                           "pressure_max_pa")}
        bad = tmp_path / "bad.yaml"
        bad.write_text("/**:\n  ros__parameters:\n    alpha: 2.0e-07\n"
                       "    horizon: 12\n    pressure_max_pa: 99999999\n    horizn: 3\n")
        res = _load(h, "/mpc", bad)
        assert res.returncode == 1, res.stdout + res.stderr
        assert "nothing set on /mpc" in res.stderr and "pressure_max_pa" in res.stderr
        assert "'horizn': the node has no such parameter (did you mean 'horizon'" in res.stderr
        assert {n: mpc.get_parameter(n).value for n in before} == before

        good = tmp_path / "good.yaml"
        good.write_text("/mpc:\n  ros__parameters:\n    alpha: 2.0e-07\n    horizon: 12\n"
                        "    pressure_max_pa: 140000\n    flow_max_ul_s: [.inf, .inf, 1.0e+2]\n")
        res = _load(h, "/mpc", good)
        assert res.returncode == 0, res.stdout + res.stderr
        assert "set 4 parameters on /mpc atomically" in res.stdout
        assert mpc.get_parameter("alpha").value == 2.0e-7
        assert mpc.get_parameter("pressure_max_pa").value == 140000.0
        assert list(mpc.get_parameter("flow_max_ul_s").value)[2] == 100.0


def test_a_missing_node_or_file_is_reported(tmp_path):
    with RosHarness() as h:
        res = _load(h, "/nobody", CONFIG / "mpc.yaml")
        assert res.returncode == 1 and "no parameter services for /nobody" in res.stderr
        res = _load(h, "/mpc", tmp_path / "missing.yaml")
        assert res.returncode == 1 and "cannot read params file" in res.stderr
