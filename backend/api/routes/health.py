"""``/api/health``: is the service up, with how many workers, and the queue's counts."""

from __future__ import annotations

from fastapi import APIRouter, Request

from backend import queue
from backend.api.deps import SessionDep, SettingsDep
from backend.models import Health
from lbw import __version__

router = APIRouter(prefix="/health", tags=["health"])


@router.get("")
def health(request: Request, session: SessionDep, settings: SettingsDep) -> Health:
    pool = getattr(request.app.state, "pool", None)
    return Health(
        status="ok",
        version=__version__,
        executor=settings.executor,
        workers=pool.alive() if pool is not None else 0,
        queue=queue.counts(session),
        token_required=settings.token() is not None,
    )
