"""Tools that .ci/run installs (chromium, node and npm packages, espeak-ng, Mono): a test that lacks one skips on a
developer's machine and fails under CI, so a CI run never passes with a test that did not run."""

from __future__ import annotations

import os
from typing import NoReturn

import pytest


def missing(reason: str) -> NoReturn:
    """Skip for the missing prerequisite `reason` names; fail instead where CI=true (as CI runs .ci/run)."""
    __tracebackhide__ = True  # report the test's line, not this one
    if os.environ.get("CI") == "true":
        pytest.fail(f"{reason} (CI=true, and .ci/run installs it: failing, not skipping)", pytrace=False)
    pytest.skip(reason)
