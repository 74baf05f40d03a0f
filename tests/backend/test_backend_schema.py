"""The OpenAPI schema and the answers agree: every error a route declares, it gives, and every
error it gives besides the 422s, it declares; bodies and parameters the schema refuses are the
ones the service refuses."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from tiny_spec import TINY

from backend.api.responses import ErrorMessage
from backend.core.config import Settings
from backend.db import make_engine
from backend.main import create_app

TOKEN = {"Authorization": "Bearer s3cret"}
JSON = {"content-type": "application/json"}
HUGE = b'{"spec": {"seeds": [' + b"0, " * 700_000 + b"0]}}"  # 2 MB, over the 1 MB default cap


@pytest.fixture
def client(tmp_path):
    engine = make_engine("sqlite://")
    app = create_app(Settings(runs_dir=tmp_path / "runs", workers=0, api_token="s3cret"), engine=engine)
    with TestClient(app) as c:
        yield c


def test_every_declared_error_is_answered_and_every_answered_one_declared(client) -> None:
    paths = client.get("/openapi.json").json()["paths"]
    declared = {
        (method.upper(), path, code)
        for path, ops in paths.items()
        for method, op in ops.items()
        for code in op["responses"]
        if code not in ("200", "202", "422")
    }
    seen: set[tuple[str, str, str]] = set()

    def answer(method: str, route: str, url: str, code: int, **kw) -> None:
        r = client.request(method, url, **kw)
        assert r.status_code == code, (method, url, r.text)
        assert (method, route, str(code)) in declared, f"{method} {route} answers {code} undeclared"
        ErrorMessage.model_validate(r.json())  # the declared body
        seen.add((method, route, str(code)))

    ablations, cancel = "/api/ablations", "/api/jobs/{job_id}/cancel"
    answer("POST", ablations, ablations, 401, json={"spec": TINY})
    answer("POST", ablations, ablations, 413, content=HUGE, headers={**TOKEN, **JSON})
    answer("GET", "/api/ablations/{ablation_id}", "/api/ablations/999", 404)
    answer("GET", "/api/jobs/{job_id}", "/api/jobs/999", 404)
    answer("GET", "/api/jobs/{job_id}/log", "/api/jobs/999/log", 404)
    answer("POST", cancel, "/api/jobs/999/cancel", 401)
    answer("POST", cancel, "/api/jobs/999/cancel", 404, headers=TOKEN)
    job = client.post(ablations, json={"spec": TINY}, headers=TOKEN).json()["job_id"]
    assert client.post(f"/api/jobs/{job}/cancel", headers=TOKEN).status_code == 200
    answer("POST", cancel, f"/api/jobs/{job}/cancel", 409, headers=TOKEN)  # already cancelled
    answer("POST", cancel, f"/api/jobs/{job}/cancel", 413, content=HUGE, headers={**TOKEN, **JSON})
    answer("GET", "/api/results/{result_id}", "/api/results/999", 404)
    answer("GET", "/api/artifacts/{path}", "/api/artifacts/no/such.json", 404)
    answer("GET", "/api/episodes/{episode_id}/thumbnail", "/api/episodes/999/thumbnail", 404)
    assert seen == declared


def test_the_body_schema_says_exactly_one_of_spec_and_preset_and_neither_null(client) -> None:
    schema = client.get("/openapi.json").json()["components"]["schemas"]["AblationCreate"]
    assert schema["oneOf"] == [{"required": ["spec"]}, {"required": ["preset"]}]
    props = schema["properties"]
    assert props["spec"] == {"$ref": "#/components/schemas/AblationSpec"}
    assert props["preset"]["type"] == "string" and props["preset"]["enum"] == ["paper", "quick"]
    assert schema["additionalProperties"] is False


@pytest.mark.parametrize(
    ("body", "says"),
    [
        ({"spec": None, "preset": None}, "leave it out instead of null"),
        ({"preset": None, "spec": TINY}, "preset: leave it out"),
        ({}, "exactly one"),
        ({"spec": TINY, "preset": "quick"}, "exactly one"),
        ({"preset": "slow"}, "unknown preset"),
    ],
)
def test_a_body_outside_the_schema_is_refused_naming_why(client, body, says) -> None:
    r = client.post("/api/ablations", json=body, headers=TOKEN)
    assert r.status_code == 422 and says in r.json()["message"], r.text


def test_an_empty_or_wordy_refurbish_filter_is_refused_by_the_schema_too(client) -> None:
    import re

    params = client.get("/openapi.json").json()["paths"]["/api/results"]["get"]["parameters"]
    pattern = next(p for p in params if p["name"] == "refurbish")["schema"]["anyOf"][0]["pattern"]
    for value, ok in (
        ("", False),
        ("lots", False),
        ("-1", False),
        ("none", True),
        ("NULL", True),
        ("0.5", True),
    ):
        assert bool(re.fullmatch(pattern, value)) == ok, value
        assert (client.get("/api/results", params={"refurbish": value}).status_code == 200) == ok, value
