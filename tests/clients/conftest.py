"""Fixtures of the browser-client tests: one headless Chromium driver per test module."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from helpers.browser import Browser, chromium_path, driver_ready


@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Browser]:
    """The driver process with Chromium (launched by the first `open`)."""
    executable = chromium_path()
    driver_ready()
    driver = Browser(executable, tmp_path_factory.mktemp("browser") / "driver.log")
    yield driver
    driver.close()
