"""
The driver's package tests run against the fake ``Fluigent.SDK`` in
``fake_sdk/`` (test-only, never installed): it goes first on ``sys.path``, so
that even with the vendor's SDK installed no test can reach real hardware.
"""

import sys
from pathlib import Path

FAKE_SDK = Path(__file__).resolve().parent / "fake_sdk"
if str(FAKE_SDK) not in sys.path:
    sys.path.insert(0, str(FAKE_SDK))
