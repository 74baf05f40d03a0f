"""The browser tests need Chromium and playwright: without them they fail naming the install,
unless ``LBW_SKIP_BROWSER_TESTS=1`` (tests/web/dashboard_service.py)."""

from __future__ import annotations

import pytest
from dashboard_service import require_browser


@pytest.fixture(scope="session", autouse=True)
def _browser_available() -> None:
    require_browser()  # before the module fixtures that seed a database and record a run
