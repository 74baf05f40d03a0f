"""A fuzz run of the OpenAPI schema (schemathesis): no generated request gets a 5xx."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings

from backend.core.config import Settings
from backend.db import make_engine
from backend.main import create_app

schemathesis = pytest.importorskip("schemathesis")


def test_no_request_from_the_schema_gets_a_server_error(tmp_path) -> None:
    app = create_app(Settings(runs_dir=tmp_path / "runs", workers=0), engine=make_engine("sqlite://"))
    with TestClient(app) as client:  # runs the lifespan: the app's engine and settings are set
        client.post("/api/ablations", json={"preset": "quick"})  # ids 1.. exist for the GETs
        schema = schemathesis.openapi.from_asgi("/openapi.json", app)
        seen: list[str] = []
        for result in schema.get_all_operations():
            operation = result.ok()

            @given(case=operation.as_strategy())
            @settings(
                max_examples=25,
                deadline=None,
                suppress_health_check=list(HealthCheck),
                database=None,
                derandomize=True,  # the same requests every run: CI is reproducible
            )
            def fuzz(case) -> None:
                response = case.call()
                assert response.status_code < 500, (case.method, case.formatted_path, response.text[:500])

            fuzz()
            seen.append(operation.label)
    assert len(seen) >= 10, seen
