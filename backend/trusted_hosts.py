"""The Host header check (``Settings.trusted_hosts``): a request whose Host is not a name this
service answers to gets a 400 at once. It stops DNS rebinding, where a web page in a local
browser renames its own site to 127.0.0.1 and drives a service bound there."""

from __future__ import annotations

import json
from typing import Any

Scope = dict[str, Any]


def host_name(header: str) -> str:
    """The name of a Host header, without its port (``[::1]:8000`` -> ``::1``)."""
    if header.startswith("["):
        return header[1 : header.find("]")] if "]" in header else header
    return header.rsplit(":", 1)[0] if header.count(":") == 1 else header


class TrustedHosts:
    """Pure ASGI middleware: HTTP and websocket requests with another Host than ``allowed`` (names,
    ``*.example.org`` for a domain's subdomains, ``*`` for any) get a 400 with a JSON reason."""

    def __init__(self, app: Any, allowed: list[str]) -> None:
        self.app = app
        self.any = "*" in allowed
        self.names = {a.lower() for a in allowed if not a.startswith("*")}
        self.domains = tuple(a[1:].lower() for a in allowed if a.startswith("*."))

    def trusted(self, header: str) -> bool:
        name = host_name(header).lower()
        return self.any or name in self.names or name.endswith(self.domains)

    async def __call__(self, scope: Scope, receive: Any, send: Any) -> None:
        if scope["type"] not in ("http", "websocket") or self.any:
            await self.app(scope, receive, send)
            return
        header = dict(scope.get("headers") or []).get(b"host", b"").decode("latin-1")
        if self.trusted(header):
            await self.app(scope, receive, send)
            return
        detail = f"host {host_name(header)!r} is not a name this service answers to (LBW_TRUSTED_HOSTS)"
        body = json.dumps({"detail": detail}).encode()
        headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
        if scope["type"] == "websocket":
            await send({"type": "websocket.close", "code": 1008})
            return
        await send({"type": "http.response.start", "status": 400, "headers": headers})
        await send({"type": "http.response.body", "body": body})
