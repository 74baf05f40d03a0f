"""``/api/session``: a browser signs in with the API token once and gets the read session cookie
(``backend.read_auth``) that its images, links and the Rerun viewer carry; ``DELETE`` signs out."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Response, status
from pydantic import BaseModel, ConfigDict, Field

from backend.api.deps import SettingsDep
from backend.api.responses import errors
from backend.read_auth import SESSION_COOKIE, same_secret, session_value

router = APIRouter(prefix="/session", tags=["session"])


class SignIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    token: str = Field(min_length=1, max_length=512, description="the service's LBW_API_TOKEN")


class SessionState(BaseModel):
    token_required: bool
    """Whether the service runs with a token (without one, every read and write is open)."""
    signed_in: bool


@router.post("", responses=errors(401, 413))
def sign_in(body: SignIn, response: Response, settings: SettingsDep) -> SessionState:
    expected = settings.token()
    if expected is None:
        return SessionState(token_required=False, signed_in=True)
    if not same_secret(body.token, expected):
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED, "wrong API token", headers={"WWW-Authenticate": "Bearer"}
        )
    response.set_cookie(
        SESSION_COOKIE,
        session_value(expected),
        httponly=True,
        samesite="strict",
        path="/",
        max_age=30 * 86400,
    )
    return SessionState(token_required=True, signed_in=True)


@router.delete("")
def sign_out(response: Response, settings: SettingsDep) -> SessionState:
    response.delete_cookie(SESSION_COOKIE, path="/", httponly=True, samesite="strict")
    return SessionState(token_required=settings.token() is not None, signed_in=False)
