"""ament_pep257's check of this package (see microflu_common.lint)."""

from pathlib import Path

import pytest

from microflu_common.lint import pep257_problems


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    problems = pep257_problems(Path(__file__).resolve().parents[1])
    assert not problems, f"{len(problems)} pep257 problems:\n" + "\n".join(problems)
