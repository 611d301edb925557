"""Two packages copied alone into a new colcon workspace build and run.

microflu_common and microflu_plant are copied (nothing else of the
repository), built with ``colcon build`` (a plain install, no symlinks), and
the installed ``plant_node`` starts on the bench file it finds through
``ament_index`` in its own ``share/microflu_plant/config``.
"""

import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("microflu_common", "microflu_plant")


def _clean_env() -> dict:
    """This shell's environment without the repository's workspace on any path."""
    env = dict(os.environ)
    for key in ("PYTHONPATH", "AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH", "COLCON_PREFIX_PATH",
                "PATH", "LD_LIBRARY_PATH"):
        if key in env:
            env[key] = os.pathsep.join(p for p in env[key].split(os.pathsep)
                                       if p and "/ros2_ws/" not in p)
    return env


@pytest.mark.slow
def test_two_packages_build_and_run_in_a_fresh_workspace(tmp_path):
    src = tmp_path / "ws" / "src"
    for pkg in PACKAGES:
        shutil.copytree(ROOT / "ros2_ws" / "src" / pkg, src / pkg, symlinks=True,
                        ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    env = _clean_env()
    build = subprocess.run(["colcon", "build", "--event-handlers", "console_direct-"],
                           cwd=tmp_path / "ws", env=env, capture_output=True, text=True,
                           timeout=600)
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    share = tmp_path / "ws" / "install" / "microflu_plant" / "share" / "microflu_plant"
    bench = share / "config" / "bench.yaml"
    assert bench.is_file() and not bench.is_symlink()
    assert (share / "config" / "plant.yaml").is_file() and (share / "LICENSE").is_file()

    log = tmp_path / "plant.log"
    cmd = (f". {tmp_path / 'ws' / 'install' / 'setup.bash'} && exec "
           f"{tmp_path / 'ws' / 'install' / 'microflu_plant' / 'lib' / 'microflu_plant'}"
           f"/plant_node --ros-args -p clock_mode:=sim -p lockstep:=false "
           f"-p sim_duration_s:=1.0")
    with open(log, "w") as out:
        proc = subprocess.Popen(["bash", "-c", cmd], env=env, stdout=out,
                                stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while "simulated bench:" not in log.read_text() and proc.poll() is None:
            assert time.monotonic() < deadline, log.read_text()
            time.sleep(0.2)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=30)
    text = log.read_text()
    assert "simulated bench: 3 lines" in text, text
    assert "Traceback" not in text, text
