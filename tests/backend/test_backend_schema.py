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
    settings = Settings(
        runs_dir=tmp_path / "runs", workers=0, api_token="s3cret", trusted_hosts=["testserver"]
    )
    app = create_app(settings, engine=engine)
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
    answer("GET", "/api/ablations/{ablation_id}", "/api/ablations/999", 404, headers=TOKEN)
    answer("GET", "/api/jobs/{job_id}", "/api/jobs/999", 404, headers=TOKEN)
    answer("GET", "/api/jobs/{job_id}/log", "/api/jobs/999/log", 404, headers=TOKEN)
    answer("GET", "/api/jobs/{job_id}/curve", "/api/jobs/999/curve", 404, headers=TOKEN)
    answer("POST", cancel, "/api/jobs/999/cancel", 401)
    answer("POST", cancel, "/api/jobs/999/cancel", 404, headers=TOKEN)
    job = client.post(ablations, json={"spec": TINY}, headers=TOKEN).json()["job_id"]
    assert client.post(f"/api/jobs/{job}/cancel", headers=TOKEN).status_code == 200
    answer("POST", cancel, f"/api/jobs/{job}/cancel", 409, headers=TOKEN)  # already cancelled
    answer("POST", cancel, f"/api/jobs/{job}/cancel", 413, content=HUGE, headers={**TOKEN, **JSON})
    answer("GET", "/api/results/{result_id}", "/api/results/999", 404, headers=TOKEN)
    answer("GET", "/api/results/{a_id}/paired/{b_id}", "/api/results/999/paired/998", 404, headers=TOKEN)
    answer("GET", "/api/results", "/api/results?ablation=999", 404, headers=TOKEN)
    answer("GET", "/api/episodes", "/api/episodes?result=999", 404, headers=TOKEN)
    answer("GET", "/api/models", "/api/models?ablation=999", 404, headers=TOKEN)
    answer("GET", "/api/models/{model_id}", "/api/models/999", 404, headers=TOKEN)
    answer("GET", "/api/datasets", "/api/datasets?ablation=999", 404, headers=TOKEN)
    answer("GET", "/api/datasets/{dataset_id}", "/api/datasets/999", 404, headers=TOKEN)
    answer("GET", "/api/datasets/{dataset_id}/figure.png", "/api/datasets/999/figure.png", 404, headers=TOKEN)
    answer("GET", "/api/artifacts/{path}", "/api/artifacts/no/such.json", 404, headers=TOKEN)
    answer("GET", "/api/episodes/{episode_id}/thumbnail", "/api/episodes/999/thumbnail", 404, headers=TOKEN)
    answer("POST", "/api/session", "/api/session", 401, json={"token": "wrong"})
    answer("POST", "/api/session", "/api/session", 413, content=HUGE, headers=JSON)
    verify = "/api/artifacts/verify"
    answer("POST", verify, verify, 413, content=HUGE, headers={**TOKEN, **JSON})
    for method, route, code in sorted(declared):
        url = route.replace("{path}", "x").replace("{", "").replace("}", "")
        url = url.replace("ablation_id", "1").replace("job_id", "1").replace("result_id", "1")
        url = url.replace("episode_id", "1")
        if code == "400":  # every route, for a Host the service does not answer to
            answer(method, route, url, 400, headers={"host": "evil.example"})
        if code == "401" and (method, route, code) not in seen:  # every route but health's and sign-in's
            kw = {"json": {"spec": TINY}} if method == "POST" else {}
            answer(method, route, url, 401, **kw)
    assert seen == declared
    open_routes = {(m, r) for m, r, _ in declared} - {(m, r) for m, r, c in declared if c == "401"}
    assert open_routes == {("GET", "/api/health"), ("DELETE", "/api/session")}  # sign-in: a wrong token


def test_the_body_schema_says_exactly_one_of_spec_and_preset_and_neither_null(client) -> None:
    schema = client.get("/openapi.json").json()["components"]["schemas"]["AblationCreate"]
    assert schema["oneOf"] == [{"required": ["spec"]}, {"required": ["preset"]}]
    props = schema["properties"]
    assert props["spec"] == {"$ref": "#/components/schemas/AblationSpec"}
    assert props["preset"]["type"] == "string" and props["preset"]["enum"] == ["paper", "small", "quick"]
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
        answered = client.get("/api/results", params={"refurbish": value}, headers=TOKEN)
        assert (answered.status_code == 200) == ok, value


def test_a_foreign_host_header_is_refused_and_the_served_ones_pass(tmp_path) -> None:
    from backend.trusted_hosts import host_name

    assert [host_name(h) for h in ("a.org:8000", "[::1]:8000", "::1", "localhost")] == [
        "a.org",
        "::1",
        "::1",
        "localhost",
    ]
    settings = Settings(runs_dir=tmp_path / "runs", workers=0, trusted_hosts="localhost, *.lab.org")
    assert settings.trusted_hosts == ["localhost", "*.lab.org"]
    with TestClient(create_app(settings, engine=make_engine("sqlite://"))) as c:
        for host, code in (
            ("localhost:8000", 200),
            ("gpu.lab.org", 200),
            ("lab.org.evil.net", 400),
            ("", 400),
        ):
            assert c.get("/api/health", headers={"host": host}).status_code == code, host
        r = c.get("/api/jobs", headers={"host": "rebind.attacker.example"})
        assert r.status_code == 400 and "LBW_TRUSTED_HOSTS" in r.json()["detail"]


def test_serve_trusts_its_bind_address_and_refuses_an_open_bind_without_a_token(monkeypatch) -> None:
    from backend import main

    assert Settings(host="127.0.0.1").served_hosts() == ["127.0.0.1", "::1", "localhost"]
    assert Settings(host="10.0.0.5").served_hosts() == ["10.0.0.5", "127.0.0.1", "::1", "localhost"]
    assert Settings(host="0.0.0.0").served_hosts() == ["*"]  # every interface: the token guards it
    assert Settings(host="::1").loopback() and Settings(host="localhost").loopback()
    assert not Settings(host="0.0.0.0").loopback() and not Settings(host="lab.example").loopback()
    monkeypatch.delenv("LBW_API_TOKEN", raising=False)
    monkeypatch.setattr(main, "_bind_problem", lambda *a: pytest.fail("refused after the bind check"))
    with pytest.raises(SystemExit, match="LBW_API_TOKEN is not set: set it .* or pass --insecure"):
        main.serve(host="0.0.0.0", port=8999, workers=0)
    monkeypatch.setattr(main, "_bind_problem", lambda *a: "stop here")  # past the token rule
    with pytest.raises(SystemExit, match="stop here"):
        main.serve(host="0.0.0.0", port=8999, workers=0, insecure=True)
    monkeypatch.setenv("LBW_API_TOKEN", "t")
    with pytest.raises(SystemExit, match="stop here"):
        main.serve(host="0.0.0.0", port=8999, workers=0)
