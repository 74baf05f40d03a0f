"""Dependencies of the routes: the session of a request and the token check."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Header, HTTPException, Path, Query, Request, Response, status
from pydantic import BaseModel
from sqlalchemy import Engine
from sqlmodel import Session

from backend.core.config import Settings
from backend.read_auth import same_secret, shown_token


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_engine(request: Request) -> Engine:
    return request.app.state.engine


def get_session(engine: Annotated[Engine, Depends(get_engine)]) -> Iterator[Session]:
    """A read session; a route that writes uses ``WriteSessionDep`` and commits once at its end."""
    with Session(engine, expire_on_commit=False) as session:
        yield session


def get_write_session(engine: Annotated[Engine, Depends(get_engine)]) -> Iterator[Session]:
    """One write transaction per request (``BEGIN IMMEDIATE``): what the route does not commit,
    for example because it raised, is rolled back."""
    with Session(engine.execution_options(sqlite_immediate=True), expire_on_commit=False) as session:
        yield session


def json_response(model: BaseModel) -> Response:
    """``model`` as JSON in one pass. A route returning a model has FastAPI dump it to dicts,
    validate those against the response model and serialize them: three passes (20 ms for a
    results table of 1,000 runs). Routes that use this name ``response_model`` for the docs."""
    return Response(model.model_dump_json(), media_type="application/json")


SQL_INT_MAX = 2**63 - 1
"""The largest integer SQLite stores; larger ids and seeds are refused with 422, not a 500."""
IdPath = Annotated[int, Path(ge=0, le=SQL_INT_MAX)]
IdQuery = Annotated[int | None, Query(ge=0, le=SQL_INT_MAX)]
Limit = Annotated[int, Query(ge=1, le=1000)]
Offset = Annotated[int, Query(ge=0, le=SQL_INT_MAX)]

SettingsDep = Annotated[Settings, Depends(get_settings)]
SessionDep = Annotated[Session, Depends(get_session)]
WriteSessionDep = Annotated[Session, Depends(get_write_session)]


def require_token(
    settings: SettingsDep,
    authorization: Annotated[str | None, Header()] = None,
    x_api_token: Annotated[str | None, Header()] = None,
) -> None:
    """With ``LBW_API_TOKEN`` set, a mutating route needs ``Authorization: Bearer <token>`` (or
    ``X-API-Token: <token>``)."""
    expected = settings.token()
    if expected is not None and not same_secret(shown_token(authorization, x_api_token), expected):
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "this route needs the API token (Authorization: Bearer ...)",
            headers={"WWW-Authenticate": "Bearer"},
        )


TokenDep = Depends(require_token)
