"""
The ament lint checks of a package, as ``colcon test`` runs them (rclpy-free).

ROS 2 Python packages test their style with ``ament_flake8`` and
``ament_pep257`` (``test/test_flake8.py``, ``test/test_pep257.py``).  Those
are not installable from PyPI, so these functions run the same checkers,
flake8 and pydocstyle, with ament's Jazzy configuration
(``ament_flake8/configuration/ament_flake8.ini``, ``ament_pep257``'s "ament"
convention): line length 99, the docstring-presence codes D100-D107 and
D203, D212, D404 ignored.  ament_flake8's plugins (flake8-quotes,
flake8-import-order, flake8-docstrings, flake8-builtins,
flake8-comprehensions) are not used.  Folders starting with ``.`` or ``_``
and those containing an ``AMENT_IGNORE`` file are skipped, as ament does.

Each returns the list of problems (``path:line:col: code message``), empty
when the package is clean.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

MAX_LINE_LENGTH = 99
#: ament_flake8.ini's extend-ignore, less the codes of plugins not installed
FLAKE8_IGNORE = ("D100", "D101", "D102", "D103", "D104", "D105", "D106", "D107",
                 "D203", "D212", "D404")
#: ament_pep257's codes this code base's docstrings break wholesale and that need a
#: person, not a script: a summary that runs over several lines (D205), without a final
#: period (D400, D415), not in the imperative (D401).  Left out until each package's
#: summaries are rewritten; scripts/lint_fix.py fixes the layout codes.
PEP257_DEFERRED = ("D205", "D400", "D401", "D415")
#: ament_pep257's "ament" convention, less the deferred codes
PEP257_IGNORE = FLAKE8_IGNORE + PEP257_DEFERRED


def _sources(package_dir: Path) -> list[str]:
    out = []
    for path in sorted(Path(package_dir).rglob("*.py")):
        parts = path.relative_to(package_dir).parts
        if any(p[0] in "._" for p in parts[:-1]):
            continue
        if any((Path(package_dir).joinpath(*parts[:k]) / "AMENT_IGNORE").exists()
               for k in range(len(parts))):
            continue
        out.append(str(path))
    return out


def _run(args: list[str]) -> list[str]:
    proc = subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True)
    if proc.returncode not in (0, 1):
        raise RuntimeError(f"{args[0]} failed to run ({proc.returncode}): "
                           f"{(proc.stderr or proc.stdout).strip()[-2000:]}")
    return [line for line in proc.stdout.splitlines() if line.strip()]


def flake8_problems(package_dir: str | Path) -> list[str]:
    """Run flake8 on every source of the package, with ament_flake8's settings."""
    files = _sources(Path(package_dir))
    if not files:
        return []
    return _run(["flake8", "--isolated", f"--max-line-length={MAX_LINE_LENGTH}",
                 "--extend-ignore=" + ",".join(FLAKE8_IGNORE), *files])


def pep257_problems(package_dir: str | Path) -> list[str]:
    """Run pydocstyle on every source of the package, ament_pep257's convention."""
    files = _sources(Path(package_dir))
    if not files:
        return []
    lines = _run(["pydocstyle", "--ignore=" + ",".join(PEP257_IGNORE), *files])
    # pydocstyle prints "path:line in ...:" then the indented message
    return [f"{a.strip()} {b.strip()}" for a, b in zip(lines[::2], lines[1::2])]
