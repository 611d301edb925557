"""
Package metadata: every import is declared in package.xml with a rosdep key,
test-only imports as test_depend, a LICENSE matching the declared licence, and
each package installs its own config (no path out of the package).

Runs on the packages found next to this one (all of them in the repository,
two in the fresh-workspace test).
"""

import ast
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2]
PACKAGES = sorted(p.parent for p in SRC.glob("*/package.xml"))

#: Python import -> rosdep key (rosdistro rosdep/python.yaml; the two *-pip keys the
#: database lacks are in the repository's rosdep/microflu.yaml)
KEYS = {"numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml",
        "matplotlib": "python3-matplotlib", "pytest": "python3-pytest",
        "osqp": "python3-osqp-pip", "daqp": "python3-daqp-pip",
        "mcap": "mcap-ros2-support", "mcap_ros2": "mcap-ros2-support",
        "rosbags": "python3-rosbags-pip", "control": "python-control-pip",
        "cvxpy": "python3-cvxpy-pip", "clarabel": "python3-cvxpy-pip"}
#: imports that are not packages to declare: the vendor SDK (rig only, faked in tests)
#: and the driver's test helpers
NOT_DEPENDENCIES = {"Fluigent", "fluigent_testing"}


def _imports(files) -> set[str]:
    """
    Top-level modules imported by ``files``, less the standard library and
    the imports guarded by ``except ImportError`` (optional at run time).
    """
    found = set()
    for f in files:
        tree = ast.parse(f.read_text(), str(f))
        optional = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Try) and any(
                    isinstance(h.type, ast.Name) and h.type.id in ("ImportError",
                                                                   "ModuleNotFoundError")
                    for h in node.handlers):
                optional |= {id(n) for stmt in node.body for n in ast.walk(stmt)}
        for node in ast.walk(tree):
            if id(node) in optional:
                continue
            if isinstance(node, ast.Import):
                found |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split(".")[0])
    return found - set(sys.stdlib_module_names) - NOT_DEPENDENCIES


def _declared(pkg: Path) -> dict[str, set[str]]:
    root = ET.parse(pkg / "package.xml").getroot()
    out = {tag: {e.text.strip() for e in root.findall(tag)}
           for tag in ("depend", "exec_depend", "test_depend", "build_depend")}
    out["run"] = out["depend"] | out["exec_depend"]
    return out


def _key(module: str) -> str:
    return KEYS.get(module, module)


@pytest.mark.parametrize("pkg", PACKAGES, ids=lambda p: p.name)
def test_every_import_is_declared(pkg):
    declared = _declared(pkg)
    runtime = {_key(m) for m in _imports((pkg / pkg.name).rglob("*.py"))} - {pkg.name}
    tests = {_key(m) for m in _imports((pkg / "test").rglob("*.py"))} - {pkg.name}
    assert sorted(runtime - declared["run"]) == [], f"{pkg.name}: undeclared exec_depend"
    assert sorted(tests - declared["run"] - declared["test_depend"]) == [], \
        f"{pkg.name}: undeclared test_depend"
    unknown = [k for k in declared["run"] | declared["test_depend"]
               if k.startswith("python") and k not in set(KEYS.values())
               | {"python3-flake8"}]
    assert unknown == [], f"{pkg.name}: keys this test does not know to be rosdep keys"


@pytest.mark.parametrize("pkg", PACKAGES, ids=lambda p: p.name)
def test_license_file_matches_package_xml(pkg):
    licence = ET.parse(pkg / "package.xml").getroot().find("license").text.strip()
    assert licence == "Apache-2.0"
    text = (pkg / "LICENSE").read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text
    assert f'license="{licence}"' in (pkg / "setup.py").read_text()


@pytest.mark.parametrize("pkg", PACKAGES, ids=lambda p: p.name)
def test_the_package_installs_only_files_of_its_own(pkg):
    setup = (pkg / "setup.py").read_text()
    assert ".." not in setup, f"{pkg.name}/setup.py reaches out of the package"
    for f in (pkg / "config").glob("*.yaml") if (pkg / "config").is_dir() else ():
        assert not f.is_symlink(), f"{f} must be the file itself (the single home)"
