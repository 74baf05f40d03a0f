"""A cache for the list reads the dashboard polls (``GET /api/jobs``, ``GET /api/results``; and
``GET /api/models``, ``GET /api/datasets``, which read the database alone).

A read costs 10-100 ms of CPU (queries, pydantic, JSON; ``/api/results`` over 1,000 runs is
the dear one), so 200 simultaneous polls would wait seconds for one another on two busy cores.
An answer only changes when what it reads does, and SQLite says when that happened:

- ``/api/jobs`` shows progress and heartbeats, so any commit may change it: ``PRAGMA
  data_version`` on a connection of our own changes whenever another connection commits.
- ``/api/results`` reads bench results, ablations and job keys only: triggers bump its counter in
  ``change_counter`` (``backend/db.py``), so a worker's heartbeat does not throw it away.

A response is kept per (path, query) with the version it was computed at, and simultaneous misses
for the same key wait for one computation instead of making their own. Only complete 200
responses are kept; in-memory databases are not cached. Clients that accept gzip (browsers,
httpx) get the kept body compressed, once per version: a results table of 1,000 runs (with its
CIs and comparisons) is 484 kB as JSON and 29 kB gzipped.
"""

from __future__ import annotations

import asyncio
import gzip
import sqlite3
from collections.abc import Awaitable, Callable, MutableMapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sqlalchemy.engine import make_url

from backend.db import RESULTS_TOPIC

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
App = Callable[[Scope, Receive, Send], Awaitable[None]]
Headers = list[tuple[bytes, bytes]]
Version = int
"""The answer of a path's version query; the cache key already names the path."""
VERSION_QUERIES = {
    "/api/jobs": "PRAGMA data_version",
    "/api/results": f"SELECT n FROM change_counter WHERE topic = '{RESULTS_TOPIC}'",
    # the model and dataset rows (and the jobs they are described by) have no counter: any commit
    "/api/models": "PRAGMA data_version",
    "/api/datasets": "PRAGMA data_version",
}
"""The cached paths, each with the query whose answer changes whenever the path's answer may."""
MAX_ENTRIES = 256
GZIP_MIN_BYTES = 1024
"""Smaller bodies are sent as they are (compressing them saves less than it costs)."""
GZIP_LEVEL = 6


@dataclass
class Entry:
    """A kept 200 response and the version it was computed at; its gzip variant made on demand."""

    version: Version
    headers: Headers
    body: bytes
    _gzipped: tuple[Headers, bytes] | None = field(default=None, repr=False)

    def variant(self, gzip_ok: bool) -> tuple[Headers, bytes]:
        if not gzip_ok or len(self.body) < GZIP_MIN_BYTES:
            return self.headers, self.body
        if self._gzipped is None:
            body = gzip.compress(self.body, GZIP_LEVEL, mtime=0)
            headers = [(k, v) for k, v in self.headers if k != b"content-length"]
            headers += [(b"content-length", str(len(body)).encode()), (b"content-encoding", b"gzip")]
            self._gzipped = (headers, body)
        return self._gzipped


def accepts_gzip(headers: Headers) -> bool:
    """Whether ``Accept-Encoding`` allows gzip: named with a q above 0, or else ``*`` with one."""
    weights: dict[str, float] = {}
    for name, value in headers:
        if name.lower() != b"accept-encoding":
            continue
        for token in value.decode("latin-1").lower().split(","):
            coding, *params = (part.strip() for part in token.split(";"))
            q = next((p[2:] for p in params if p.startswith("q=")), "1")
            try:
                weights[coding] = float(q)
            except ValueError:
                weights[coding] = 0.0  # a weight we cannot read allows nothing
    return weights.get("gzip", weights.get("*", 0.0)) > 0


def sqlite_file(url: str) -> Path | None:
    """The database file of a SQLite URL, ``None`` for other databases and in-memory ones."""
    parsed = make_url(url)
    if parsed.get_backend_name() != "sqlite" or parsed.database in (None, "", ":memory:"):
        return None
    return Path(parsed.database)


class ReadCache:
    """ASGI middleware; ``database`` is the SQLite file the service writes."""

    def __init__(self, app: App, database: Path | None) -> None:
        self.app = app
        self.database = database
        self._conn: sqlite3.Connection | None = None
        self._entries: dict[bytes, Entry] = {}
        self._inflight: dict[tuple[bytes, Version], asyncio.Future] = {}

    def _version(self, path: str) -> Version | None:
        """The path's version now; ``None`` when it cannot be known (no database yet)."""
        if self.database is None or not self.database.exists():
            return None
        if self._conn is None:
            # it runs on the event loop: a busy file answers uncached rather than stalling it
            self._conn = sqlite3.connect(
                self.database, check_same_thread=False, isolation_level=None, timeout=0.05
            )
        try:
            row = self._conn.execute(VERSION_QUERIES[path]).fetchone()
        except sqlite3.OperationalError:  # no counters (not made by init_db), or the file is busy
            return None
        return None if row is None else int(row[0])

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        path = scope.get("path")
        if scope["type"] != "http" or scope["method"] != "GET" or path not in VERSION_QUERIES:
            await self.app(scope, receive, send)
            return
        version = self._version(path)
        if version is None:
            await self.app(scope, receive, send)
            return
        key = path.encode() + b"?" + scope.get("query_string", b"")
        entry = self._entries.get(key)
        if entry is None or entry.version != version:
            computing = self._inflight.get((key, version))
            if computing is None:
                await self._compute(key, version, scope, receive, send)
                return
            entry = await asyncio.shield(computing)
            if entry is None:  # that answer was not a 200 (an unknown ablation, an error): ours alone
                await self.app(scope, receive, send)
                return
        headers, body = entry.variant(accepts_gzip(scope.get("headers", [])))
        await send({"type": "http.response.start", "status": 200, "headers": headers})
        await send({"type": "http.response.body", "body": body})

    async def _compute(
        self, key: bytes, version: Version, scope: Scope, receive: Receive, send: Send
    ) -> None:
        """Run the app for this request, keeping a complete 200 answer for the next ones and
        handing it to the requests that wait for it (``None`` when there is none: an error, a
        cancelled request). The version was read before the computation began, so a commit during
        it makes a miss next time rather than a stale answer kept under the new version."""
        future: asyncio.Future = asyncio.get_running_loop().create_future()
        self._inflight[key, version] = future
        start: Message = {}
        body = bytearray()

        async def capture(message: Message) -> None:
            if message["type"] == "http.response.start":
                message["headers"] = [*message.get("headers", []), (b"vary", b"Accept-Encoding")]
                start.update(message)
            elif message["type"] == "http.response.body":
                body.extend(message.get("body", b""))
            await send(message)

        entry: Entry | None = None
        try:
            await self.app(scope, receive, capture)
            if start.get("status") == 200:
                entry = Entry(version, list(start["headers"]), bytes(body))
                kept = self._entries.get(key)
                if kept is None or kept.version <= version:  # never over a newer answer
                    if len(self._entries) >= MAX_ENTRIES:
                        self._entries.clear()
                    self._entries[key] = entry
        finally:
            if not future.done():
                future.set_result(entry)
            if self._inflight.get((key, version)) is future:
                del self._inflight[key, version]
