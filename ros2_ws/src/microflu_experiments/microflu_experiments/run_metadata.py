"""What produced a bag, for its ``custom_data``: the profile, controller,
seed, bench file and its SHA-256, the microflu git revision and the command
line.  The experiment runner hands it to the recorder (its ``custom_data``
parameter, ``key=value`` entries) and the in-process run to its bag writer,
so every bag says how to make it again::

    analyze BAG --info        # prints custom_data with the topics

Keys (all strings): ``profile``, ``controller``, ``seed``, ``bench_file``,
``bench_sha256``, ``plant_bench_file`` / ``plant_bench_sha256`` (only when
the plant runs on another bench: robustness study), ``profiles_file``,
``microflu_git_revision`` (``<sha>``, ``<sha>-dirty`` with uncommitted
changes, or ``unknown: <why>``), ``command_line`` and ``runner``
(``graph`` or ``in_process``).  No rclpy here.
"""

from __future__ import annotations

import hashlib
import shlex
import subprocess
import sys
from functools import lru_cache
from pathlib import Path
from typing import Mapping, Sequence

#: the keys :func:`run_metadata` always fills
KEYS = ("profile", "controller", "seed", "bench_file", "bench_sha256", "profiles_file",
        "microflu_git_revision", "command_line", "runner")


def file_sha256(path) -> str:
    """Hex SHA-256 of a file's bytes.

    Raises
    ------
    OSError
        The file cannot be read.
    """
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@lru_cache(maxsize=None)
def git_revision(where: str | None = None) -> str:
    """The commit of the git work tree holding ``where`` (default: this
    package's source, which ``colcon build --symlink-install`` links to),
    with ``-dirty`` if tracked files changed; ``unknown: <reason>`` when
    there is no git or no repository (an installed copy)."""
    start = Path(where) if where else Path(__file__).resolve().parent
    try:
        sha = subprocess.run(["git", "-C", str(start), "rev-parse", "HEAD"],
                             capture_output=True, text=True, timeout=10)
        if sha.returncode != 0:
            return f"unknown: {sha.stderr.strip().splitlines()[-1] if sha.stderr else 'no repo'}"
        dirty = subprocess.run(["git", "-C", str(start), "status", "--porcelain",
                                "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"unknown: {exc}"
    return sha.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


def run_metadata(*, profile: str, controller: str, seed: int, bench_file, profiles_file,
                 plant_bench=None, runner: str = "graph",
                 argv: Sequence[str] | None = None) -> dict[str, str]:
    """The ``custom_data`` of one run (see the module docstring).

    Raises
    ------
    OSError
        A bench file cannot be read (it is hashed).
    """
    bench = Path(bench_file).resolve()
    meta = {"profile": profile, "controller": controller, "seed": str(int(seed)),
            "bench_file": str(bench), "bench_sha256": file_sha256(bench),
            "profiles_file": str(Path(profiles_file).resolve()),
            "microflu_git_revision": git_revision(),
            "command_line": shlex.join(list(sys.argv if argv is None else argv)),
            "runner": runner}
    if plant_bench is not None and Path(plant_bench).resolve() != bench:
        meta["plant_bench_file"] = str(Path(plant_bench).resolve())
        meta["plant_bench_sha256"] = file_sha256(plant_bench)
    return meta


def custom_data_entries(meta: Mapping[str, str]) -> list[str]:
    """``meta`` as the recorder's ``custom_data`` parameter (``key=value``).

    Raises
    ------
    ValueError
        A key that is empty or holds ``=`` (it could not be read back).
    """
    bad = [k for k in meta if not str(k).strip() or "=" in str(k)]
    if bad:
        raise ValueError(f"custom_data keys must be non-empty and without '=', got {bad}")
    return [f"{k}={v}" for k, v in meta.items()]
