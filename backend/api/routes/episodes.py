"""``/api/episodes``: the episodes behind one bench result, with their recordings."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, Query
from sqlmodel import col, select

from backend.api.deps import SQL_INT_MAX, SessionDep, SettingsDep
from backend.api.responses import errors
from backend.db import get_row
from backend.models import BenchResult, Episode, EpisodePublic, EpisodesPublic

router = APIRouter(prefix="/episodes", tags=["episodes"])


def recording_url(runs_dir: Path, recording: str | None) -> str | None:
    if not recording:
        return None
    path = Path(recording)
    try:
        rel = path.resolve().relative_to(runs_dir.resolve())
    except ValueError:
        return None
    return f"/api/artifacts/{rel.as_posix()}"


@router.get("", responses=errors(404))
def list_episodes(
    result: Annotated[int, Query(ge=0, le=SQL_INT_MAX)], session: SessionDep, settings: SettingsDep
) -> EpisodesPublic:
    get_row(session, BenchResult, result, "result")
    rows = session.exec(select(Episode).where(Episode.result_id == result).order_by(col(Episode.id))).all()
    data = [
        EpisodePublic.model_validate(
            e, update={"recording_url": recording_url(settings.runs_dir, e.recording), **_diagnostics(e)}
        )
        for e in rows
    ]
    return EpisodesPublic(data=data, count=len(data))


def _diagnostics(e: Episode) -> dict[str, Any]:
    """The collision records and turn deviations of an episode recorded before they had columns
    (they came in ``extra`` then)."""
    return {
        name: e.extra[name]
        for name in ("collision_events", "turn_deviation")
        if not getattr(e, name) and e.extra.get(name)
    }
