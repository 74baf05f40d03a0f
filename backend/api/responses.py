"""The error answers a route can give besides its own and FastAPI's 422, declared in the OpenAPI
schema (``responses=errors(404, ...)``), so the schema and the answers agree."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel


class ErrorMessage(BaseModel):
    """The body of every error answer but a 422: what went wrong, in words."""

    detail: str


_WHY = {
    400: "The Host header is not a name this service answers to (LBW_TRUSTED_HOSTS).",
    401: "The API token is missing or wrong (the service runs with LBW_API_TOKEN set).",
    404: "Nothing by that id or path.",
    409: "The row's current state does not allow it (e.g. cancelling a finished job).",
    413: "The request body is larger than LBW_MAX_BODY_BYTES.",
}


def errors(*codes: int) -> dict[int | str, dict[str, Any]]:
    """The ``responses`` of a route that can answer ``codes``."""
    json_body = {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorMessage"}}}
    # the content says JSON also on routes whose own answer is text (a job's log)
    return {code: {"model": ErrorMessage, "description": _WHY[code], "content": json_body} for code in codes}
