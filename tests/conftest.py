"""Every test session writes its artifacts under a temporary ``runs/``, never the checkout's."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session", autouse=True)
def _temporary_runs_dir(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setenv("LBW_RUNS_DIR", str(tmp_path_factory.mktemp("runs")))
    yield
    mp.undo()
