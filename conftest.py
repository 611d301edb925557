"""Test session set-up shared by the package tests and the graph tests.

Every pytest run gets its own ROS_DOMAIN_ID (one no process on this host
uses, see ``microflu_common.domains``; tried from the process id) and
localhost-only discovery, so concurrent runs on one machine never see each
other's nodes.  Set MICROFLU_TEST_DOMAIN_ID to force one.

Tests are placed by kind: the package tests (``ros2_ws/src/<package>/test``)
check the rclpy-free cores, deterministic and fast; the graph tests
(``tests/``) run nodes over DDS, in process or as processes.  Every test under
``tests/`` is marked ``graph`` (``scripts/test.sh -m "not graph"`` runs the
package tests only); tests that take more than 10 s are marked ``slow``
(``-m "not slow"``).  The markers are registered in ``pytest.ini``.

Path set-up: ``tests/`` (the graph tests' helpers, e.g. ``ros_harness``) and
the driver's fake ``Fluigent.SDK`` (``microflu_fluigent_driver/test/fake_sdk``,
used by the driver's package tests and its graph tests) go first on
``sys.path``; with the vendor SDK installed, tests still never reach hardware.
"""

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent
GRAPH_TESTS = ROOT / "tests"
FAKE_FLUIGENT_SDK = ROOT / "ros2_ws" / "src" / "microflu_fluigent_driver" / "test" / "fake_sdk"

if "MICROFLU_TEST_DOMAIN_ID" in os.environ:
    os.environ["ROS_DOMAIN_ID"] = os.environ["MICROFLU_TEST_DOMAIN_ID"]
else:
    from microflu_common.domains import free_domain_id
    os.environ["ROS_DOMAIN_ID"] = str(free_domain_id(range(1, 101), os.getpid()))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("PYTHONUNBUFFERED", "1")
for _path in (GRAPH_TESTS, FAKE_FLUIGENT_SDK):
    if str(_path) not in sys.path:
        sys.path.insert(0, str(_path))


@pytest.hookimpl(tryfirst=True)  # before -m deselects by marker
def pytest_collection_modifyitems(config, items):
    """Graph tests (tests/) run several processes and DDS on a 2-core machine
    that others share: each is marked ``graph`` and, if it fails, run once more
    (pytest-rerunfailures prints it as R in the progress and counts it as
    'rerun' in the summary), so a scheduling hiccup does not fail CI while a
    real failure still does.  The package core tests are deterministic and
    never rerun."""
    for item in items:
        if Path(str(item.fspath)).is_relative_to(GRAPH_TESTS):
            item.add_marker(pytest.mark.graph)
            item.add_marker(pytest.mark.flaky(reruns=1, reruns_delay=1))
