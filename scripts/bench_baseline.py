"""Before / after in one run: the packages of another git revision, for the
benchmarks' ``--baseline REV`` option.

:func:`export_revision` writes ``ros2_ws/src`` of ``REV`` (e.g. ``main``,
``HEAD~3``) to a temporary folder; :func:`baseline_env` is an environment
whose ``PYTHONPATH`` puts those packages before the workspace's, so a
benchmark worker started with it (``subprocess``) imports the old code and
one started with :func:`current_env` today's.  A benchmark alternates the
two in every repeat, so both see the same minute of a shared machine.
"""

from __future__ import annotations

import os
import subprocess
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = Path("ros2_ws") / "src"


def export_revision(rev: str) -> Path:
    """``ros2_ws/src`` of git revision ``rev`` in a new temporary folder
    (the caller removes it).

    Raises
    ------
    SystemExit
        ``rev`` is not a revision of this repository.
    """
    out = Path(tempfile.mkdtemp(prefix="bench_baseline_"))
    archive = out / "src.tar"
    proc = subprocess.run(["git", "-C", str(ROOT), "archive", "-o", str(archive), rev,
                           str(SRC)], capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"--baseline {rev}: git archive failed: {proc.stderr.strip()}")
    with tarfile.open(archive) as tar:
        tar.extractall(out, filter="data")
    archive.unlink()
    return out


def baseline_env(tree: Path) -> dict:
    """This environment with the packages of ``tree`` (from
    :func:`export_revision`) first on ``PYTHONPATH``."""
    packages = sorted(p for p in (tree / SRC).iterdir() if (p / "setup.py").is_file())
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(p) for p in packages]
                                        + [env.get("PYTHONPATH", "")])
    return env


def current_env() -> dict:
    """This environment (the workspace's packages, today's code)."""
    return dict(os.environ)
