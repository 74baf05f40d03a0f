"""The read cache: list polls are served from memory until the database changes."""

from __future__ import annotations

import asyncio

import httpx
from fastapi.testclient import TestClient
from sqlmodel import select
from tiny_spec import TINY

from backend import crud
from backend.core.config import Settings
from backend.db import init_db, make_engine, write_session
from backend.main import create_app
from backend.models import BenchResult, Job, JobKind, utcnow
from backend.read_cache import GZIP_MIN_BYTES, ReadCache, accepts_gzip, sqlite_file


def test_polls_are_cached_until_a_write(tmp_path) -> None:
    db = tmp_path / "lbw.db"
    app = create_app(Settings(runs_dir=tmp_path / "runs", workers=0, database_url=f"sqlite:///{db}"))
    with TestClient(app) as client:
        first = client.get("/api/jobs")
        assert first.status_code == 200 and first.json()["count"] == 0
        cache = next(m for m in app.user_middleware if m.cls is ReadCache)
        assert cache.kwargs["database"] == db
        assert client.get("/api/jobs").content == first.content
        assert client.post("/api/ablations", json={"spec": TINY}).status_code == 202
        after = client.get("/api/jobs")  # the commit changed data_version: recomputed
        assert after.json()["count"] > 0
        queued = client.get("/api/jobs?status=queued").json()  # each query string has its entry
        assert 0 < queued["count"] <= after.json()["count"] and all(
            j["status"] == "queued" for j in queued["data"]
        )
        assert client.get("/api/jobs?status=nonsense").status_code == 422  # errors pass through
        assert client.get("/api/jobs/999999").status_code == 404  # only the list reads are cached


def test_results_survive_heartbeats_but_not_new_results(tmp_path, monkeypatch) -> None:
    """``/api/results`` is thrown away when results, ablations or job keys change, not when a
    worker stamps a heartbeat or progress; ``/api/jobs`` is thrown away on every commit."""
    computed, compute = [], crud.results_table
    monkeypatch.setattr(crud, "results_table", lambda *a: computed.append(1) or compute(*a))
    db = tmp_path / "lbw.db"
    url = f"sqlite:///{db}"
    app = create_app(Settings(runs_dir=tmp_path / "runs", workers=0, database_url=url))
    with TestClient(app) as client:
        assert client.post("/api/ablations", json={"spec": TINY}).status_code == 202
        engine = make_engine(url)
        jobs, results = client.get("/api/jobs").content, client.get("/api/results").content
        assert len(computed) == 1
        with write_session(engine) as session:  # what a worker's heartbeat writes
            job = session.exec(select(Job).where(Job.kind == JobKind.COLLECT)).one()
            job.progress, job.message, job.heartbeat = 0.5, "halfway", utcnow()
        assert client.get("/api/jobs").content != jobs
        assert client.get("/api/results").content == results and len(computed) == 1
        with write_session(engine) as session:
            session.add(BenchResult(key="new", table="table1", variant="ego", suite="ob", success_rate=0.5))
        table = client.get("/api/results").json()
        assert len(computed) == 2 and table["count"] == 1 and table["cells"][0]["mean"] == 50.0
        ablation = client.get("/api/ablations").json()[0]["id"]
        assert client.get(f"/api/results?ablation={ablation}").json()["count"] == 0
        with write_session(engine) as session:  # the result's key becomes one of the ablation's
            job = session.exec(select(Job).where(Job.kind == JobKind.BENCH)).first()
            job.key = "new"
        assert client.get(f"/api/results?ablation={ablation}").json()["count"] == 1
        engine.dispose()


def test_simultaneous_misses_compute_once(tmp_path) -> None:
    db = tmp_path / "lbw.db"
    init_db(make_engine(f"sqlite:///{db}"))
    calls = []

    async def slow_app(scope, receive, send) -> None:
        calls.append(scope["path"])
        await asyncio.sleep(0.05)
        await send(
            {"type": "http.response.start", "status": 200, "headers": [(b"content-type", b"text/plain")]}
        )
        await send({"type": "http.response.body", "body": b"answer"})

    async def burst() -> list[bytes]:
        transport = httpx.ASGITransport(app=ReadCache(slow_app, db))
        async with httpx.AsyncClient(transport=transport, base_url="http://t") as c:
            replies = await asyncio.gather(*(c.get("/api/results") for _ in range(50)))
        return [r.content for r in replies]

    assert asyncio.run(burst()) == [b"answer"] * 50
    assert calls == ["/api/results"]
    assert sqlite_file("sqlite://") is None and sqlite_file(f"sqlite:///{db}") == db


