"""The driver's package tests run against the fake ``Fluigent.SDK`` in
``fake_sdk/`` (test-only, never installed): it goes first on ``sys.path``, so
that even with the vendor's SDK installed no test can reach real hardware."""

import sys
import time
from pathlib import Path

import pytest

FAKE_SDK = Path(__file__).resolve().parent / "fake_sdk"
if str(FAKE_SDK) not in sys.path:
    sys.path.insert(0, str(FAKE_SDK))


class ManualClock:
    """Monotonic time that moves only when the test moves it (s)."""

    def __init__(self, t=100.0):
        self.t = t

    def __call__(self):
        return self.t

    def advance(self, dt):
        self.t = round(self.t + dt, 9)


@pytest.fixture
def clock():
    """A :class:`ManualClock` driving a fresh fake rig (fresh data on every read)."""
    from fluigent_testing import rig
    c = ManualClock()
    rig.clock = c
    rig.reset()
    rig.refresh_s = 0.0
    yield c
    rig.clock = time.monotonic
    rig.reset()
