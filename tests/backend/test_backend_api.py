"""The REST API on in-memory SQLite without workers: submitting, validation, jobs, results,
episodes, artifacts, the token."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlmodel import Session, func, select
from tiny_spec import TINY

from backend import crud, queue
from backend.core.config import Settings
from backend.db import make_engine, write_session
from backend.main import create_app
from backend.models import BenchResult, Episode, Job, JobKind


@pytest.fixture
def runs(tmp_path):
    return tmp_path / "runs"


@pytest.fixture
def engine():
    return make_engine("sqlite://")


def _client(engine, runs, **settings) -> TestClient:
    app = create_app(Settings(runs_dir=runs, workers=0, **settings), engine=engine)
    return TestClient(app)


@pytest.fixture
def client(engine, runs):
    with _client(engine, runs) as c:
        yield c


def _job_count(engine) -> int:
    with Session(engine) as s:
        return s.exec(select(func.count()).select_from(Job)).one()


def test_an_ablation_becomes_jobs_with_dependencies(client) -> None:
    r = client.post("/api/ablations", json={"spec": TINY, "name": "tiny"})
    assert r.status_code == 202
    body = r.json()
    kinds = {j["label"]: (j["kind"], j["deps"]) for j in body["jobs"]}
    ids = {j["label"]: j["id"] for j in body["jobs"]}
    assert kinds["collect Town01 0.1 min"] == ("collect", [])
    assert kinds["train ego 0.1 min seed 0"] == ("train", [ids["collect Town01 0.1 min"]])
    assert kinds["bench ego 0.1 min s0 nc-empty"][1] == [ids["train ego 0.1 min seed 0"]]
    assert kinds["bench expert nc-empty"] == ("bench", [])
    assert kinds["bench oracle nc-empty"] == ("bench", [])
    assert body["job"]["kind"] == "ablation" and body["job"]["status"] == "running"
    listed = client.get("/api/jobs", params={"ablation": body["id"], "kind": "bench"}).json()
    assert listed["count"] == 3 and {j["kind"] for j in listed["data"]} == {"bench"}
    assert client.get("/api/jobs", params={"status": "queued"}).json()["count"] == 5
    assert client.get(f"/api/ablations/{body['id']}").json()["job_id"] == body["job_id"]
    r = client.post("/api/ablations", json={"preset": "quick"})
    assert r.status_code == 202 and r.json()["preset"] == "quick"
    # the shared steps of the second ablation are new jobs of the same keys, run once (queue tests)
    assert client.get("/api/health").json()["queue"]["queued"] > 4


def test_a_page_of_ablations_is_read_in_a_few_queries_whatever_its_size(client, engine) -> None:
    """The jobs page polls the newest ablations every 2 s, and a paper preset is 257 jobs: their
    jobs and dependencies are read in one query each for the whole page, not ablation by ablation
    (which cost 0.1 ms a job, 330 ms for 12 paper presets)."""
    from sqlalchemy import event

    statements: list[str] = []

    def count(conn, cursor, statement, *args) -> None:
        statements.append(statement)

    def submit(seeds: int) -> dict:
        return client.post("/api/ablations", json={"spec": {**TINY, "seeds": list(range(seeds))}}).json()

    bodies = [submit(1), submit(3)]
    event.listen(engine, "before_cursor_execute", count)
    try:
        listed = client.get("/api/ablations").json()
        few = len(statements)
        bodies.append(submit(4))
        statements.clear()
        more = client.get("/api/ablations").json()
    finally:
        event.remove(engine, "before_cursor_execute", count)
    assert len(statements) == few <= 4, statements  # ablations, their jobs, the jobs' dependencies
    assert [a["id"] for a in listed] == [b["id"] for b in bodies[1::-1]]
    assert [a["id"] for a in more] == [b["id"] for b in bodies[::-1]]
    for a, b in zip(more, bodies[::-1], strict=True):  # the same as each POST answered
        assert a["job"]["id"] == b["job"]["id"]
        assert [(j["id"], j["deps"]) for j in a["jobs"]] == [(j["id"], j["deps"]) for j in b["jobs"]]
        assert all(j["ablation_id"] == a["id"] for j in a["jobs"])


@pytest.mark.parametrize(
    "body, field",
    [
        ({"spec": {**TINY, "variants": ["teleport"]}}, "spec.variants.0"),
        ({"spec": {**TINY, "suites": ["nc-foggy"]}}, "spec.suites"),
        ({"spec": {**TINY, "town": "Town9"}}, "spec.town"),
        ({"spec": {**TINY, "budgets": [-5]}}, "spec.budgets"),
        ({"spec": {**TINY, "episodes": 0}}, "spec.episodes"),
        ({"spec": {**TINY, "colour": "red"}}, "spec.colour"),
        ({"spec": {k: v for k, v in TINY.items() if k != "variants"}}, "spec.variants"),
        ({"preset": "huge"}, "preset"),
        ({"preset": "quick", "spec": TINY}, "body"),
        ({}, "body"),
        ({"spec": TINY, "priority": 1}, "priority"),
    ],
)
def test_bad_specs_are_refused_naming_the_field(client, engine, body, field) -> None:
    before = _job_count(engine)
    r = client.post("/api/ablations", json=body)
    assert r.status_code == 422
    assert r.json()["message"].startswith(field) or f"; {field}" in r.json()["message"]
    assert _job_count(engine) == before  # nothing half-written


def test_malformed_json_and_unknown_ids(client) -> None:
    r = client.post("/api/ablations", content=b"{not json", headers={"content-type": "application/json"})
    assert r.status_code == 422
    for path in ("/api/jobs/999", "/api/jobs/999/log", "/api/ablations/999", "/api/results/999"):
        assert client.get(path).status_code == 404, path
    assert client.get("/api/episodes", params={"result": 999}).status_code == 404
    assert client.post("/api/jobs/999/cancel").status_code == 404
    assert client.get("/api/jobs", params={"status": "sleeping"}).status_code == 422
    assert client.get("/api/results", params={"refurbish": "lots"}).json()["message"].startswith("refurbish")


def test_cancelling_an_ablation_cancels_its_steps(client) -> None:
    body = client.post("/api/ablations", json={"spec": TINY}).json()
    r = client.post(f"/api/jobs/{body['job_id']}/cancel")
    assert r.status_code == 200 and r.json()["status"] == "cancelled"
    jobs = client.get("/api/jobs", params={"ablation": body["id"]}).json()["data"]
    assert {j["status"] for j in jobs} == {"cancelled"}
    assert client.post(f"/api/jobs/{body['job_id']}/cancel").status_code == 409


def _bench_result(seed: int, success: float) -> dict:
    episodes = [
        {
            "episode": f"nc-empty-Town02-r0{k}-s0",
            "route": k,
            "traffic_seed": 0,
            "outcome": "success" if k < 2 * success else "collision",
            "reason": "",
            "route_completion": 1.0,
            "km_driven": 0.3,
            "collisions": {},
            "red_lights": 0,
            "steps": 200,
        }
        for k in range(2)
    ]
    return {
        "suite": "nc-empty",
        "model": f"runs/models/m{seed}",
        "seed": 0,
        "episodes": 2,
        "success_rate": success,
        "collision_rate": 1 - success,
        "timeout_rate": 0.0,
        "red_lights": 0,
        "wall_s": 1.0,
        "path": f"runs/bench/b{seed}",
        "episode_results": episodes,
    }


def _drain(engine, results: dict[int, float]) -> None:
    """Play the workers' part: claim every job and record a result of the pipeline's shape."""
    while True:
        with write_session(engine) as s:
            job = queue.claim(s, "w")
            if job is None:
                return
            seed = job.tags.get("seed")  # None for the expert and for collect steps
            out = _bench_result(seed, results.get(seed, 1.0)) if job.kind == JobKind.BENCH else {"path": "x"}
            crud.finish_job(s, job.id, "w", out)


def test_results_are_grouped_per_cell_and_recorded_once(client, engine) -> None:
    body = client.post("/api/ablations", json={"spec": {**TINY, "seeds": [0, 1]}}).json()
    _drain(engine, {0: 0.5, 1: 1.0})
    assert client.get(f"/api/jobs/{body['job_id']}").json()["status"] == "succeeded"
    table = client.get("/api/results").json()
    cells = {(c["table"], c["variant"]): c for c in table["cells"]}
    ego = cells[("table1", "ego")]
    assert (ego["mean"], ego["std"], ego["n"], ego["budget"], ego["suite"]) == (
        75.0,
        25.0,
        2,
        0.1,
        "nc-empty",
    )
    assert sorted(r["seed"] for r in ego["runs"]) == [0, 1]
    assert ego["ci95"] == [0.0, 100.0] and ego["episodes"] == 2  # seed 0 twice on episode 1: 0 %
    assert cells[("expert", "expert")]["mean"] == 100.0 and cells[("expert", "expert")]["budget"] is None
    assert cells[("oracle", "oracle")]["mean"] == 100.0 and cells[("oracle", "oracle")]["n"] == 1
    assert client.get("/api/results", params={"seed": 1, "variant": "ego"}).json()["cells"][0]["n"] == 1
    assert client.get("/api/results", params={"table": "table3"}).json()["count"] == 0
    assert (
        client.get("/api/results", params={"refurbish": "none", "ablation": body["id"]}).json()["count"] == 3
    )
    run = ego["runs"][0]
    episodes = client.get("/api/episodes", params={"result": run["id"]}).json()
    assert episodes["count"] == 2 and episodes["data"][0]["episode"] == "nc-empty-Town02-r00-s0"
    result = client.get(f"/api/jobs/{body['job_id']}").json()["result"]
    in_tables = result["tables"]["table1"]["ego"]["0.1"]["nc-empty"]
    assert in_tables == {k: ego[k] for k in ("mean", "std", "n", "ci95")}  # lbw.tables and the API agree
    assert result["tables"]["oracle"]["nc-empty"]["mean"] == 100.0
    # the same ablation again: these jobs made no files (the drain only played the workers), so
    # no step is reused; run again, nothing is recorded twice
    again = client.post("/api/ablations", json={"spec": {**TINY, "seeds": [0, 1]}}).json()
    steps = [j for j in again["jobs"] if j["kind"] != "ablation"]
    assert {j["status"] for j in steps} == {"queued"}
    assert all(j["message"].startswith("not reused: the artifact of job") for j in steps)
    _drain(engine, {0: 0.5, 1: 1.0})
    assert client.get(f"/api/jobs/{again['job_id']}").json()["status"] == "succeeded"
    with Session(engine) as s:
        assert s.exec(select(func.count()).select_from(BenchResult)).one() == 4
        assert s.exec(select(func.count()).select_from(Episode)).one() == 8


def test_a_failed_step_fails_its_dependants_and_the_ablation(client, engine) -> None:
    body = client.post("/api/ablations", json={"spec": {**TINY, "expert": False, "oracle": False}}).json()
    with write_session(engine) as s:
        job = queue.claim(s, "w")
        crud.fail_job(s, job.id, "w", "ValueError: no samples", "Traceback ...")
    jobs = {j["kind"]: j for j in client.get("/api/jobs", params={"ablation": body["id"]}).json()["data"]}
    assert jobs["collect"]["status"] == "failed" and jobs["collect"]["traceback"] == "Traceback ..."
    assert jobs["train"]["status"] == "failed" and "no samples" in jobs["train"]["error"]
    assert (
        jobs["bench"]["status"] == "failed" and f"dependency {jobs['train']['id']}" in jobs["bench"]["error"]
    )
    parent = client.get(f"/api/jobs/{body['job_id']}").json()
    assert parent["status"] == "failed" and "3 of 3 steps did not succeed" in parent["error"]


def test_logs_are_served_from_an_offset(client, runs) -> None:
    body = client.post("/api/ablations", json={"spec": TINY}).json()
    jid = body["jobs"][0]["id"]
    assert client.get(f"/api/jobs/{jid}/log").text == ""
    (runs / "logs").mkdir(parents=True, exist_ok=True)
    (runs / "logs" / f"{jid}.log").write_text("line one\nline two\n")
    r = client.get(f"/api/jobs/{jid}/log")
    assert r.text == "line one\nline two\n" and r.headers["x-log-size"] == "18"
    assert client.get(f"/api/jobs/{jid}/log", params={"offset": 9}).text == "line two\n"


def test_artifacts_are_confined_to_runs(client, runs, tmp_path) -> None:
    (runs / "bench" / "abc").mkdir(parents=True)
    (runs / "bench" / "abc" / "meta.json").write_text('{"ok": 1}')
    (tmp_path / "secret.txt").write_text("outside")
    os.symlink(tmp_path / "secret.txt", runs / "bench" / "link.txt")
    (runs / "lbw.db").write_text("not served")
    r = client.get("/api/artifacts/bench/abc/meta.json")
    assert r.status_code == 200 and r.json() == {"ok": 1}
    for bad in (
        "../secret.txt",
        "bench/../../secret.txt",
        "%2e%2e/secret.txt",
        "..%2fsecret.txt",
        "%2e%2e%2fsecret.txt",
        "bench/%2e%2e/%2e%2e/secret.txt",
        "%2Fetc%2Fpasswd",
        "/etc/passwd",
        "bench/link.txt",
        "bench/abc",
        "lbw.db",
        "bench%5c..%5c..%5csecret.txt",
        "nothing/here",
        "x" * 300,  # longer than a file name may be (the fuzz run found it)
    ):
        r = client.get(f"/api/artifacts/{bad}")
        assert r.status_code == 404, bad
        assert "outside" not in r.text


def test_the_token_guards_mutating_routes(engine, runs) -> None:  # reads: the next test
    with _client(engine, runs, api_token="s3cret") as c:
        assert c.post("/api/ablations", json={"spec": TINY}).status_code == 401
        wrong = {"Authorization": "Bearer nope"}
        assert c.post("/api/ablations", json={"spec": TINY}, headers=wrong).status_code == 401
        ok = c.post("/api/ablations", json={"spec": TINY}, headers={"Authorization": "Bearer s3cret"})
        assert ok.status_code == 202
        jid = ok.json()["jobs"][0]["id"]
        assert c.post(f"/api/jobs/{jid}/cancel").status_code == 401
        assert c.post(f"/api/jobs/{jid}/cancel", headers={"X-API-Token": "s3cret"}).status_code == 200
        assert c.get("/api/health").json()["token_required"] is True
    assert _job_count(engine) == 6  # the ablation, collect, train, bench ego, expert, oracle


def test_with_a_token_reads_need_it_too_and_a_browser_signs_in_for_reads_only(engine, runs) -> None:
    token = {"Authorization": "Bearer s3cret"}
    with _client(engine, runs, api_token="s3cret") as c:
        job = c.post("/api/ablations", json={"spec": TINY}, headers=token).json()["jobs"][0]["id"]
        reads = ["/api/jobs", f"/api/jobs/{job}", f"/api/jobs/{job}/log", "/api/results", "/api/ablations"]
        reads += ["/api/episodes", "/api/meta", "/api/artifacts/bench/x.json", "/api/episodes/1/thumbnail"]
        for url in reads:
            r = c.get(url)
            assert r.status_code == 401 and "API token" in r.json()["detail"], url
            assert c.get(url, headers={"Authorization": "Bearer nope"}).status_code == 401, url
            assert c.get(url, headers=token).status_code != 401, url
            assert c.get(url, headers={"X-API-Token": "s3cret"}).status_code != 401, url
        assert c.get("/api/health").status_code == 200 and c.get("/openapi.json").status_code == 200
        assert c.post("/api/session", json={"token": "nope"}).status_code == 401
        assert "set-cookie" not in c.post("/api/session", json={"token": "nope"}).headers
        signed = c.post("/api/session", json={"token": "s3cret"})
        assert signed.status_code == 200 and signed.json() == {"token_required": True, "signed_in": True}
        cookie = signed.headers["set-cookie"]
        assert "HttpOnly" in cookie and "SameSite=strict" in cookie and "s3cret" not in cookie
        assert c.get("/api/jobs").status_code == 200  # the cookie opens reads ...
        assert c.post(f"/api/jobs/{job}/cancel").status_code == 401  # ... and nothing else
        c.cookies.clear()  # the forged cookie alone (a jar may keep both, and send the real one)
        c.cookies.set("lbw_session", "forged")
        assert c.get("/api/jobs").status_code == 401
        c.cookies.clear()
        c.post("/api/session", json={"token": "s3cret"})
        assert c.delete("/api/session").json()["signed_in"] is False
        assert c.get("/api/jobs").status_code == 401
    with _client(engine, runs) as open_service:  # no token: nothing to sign in to
        assert open_service.get("/api/jobs").status_code == 200
        assert open_service.post("/api/session", json={"token": "x"}).json()["token_required"] is False


def test_health_and_openapi(client) -> None:
    health = client.get("/api/health").json()
    assert health["status"] == "ok" and health["executor"] == "local" and health["workers"] == 0
    paths = client.get("/openapi.json").json()["paths"]
    for path in (
        "/api/ablations",
        "/api/jobs",
        "/api/jobs/{job_id}",
        "/api/jobs/{job_id}/log",
        "/api/jobs/{job_id}/cancel",
        "/api/results",
        "/api/episodes",
        "/api/artifacts/{path}",
        "/api/health",
    ):
        assert path in paths, path
    assert client.get("/docs").status_code == 200


def test_serve_refuses_a_taken_port_before_starting_workers() -> None:
    import socket

    from backend.main import _bind_problem

    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        port = held.getsockname()[1]
        assert "another lbw serve?" in (_bind_problem("127.0.0.1", port) or "")
    assert _bind_problem("127.0.0.1", port) is None  # free again once the listener is gone
    assert "cannot resolve host" in (_bind_problem("nosuchhost.invalid", port) or "")


def test_api_docs_need_no_internet(client) -> None:
    """/docs and /redoc load their scripts and styles from the service, not from a CDN."""
    import re

    for page in ("/docs", "/redoc"):
        html = client.get(page).text
        assets = re.findall(r'(?:src|href)="([^"]+)"', html)
        assert assets and all(a.startswith("/") for a in assets), assets
        assert all(client.get(a).status_code == 200 for a in assets)
        assert "cdn." not in html


def test_the_cli_and_the_service_make_the_same_training_step(client, runs) -> None:
    """An ablation's training options (spec.train) reach the step the service queues, and `lbw
    train` with the same options on the same collection lands in that step's folder."""
    import json as _json
    import subprocess
    import sys

    from lbw.pipeline import AblationSpec, StepKind, expand, run_step

    spec = {**TINY, "train": {"epochs": 1, "keep_stopped": 0.5, "watched_loss": "min-over-commands"}}
    body = client.post("/api/ablations", json={"spec": spec}).json()
    jobs = client.get("/api/jobs", params={"ablation": body["id"]}).json()["data"]
    queued = {j["key"] for j in jobs if j["kind"] == "train"}
    plan = expand(AblationSpec.model_validate(spec))
    train = next(s for s in plan if s.kind == StepKind.TRAIN)
    assert queued == {train.key}
    assert train.key not in {s.key for s in expand(AblationSpec.model_validate(TINY))}  # options count
    collect = next(s for s in plan if s.kind == StepKind.COLLECT)
    run_step(str(collect.kind), collect.params)
    cmd = [
        sys.executable,
        "-m",
        "lbw.cli",
        "train",
        "--variant",
        "ego",
        "--data",
        collect.key,
        "--samples",
        "64",
    ]
    cmd += ["--epochs", "1", "--keep-stopped", "0.5", "--watched-loss", "min-over-commands"]
    cmd += ["--val", "none", "--json"]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True, timeout=300)
    model = _json.loads(out.stdout.strip().splitlines()[-1])["model"]
    assert Path(model).parent.name == train.key


@pytest.mark.parametrize(
    "spec, field",
    [
        ({**TINY, "noise_study": {"variant": "ego"}}, "spec.noise_study.variant"),  # was a 500
        ({**TINY, "seeds": [-1]}, "spec.seeds.0"),
        ({**TINY, "seeds": [2**63]}, "spec.seeds.0"),
        ({**TINY, "seeds": list(range(1000))}, "spec.seeds"),  # one request, thousands of jobs
        ({**TINY, "budgets": [1e12]}, "spec.budgets.0"),  # a 12.8 PiB collection
        ({**TINY, "budgets": [1e-300]}, "spec.budgets.0"),
        ({**TINY, "noise_study": {"budget": float("inf")}}, "spec.noise_study.budget"),
        ({**TINY, "noise_study": {"wp_noise": float("inf")}}, "spec.noise_study.wp_noise"),
        ({**TINY, "adaptation_minutes": float("inf")}, "spec.adaptation_minutes"),
        ({**TINY, "wp_noise": [float("nan")]}, "spec.wp_noise.0"),
        ({**TINY, "episodes": -1}, "spec.episodes"),
        ({**TINY, "episodes": 10**30}, "spec.episodes"),
        ({**TINY, "sample_budget": 10**30}, "spec.sample_budget"),
        ({**TINY, "record_episodes": -1}, "spec.record_episodes"),
        ({**TINY, "bench_seed": -1}, "spec.bench_seed"),
        ({**TINY, "bench_seed": 10**30}, "spec.bench_seed"),
        ({**TINY, "data_seed": 2**40}, "spec.data_seed"),
    ],
)
def test_every_number_of_a_spec_is_bounded_at_the_door(client, engine, spec, field) -> None:
    before = _job_count(engine)
    body = json.dumps({"spec": spec})  # Python's JSON writes inf and nan as Infinity and NaN
    r = client.post("/api/ablations", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    assert r.json()["message"].startswith(field), r.json()["message"]
    assert _job_count(engine) == before


def test_the_schema_shows_the_bounds(client) -> None:
    spec = client.get("/openapi.json").json()["components"]["schemas"]["AblationSpec"]["properties"]
    assert spec["episodes"]["anyOf"][0]["maximum"] == 10_000
    assert spec["seeds"]["items"]["maximum"] == 2**31 - 1 and spec["seeds"]["maxItems"] == 32


def test_over_the_api_a_town_is_an_installed_towns_name(client, engine, tmp_path) -> None:
    secret = tmp_path / "secret.json"
    secret.write_text('{"password": "hunter2"}')
    before = _job_count(engine)
    for town in (str(secret), "../../etc/passwd", str(Path("lbw/sim/towns/Town01.json").resolve())):
        r = client.post("/api/ablations", json={"spec": {**TINY, "town": town}})
        assert r.status_code == 422 and "spec" in r.json()["message"], town
        assert "hunter2" not in r.text
    assert (
        "installed town" in client.post("/api/ablations", json={"spec": {**TINY, "town": str(secret)}}).text
    )
    assert _job_count(engine) == before
    assert client.post("/api/ablations", json={"spec": {**TINY, "town": "Town01"}}).status_code == 202


def test_an_ablation_may_not_expand_into_more_steps_than_the_cap(engine, runs) -> None:
    with _client(engine, runs, max_ablation_steps=5) as c:
        before = _job_count(engine)
        r = c.post("/api/ablations", json={"spec": {**TINY, "seeds": [0, 1, 2]}})
        assert r.status_code == 422
        assert "expands into" in r.json()["message"] and "may have 5" in r.json()["message"]
        assert _job_count(engine) == before
    # the largest spec the schema allows (millions of steps) is refused without expanding it all
    from lbw.bench.suites import SUITES

    huge = {
        **TINY,
        "variants": ["ego", "lbw", "lbw-early", "lbw-late"],
        "budgets": [1 + i for i in range(12)],
        "seeds": list(range(32)),
        "refurbish": [None, *(i / 10 for i in range(10))],
        "wp_noise": [i / 10 for i in range(11)],
        "suites": list(SUITES),
    }
    with _client(engine, runs) as c:
        t0 = time.perf_counter()
        r = c.post("/api/ablations", json={"spec": huge})
        took = time.perf_counter() - t0
        assert r.status_code == 422 and "more than 5000 steps" in r.json()["message"], r.text
        assert took < 30, took  # about 2 s here; expanding it whole took minutes
        assert _job_count(engine) == before


def test_a_body_over_the_cap_is_refused_at_once(client, engine) -> None:
    import time

    before = _job_count(engine)
    huge = b'{"spec": {"seeds": [' + b"0, " * 3_500_000 + b"0]}}"  # 10 MB
    start = time.perf_counter()
    r = client.post("/api/ablations", content=huge, headers={"content-type": "application/json"})
    assert r.status_code == 413 and "LBW_MAX_BODY_BYTES" in r.json()["detail"]
    assert time.perf_counter() - start < 1.0
    chunks = (b"0, " * 100_000 for _ in range(35))  # no content-length: counted as it arrives
    r = client.post("/api/ablations", content=chunks, headers={"content-type": "application/json"})
    assert r.status_code == 413
    assert _job_count(engine) == before
    assert client.post("/api/ablations", json={"spec": TINY}).status_code == 202  # under the cap
