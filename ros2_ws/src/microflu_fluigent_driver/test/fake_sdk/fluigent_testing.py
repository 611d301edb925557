"""
Shared helpers of the driver tests (test-only, no ROS): the fake SDK and its
rig, the environment of a subprocess that must load the fake, journal reading.

The package tests get this folder on ``sys.path`` from ``test/conftest.py``,
the graph tests from the repository's ``conftest.py``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

FAKE_DIR = Path(__file__).resolve().parent

import Fluigent.SDK as fake_sdk  # noqa: E402  (the fake: FAKE_DIR is first on sys.path)

assert getattr(fake_sdk, "IS_FAKE", False), f"expected the fake SDK, got {fake_sdk.__file__}"
rig = fake_sdk.fake_rig


def fake_env(config: dict) -> dict:
    """Environment for a subprocess that must import the fake SDK with ``config``."""
    env = os.environ.copy()
    env["PYTHONPATH"] = str(FAKE_DIR) + os.pathsep + env.get("PYTHONPATH", "")
    env["FAKE_FLUIGENT_CONFIG"] = json.dumps(config)
    return env


def read_journal(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def last_set_points(journal: list[dict]) -> dict[int, float]:
    out = {}
    for e in journal:
        if e["call"] == "fgt_set_pressure":
            out[e["index"]] = e["value"]
    return out
