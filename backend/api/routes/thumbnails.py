"""``/api/episodes/{id}/thumbnail``: a small PNG of a recorded episode (the map around its path)."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse

from backend import thumbnails
from backend.api.deps import IdPath, SessionDep, SettingsDep
from backend.api.responses import errors
from backend.db import get_row
from backend.errors import NotFound
from backend.models import Episode

router = APIRouter(prefix="/episodes", tags=["episodes"])


@router.get("/{episode_id}/thumbnail", response_class=FileResponse, responses=errors(404))
def episode_thumbnail(episode_id: IdPath, session: SessionDep, settings: SettingsDep) -> FileResponse:
    """404 when the episode has no recording (or its file is gone)."""
    episode = get_row(session, Episode, episode_id, "episode")
    recording = Path(episode.recording) if episode.recording else None
    if recording is None or not recording.is_file():
        raise NotFound("recording of episode", episode_id)
    town = str(episode.extra.get("town") or "Town02")
    path = thumbnails.thumbnail(settings.runs_dir, recording, town, episode.outcome)
    return FileResponse(path, media_type="image/png", headers={"Cache-Control": "max-age=3600"})
