"""``/api/ablations``: submit a spec or a preset; it becomes jobs with dependencies."""

from __future__ import annotations

from fastapi import APIRouter, status
from sqlmodel import col, select

from backend import crud
from backend.api.deps import IdPath, Limit, Offset, SessionDep, SettingsDep, TokenDep, WriteSessionDep
from backend.api.responses import errors
from backend.models import Ablation, AblationCreate, AblationPublic

router = APIRouter(prefix="/ablations", tags=["ablations"])


@router.post("", status_code=status.HTTP_202_ACCEPTED, dependencies=[TokenDep], responses=errors(401, 413))
def create_ablation(body: AblationCreate, session: WriteSessionDep, settings: SettingsDep) -> AblationPublic:
    """Queue an ablation: its steps become jobs (steps that already succeeded are not rerun); the
    ablation's own job finishes when they do, with the paper's tables as its result."""
    ablation = crud.submit_ablation(
        session,
        body.resolved(),
        preset=body.preset,
        name=body.name,
        max_attempts=settings.max_attempts,
        max_steps=settings.max_ablation_steps,
    )
    public = crud.ablations_public(session, [ablation])[0]
    session.commit()
    return public


@router.get("")
def list_ablations(session: SessionDep, limit: Limit = 50, offset: Offset = 0) -> list[AblationPublic]:
    rows = session.exec(select(Ablation).order_by(col(Ablation.id).desc()).offset(offset).limit(limit)).all()
    return crud.ablations_public(session, rows)


@router.get("/{ablation_id}", responses=errors(404))
def get_ablation(ablation_id: IdPath, session: SessionDep) -> AblationPublic:
    return crud.ablations_public(session, [crud.get_ablation(session, ablation_id)])[0]
