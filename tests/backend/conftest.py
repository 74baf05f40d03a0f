"""Fixtures of the service tests. ``engine`` is the queue tests' database file
(tests/backend/test_backend_queue*.py); test_backend_api.py, test_backend_results.py and
test_dashboard_api.py define their own in-memory ``engine``, which takes its place there."""

from __future__ import annotations

import pytest

from backend.db import init_db, make_engine


@pytest.fixture
def engine(tmp_path):
    eng = make_engine(f"sqlite:///{tmp_path / 'q.db'}")
    init_db(eng)
    yield eng
    eng.dispose()
