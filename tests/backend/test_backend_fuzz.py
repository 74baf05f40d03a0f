"""A fuzz run of the OpenAPI schema (schemathesis, all its checks): no generated request gets a
5xx, an undeclared status code or content type, a body outside its schema, or a refusal of a
request the schema allows."""

from __future__ import annotations

import os

import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings

from backend.core.config import Settings
from backend.db import make_engine
from backend.main import create_app

schemathesis = pytest.importorskip("schemathesis")
from schemathesis.checks import positive_data_acceptance  # noqa: E402


def test_no_request_from_the_schema_gets_a_server_error(tmp_path) -> None:
    app = create_app(Settings(runs_dir=tmp_path / "runs", workers=0), engine=make_engine("sqlite://"))
    with TestClient(app) as client:  # runs the lifespan: the app's engine and settings are set
        client.post("/api/ablations", json={"preset": "quick"})  # ids 1.. exist for the GETs
        schema = schemathesis.openapi.from_asgi("/openapi.json", app)
        seen: list[str] = []
        sent: list[str] = []  # one entry per request
        for result in schema.get_all_operations():
            operation = result.ok()

            @given(case=operation.as_strategy())
            @settings(
                max_examples=int(os.environ.get("LBW_FUZZ_EXAMPLES", "200")),
                deadline=None,
                suppress_health_check=list(HealthCheck),
                database=None,
                derandomize=True,  # the same requests every run: CI is reproducible
            )
            def fuzz(case) -> None:
                # every check (status < 500, declared codes and types, bodies in their schemas,
                # ...); a spec has cross-field rules that JSON schema cannot say (the options of
                # TrainConfig and ControllerConfig, the step cap, refurbishing only LbW variants),
                # so a schema-valid spec may be refused there: that check alone is left out
                skip = [positive_data_acceptance] if case.operation.label == "POST /api/ablations" else []
                case.call_and_validate(excluded_checks=skip)
                sent.append(case.operation.label)

            fuzz()
            seen.append(operation.label)
    assert len(seen) >= 10, seen
    print(f"{len(sent)} requests over {len(seen)} operations")
    assert len(sent) >= 2000 or os.environ.get("LBW_FUZZ_EXAMPLES"), len(sent)  # a few thousand
