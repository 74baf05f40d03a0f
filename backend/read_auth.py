"""Reads behind the API token (``LBW_API_TOKEN``): with a token set, every ``/api`` route but
``/api/health`` and the sign-in route needs it, reads too (jobs with their params and
tracebacks, logs, results, episodes, artifacts with the checkpoints).

A read may show the token three ways: ``Authorization: Bearer <token>``, ``X-API-Token``, or the
session cookie that ``POST /api/session`` sets for a browser (an ``<img>``, a download link and
the Rerun viewer send no headers of their own). The cookie is ``HttpOnly`` and
``SameSite=Strict`` and holds an HMAC of the token, not the token: it opens reads only. Routes
that change something still need the token itself in a header (``backend.api.deps.TokenDep``),
so a page on another site cannot make the browser act with the cookie.

Pure ASGI middleware, outside the read cache, so a kept answer is never served to a request
without the token.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import secrets
from http.cookies import SimpleCookie
from typing import Any

Scope = dict[str, Any]
SESSION_COOKIE = "lbw_session"
OPEN_PATHS = frozenset({"/api/health", "/api/session"})
"""Answered without the token: the liveness check and the sign-in itself."""


def session_value(token: str) -> str:
    """What the session cookie holds for ``token``: an HMAC of it, so the cookie is not the token."""
    return hmac.new(token.encode(), b"lbw-lab read session", hashlib.sha256).hexdigest()


def shown_token(authorization: str | None, x_api_token: str | None) -> str | None:
    """The token a request shows: ``Authorization: Bearer <token>``, else ``X-API-Token``."""
    if authorization and authorization.lower().startswith("bearer "):
        return authorization[7:].strip()
    return x_api_token


def same_secret(given: str | None, expected: str) -> bool:
    """Whether ``given`` is ``expected`` (the token, or the session cookie's value), in constant
    time."""
    return given is not None and secrets.compare_digest(given.encode(), expected.encode())


def may_read(headers: dict[bytes, bytes], token: str) -> bool:
    """Whether a request shows ``token`` (a header) or its session cookie."""

    def header(name: bytes) -> str | None:
        value = headers.get(name)
        return value.decode("latin-1") if value is not None else None

    if same_secret(shown_token(header(b"authorization"), header(b"x-api-token")), token):
        return True
    cookie = SimpleCookie()
    try:
        cookie.load(headers.get(b"cookie", b"").decode("latin-1"))
    except Exception:  # a malformed Cookie header shows no session
        return False
    session = cookie.get(SESSION_COOKIE)
    return same_secret(session.value if session is not None else None, session_value(token))


class ReadAuth:
    """401 for an ``/api`` request (HTTP or websocket) that shows neither the token nor its session
    cookie; everything else (the dashboard's files, ``/docs``, ``/openapi.json``) passes."""

    def __init__(self, app: Any, token: str) -> None:
        self.app, self.token = app, token

    async def __call__(self, scope: Scope, receive: Any, send: Any) -> None:
        path = scope.get("path", "")
        guarded = scope["type"] in ("http", "websocket") and (path == "/api" or path.startswith("/api/"))
        if not guarded or path.rstrip("/") in OPEN_PATHS:
            await self.app(scope, receive, send)
            return
        if may_read(dict(scope.get("headers") or []), self.token):
            await self.app(scope, receive, send)
            return
        if scope["type"] == "websocket":
            await send({"type": "websocket.close", "code": 1008})
            return
        detail = "this service needs its API token (LBW_API_TOKEN): Authorization: Bearer ..., or sign in"
        body = json.dumps({"detail": detail, "message": detail}).encode()
        headers = [
            (b"content-type", b"application/json"),
            (b"content-length", str(len(body)).encode()),
            (b"www-authenticate", b"Bearer"),
        ]
        await send({"type": "http.response.start", "status": 401, "headers": headers})
        await send({"type": "http.response.body", "body": body})
