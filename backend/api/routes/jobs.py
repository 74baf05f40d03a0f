"""``/api/jobs``: the queue, one job, its log, cancelling."""

from __future__ import annotations

from fastapi import APIRouter, Response
from fastapi.responses import PlainTextResponse

from backend import crud, queue
from backend.api.deps import (
    IdPath,
    IdQuery,
    Limit,
    Offset,
    SessionDep,
    SettingsDep,
    TokenDep,
    WriteSessionDep,
    json_response,
)
from backend.api.responses import errors
from backend.curves import JobCurve, job_curve
from backend.models import JobKind, JobPublic, JobsPublic, JobStatus

router = APIRouter(prefix="/jobs", tags=["jobs"])

LOG_CHUNK = 1 << 20
"""The most log bytes one request returns [bytes]."""


@router.get("", response_model=JobsPublic)
def list_jobs(
    session: SessionDep,
    status: JobStatus | None = None,
    kind: JobKind | None = None,
    ablation: IdQuery = None,
    limit: Limit = 200,
    offset: Offset = 0,
) -> Response:
    jobs = crud.list_jobs(session, status=status, kind=kind, ablation=ablation, limit=limit, offset=offset)
    return json_response(jobs)


@router.get("/{job_id}", responses=errors(404))
def get_job(job_id: IdPath, session: SessionDep) -> JobPublic:
    return crud.job_public(session, [queue.get(session, job_id)])[0]


@router.get("/{job_id}/curve", responses=errors(404))
def get_curve(job_id: IdPath, session: SessionDep, settings: SettingsDep) -> JobCurve:
    """A training job's curve: the loss per ``loss_curve_every`` steps and the rows per epoch
    (train and validation L1) of each stage (a refurbished model's ``"ego model"`` first), as
    far as the job got; ``live`` while it runs, so a page polls until it is false. Empty
    ``stages`` for a job that trains nothing."""
    return job_curve(queue.get(session, job_id), settings.logs_dir)


@router.get("/{job_id}/log", response_class=PlainTextResponse, responses=errors(404))
def get_log(
    job_id: IdPath, session: SessionDep, settings: SettingsDep, offset: Offset = 0
) -> PlainTextResponse:
    """The job's log from byte ``offset`` (the worker's lines, then the step's own output); the
    ``X-Log-Size`` header gives the offset to ask for next."""
    queue.get(session, job_id)
    path = settings.logs_dir / f"{job_id}.log"
    if not path.is_file():
        return PlainTextResponse("", headers={"X-Log-Size": "0"})
    with open(path, "rb") as f:
        f.seek(offset)
        data = f.read(LOG_CHUNK)
    return PlainTextResponse(data.decode(errors="replace"), headers={"X-Log-Size": str(offset + len(data))})


@router.post("/{job_id}/cancel", dependencies=[TokenDep], responses=errors(401, 404, 409, 413))
def cancel_job(job_id: IdPath, session: WriteSessionDep) -> JobPublic:
    """Cancel a job: a queued one at once; a running one's process is killed by its worker within
    a heartbeat, and then it says ``cancelled``. An ablation cancels its unfinished steps."""
    job = crud.cancel_job(session, job_id)
    public = crud.job_public(session, [job])[0]
    session.commit()
    return public