def test_kept_answers_are_sent_gzipped_to_clients_that_accept_it(tmp_path) -> None:
    db = tmp_path / "lbw.db"
    app = create_app(Settings(runs_dir=tmp_path / "runs", workers=0, database_url=f"sqlite:///{db}"))
    with TestClient(app) as client:
        assert client.post("/api/ablations", json={"spec": TINY}).status_code == 202
        plain = client.get("/api/jobs", headers={"Accept-Encoding": "identity"})
        assert len(plain.content) > GZIP_MIN_BYTES and "content-encoding" not in plain.headers
        zipped = client.get("/api/jobs", headers={"Accept-Encoding": "br, gzip"})  # a kept answer
        assert zipped.headers["content-encoding"] == "gzip"
        assert int(zipped.headers["content-length"]) < len(plain.content) / 3
        assert zipped.json() == plain.json()  # httpx decompressed it
        assert "accept-encoding" in zipped.headers["vary"].lower()
        again = client.get("/api/jobs", headers={"Accept-Encoding": "gzip;q=0"})
        assert "content-encoding" not in again.headers and again.content == plain.content


def test_accept_encoding_parsing() -> None:
    def ok(value: str) -> bool:
        return accepts_gzip([(b"accept-encoding", value.encode())])

    assert ok("gzip") and ok("gzip, deflate, br") and ok("br;q=1.0, GZIP;q=0.5") and ok("*")
    assert not ok("identity") and not ok("gzip;q=0") and not ok("br") and not ok("gzip;q=x")
    assert ok("*;q=0, gzip") and not ok("gzip;q=0, *")  # a coding named outright beats *
    assert not accepts_gzip([]) and not accepts_gzip([(b"host", b"gzip")])


def test_waiters_of_an_answer_that_is_not_kept_get_their_own(tmp_path) -> None:
    """Requests waiting on a computation that ends in a 404 (or an error) each run the app
    themselves, at once or staggered; none is left hanging and nothing is kept."""
    db = tmp_path / "lbw.db"
    init_db(make_engine(f"sqlite:///{db}"))
    calls = []

    async def missing_app(scope, receive, send) -> None:
        calls.append(1)
        await asyncio.sleep(0.02)
        await send({"type": "http.response.start", "status": 404, "headers": []})
        await send({"type": "http.response.body", "body": b"no such ablation"})

    async def burst() -> list[int]:
        cache = ReadCache(missing_app, db)
        transport = httpx.ASGITransport(app=cache)
        async with httpx.AsyncClient(transport=transport, base_url="http://t") as c:

            async def get(delay: float) -> int:
                await asyncio.sleep(delay)
                return (await c.get("/api/results?ablation=7")).status_code

            codes = await asyncio.wait_for(asyncio.gather(*(get(k * 0.005) for k in range(30))), 10)
        assert not cache._inflight and not cache._entries
        return codes

    assert asyncio.run(burst()) == [404] * 30
    assert len(calls) >= 2  # the first computation was shared, then each waiter asked alone


def test_a_kept_answer_reaches_no_request_that_the_token_or_the_host_check_refuses(tmp_path) -> None:
    db = tmp_path / "lbw.db"
    settings = Settings(
        runs_dir=tmp_path / "runs",
        workers=0,
        database_url=f"sqlite:///{db}",
        api_token="s3cret",
        trusted_hosts=["testserver"],
    )
    with TestClient(create_app(settings)) as client:
        token = {"Authorization": "Bearer s3cret"}
        for _ in range(2):  # computed, then kept
            assert client.get("/api/jobs", headers=token).status_code == 200
            assert client.get("/api/results", headers=token).status_code == 200
        assert client.get("/api/jobs").status_code == 401
        assert client.get("/api/results").status_code == 401
        assert client.get("/api/jobs", headers={**token, "host": "evil.example"}).status_code == 400
