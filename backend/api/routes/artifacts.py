"""``/api/artifacts/{path}``: downloads (recordings, checkpoints, meta.json) from runs/ only;
``POST /api/artifacts/verify``: every stored artifact checked against its digests."""

from __future__ import annotations

from pathlib import Path, PurePosixPath

from fastapi import APIRouter
from fastapi.responses import FileResponse

from backend.api.deps import SettingsDep, TokenDep, WriteSessionDep
from backend.api.responses import errors
from backend.errors import NotFound
from backend.models import ArtifactsVerified
from backend.verify import verify_artifacts

router = APIRouter(prefix="/artifacts", tags=["artifacts"])


def confined(root: Path, rel: str) -> Path:
    """The file ``rel`` names under ``root``; ``NotFound`` for anything else: absolute paths,
    ``..`` parts, backslashes, NUL, symlinks that lead out, folders, the database files."""
    pure = PurePosixPath(rel)
    if not rel or "\x00" in rel or "\\" in rel or pure.is_absolute() or ".." in pure.parts:
        raise NotFound("artifact", rel)
    base = root.resolve()
    try:
        path = (base / pure).resolve()
        found = path.is_relative_to(base) and path.is_file() and not path.name.startswith("lbw.db")
    except OSError:  # a name the file system refuses (too long, ...) names no artifact
        found = False
    if not found:
        raise NotFound("artifact", rel)
    return path


@router.post("/verify", dependencies=[TokenDep], responses=errors(401, 413))
def verify(session: WriteSessionDep) -> ArtifactsVerified:
    """Hash every dataset, model and bench result the database points to and compare with the
    digests recorded when each was made; a changed or missing one is invalidated (its row goes,
    its step runs again when an ablation needs it; its files stay where they are)."""
    verified = verify_artifacts(session)
    session.commit()
    return verified


@router.get("/{path:path}", responses=errors(404))
def download(path: str, settings: SettingsDep) -> FileResponse:
    return FileResponse(confined(settings.runs_dir, path))
