"""tests/helpers/prerequisites.py: a missing tool skips a test on a developer's machine and fails it under CI."""

from __future__ import annotations

import pytest

INNER = """from helpers.prerequisites import missing

def test_needs_a_tool():
    missing("frobnicator is not installed")
"""


@pytest.mark.parametrize("ci, outcome", [(None, "skipped"), ("true", "failed"), ("false", "skipped")])
def test_missing_skips_unless_ci_is_true(
    ci: str | None, outcome: str, pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch
) -> None:
    if ci is None:
        monkeypatch.delenv("CI", raising=False)
    else:
        monkeypatch.setenv("CI", ci)
    pytester.makepyfile(test_inner=INNER)  # line 4 calls missing()
    result = pytester.runpytest("-rsf")
    result.assert_outcomes(**{outcome: 1})
    result.stdout.fnmatch_lines(
        [
            "*test_inner.py:4*frobnicator is not installed*"
            if outcome == "skipped"
            else "*frobnicator is not installed (CI=true, and .ci/run installs it*"
        ]
    )
