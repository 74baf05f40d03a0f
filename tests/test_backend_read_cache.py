"""The read cache: list polls are served from memory until the database changes."""

from __future__ import annotations

import asyncio

import httpx
from fastapi.testclient import TestClient

from backend.core.config import Settings
from backend.main import create_app
from backend.read_cache import ReadCache, sqlite_file

TINY = {
    "variants": ["ego"],
    "budgets": [0.1],
    "suites": ["nc-empty"],
    "episodes": 1,
    "validate_models": False,
}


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


def test_simultaneous_misses_compute_once(tmp_path) -> None:
    db = tmp_path / "lbw.db"
    db.touch()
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
