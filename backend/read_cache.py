"""A cache for the list reads the dashboard polls (``GET /api/jobs``, ``GET /api/results``).

A read costs 7-12 ms of CPU (queries, pydantic, JSON), so 200 simultaneous polls wait seconds for
one another on two busy cores. The answer only changes when the database does, and SQLite says
when that happened: ``PRAGMA data_version`` on a connection of our own changes whenever any other
connection (the API's, a worker's) commits. So a response is kept per (path, query) and
``data_version``, and simultaneous misses for the same key wait for one computation instead of
making their own. Only complete 200 responses are kept; in-memory databases are not cached.
"""

from __future__ import annotations

import asyncio
import sqlite3
from collections.abc import Awaitable, Callable, MutableMapping
from pathlib import Path
from typing import Any

from sqlalchemy.engine import make_url

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
App = Callable[[Scope, Receive, Send], Awaitable[None]]
CACHED_PATHS = frozenset({"/api/jobs", "/api/results"})
MAX_ENTRIES = 256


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
        self._version = -1
        self._entries: dict[bytes, tuple[int, list[tuple[bytes, bytes]], bytes]] = {}
        self._inflight: dict[bytes, asyncio.Future] = {}

    def _data_version(self) -> int | None:
        if self.database is None or not self.database.exists():
            return None
        if self._conn is None:
            self._conn = sqlite3.connect(self.database, check_same_thread=False)
        return int(self._conn.execute("PRAGMA data_version").fetchone()[0])

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] != "GET" or scope["path"] not in CACHED_PATHS:
            await self.app(scope, receive, send)
            return
        version = self._data_version()
        if version is None:
            await self.app(scope, receive, send)
            return
        if version != self._version:
            self._entries.clear()
            self._version = version
        key = scope["path"].encode() + b"?" + scope.get("query_string", b"")
        entry = self._entries.get(key)
        if entry is None and key in self._inflight:
            entry = await asyncio.shield(self._inflight[key])  # None: it was not cacheable
        if entry is not None:
            await _replay(entry, send)
        else:
            await self._compute(key, scope, receive, send)

    async def _compute(self, key: bytes, scope: Scope, receive: Receive, send: Send) -> None:
        """Run the app for this request, keeping a complete 200 answer for the next ones."""
        future: asyncio.Future = asyncio.get_running_loop().create_future()
        self._inflight[key] = future
        start: Message = {}
        body = bytearray()

        async def capture(message: Message) -> None:
            if message["type"] == "http.response.start":
                start.update(message)
            elif message["type"] == "http.response.body":
                body.extend(message.get("body", b""))
            await send(message)

        entry = None
        try:
            await self.app(scope, receive, capture)
            if start.get("status") == 200:
                entry = (200, list(start.get("headers", [])), bytes(body))
                if len(self._entries) < MAX_ENTRIES:
                    self._entries[key] = entry
        finally:
            del self._inflight[key]
            future.set_result(entry)


async def _replay(entry: tuple[int, list[tuple[bytes, bytes]], bytes], send: Send) -> None:
    status, headers, body = entry
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})
