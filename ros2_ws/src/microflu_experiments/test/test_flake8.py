"""ament_flake8's check of this package (see microflu_common.lint)."""

from pathlib import Path

import pytest

from microflu_common.lint import flake8_problems


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    problems = flake8_problems(Path(__file__).resolve().parents[1])
    assert not problems, f"{len(problems)} flake8 problems:\n" + "\n".join(problems)
