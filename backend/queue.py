"""The job table as a durable queue: a narrow set of functions on a session.

Every function runs inside the caller's transaction, so a request (or a worker's step) that does
several things commits all of them or none. Claiming is one ``UPDATE ... RETURNING`` statement:
SQLite runs it under its single write lock, so two claimers never get the same job.

Lifecycle: ``queued -> running -> succeeded | failed | cancelled``; a running job whose worker
stopped heart-beating goes back to ``queued`` (until ``max_attempts`` claims) or to ``failed``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from datetime import datetime, timedelta
from enum import StrEnum
from typing import Any

from sqlalchemy import and_, exists, func, update
from sqlalchemy.orm import aliased
from sqlmodel import Session, col, select

from backend.db import get_row
from backend.errors import Conflict
from backend.models import TERMINAL, Job, JobDep, JobKind, JobStatus, row_id, utcnow

log = logging.getLogger(__name__)


class Signal(StrEnum):
    """What a heartbeat tells the worker."""

    CONTINUE = "continue"
    CANCEL = "cancel"
    LOST = "lost"
    """The job is no longer this worker's (re-queued after a missed heartbeat, or gone)."""


@dataclass(frozen=True)
class Reaped:
    job: Job
    requeued: bool


def enqueue(
    session: Session,
    *,
    kind: JobKind,
    params: dict[str, Any],
    key: str | None = None,
    label: str = "",
    tags: dict[str, Any] | None = None,
    deps: list[int] = (),  # type: ignore[assignment]
    ablation_id: int | None = None,
    max_attempts: int = 3,
    status: JobStatus = JobStatus.QUEUED,
) -> Job:
    job = Job(
        kind=kind,
        key=key,
        label=label,
        params=params,
        tags=tags or {},
        ablation_id=ablation_id,
        max_attempts=max_attempts,
        status=status,
    )
    session.add(job)
    session.flush()
    for dep in dict.fromkeys(deps):
        session.add(JobDep(job_id=row_id(job), dep_id=dep))
    session.flush()
    return job


def get(session: Session, job_id: int) -> Job:
    return get_row(session, Job, job_id, "job")


_IN_CHUNK = 5_000  # ids per IN (...) list: far below any database's limit on bound parameters


def deps_of(session: Session, job_ids: list[int]) -> dict[int, list[int]]:
    out: dict[int, list[int]] = {i: [] for i in job_ids}
    for start in range(0, len(job_ids), _IN_CHUNK):
        chunk = job_ids[start : start + _IN_CHUNK]
        rows = session.execute(
            select(col(JobDep.job_id), col(JobDep.dep_id))
            .where(col(JobDep.job_id).in_(chunk))
            .order_by(col(JobDep.dep_id))
        )
        for job_id, dep_id in rows:
            out[job_id].append(dep_id)
    return out


def claim(session: Session, worker: str) -> Job | None:
    """Atomically take the oldest queued step whose dependencies all succeeded and whose step key
    no other job is running (the second one then finds the artifact cached)."""
    dep_job, other = aliased(Job), aliased(Job)
    blocked = exists().where(
        col(JobDep.job_id) == col(Job.id),
        col(JobDep.dep_id) == col(dep_job.id),
        col(dep_job.status) != JobStatus.SUCCEEDED,
    )
    same_key_running = exists().where(
        col(other.key) == col(Job.key),
        col(other.status) == JobStatus.RUNNING,
        col(other.id) != col(Job.id),
    )
    pick = (
        select(Job.id)
        .where(Job.status == JobStatus.QUEUED, Job.kind != JobKind.ABLATION, ~blocked, ~same_key_running)
        .order_by(col(Job.id))
        .limit(1)
        .scalar_subquery()
    )
    now = utcnow()
    stmt = (
        update(Job)
        .where(col(Job.id) == pick, col(Job.status) == JobStatus.QUEUED)
        .values(
            status=JobStatus.RUNNING,
            worker=worker,
            attempts=Job.attempts + 1,
            heartbeat=now,
            started_at=now,
            progress=0.0,
            message="started",
            error=None,
            traceback=None,
        )
        .returning(Job)
        .execution_options(synchronize_session=False)
    )
    job = session.scalars(stmt).first()
    if job is not None:
        log.info("%s claimed job %s (%s), attempt %s", worker, job.id, job.label, job.attempts)
    return job


def _owned(session: Session, job_id: int, worker: str) -> Job | None:
    job = session.get(Job, job_id, populate_existing=True)
    if job is None or job.status != JobStatus.RUNNING or job.worker != worker:
        return None
    return job


def heartbeat(
    session: Session,
    job_id: int,
    worker: str,
    *,
    progress: float | None = None,
    message: str | None = None,
    pid: int | None = None,
    node: str | None = None,
) -> Signal:
    """Stamp a running job (and its progress, process and node); tells the worker whether to go
    on."""
    job = _owned(session, job_id, worker)
    if job is None:
        return Signal.LOST
    job.heartbeat = utcnow()
    if progress is not None:
        value = float(progress)
        job.progress = min(max(value, 0.0), 1.0) if math.isfinite(value) else job.progress
    if message is not None:
        job.message = message[:500]
    if pid is not None:
        job.pid = pid
    if node is not None:
        job.node = node[:200]
    return Signal.CANCEL if job.cancel_requested else Signal.CONTINUE


def finish(session: Session, job_id: int, worker: str, result: dict[str, Any]) -> Job | None:
    """Mark a worker's job succeeded; ``None`` when the job is no longer the worker's."""
    job = _owned(session, job_id, worker)
    if job is None:
        return None
    job.status, job.result, job.progress = JobStatus.SUCCEEDED, result, 1.0
    job.message, job.finished_at, job.heartbeat = "done", utcnow(), None
    return job


def fail(
    session: Session,
    job_id: int,
    worker: str | None,
    error: str,
    tb: str | None = None,
    *,
    status: JobStatus = JobStatus.FAILED,
) -> Job | None:
    """Mark a job failed (or cancelled) with the reason; with ``worker`` only if it still owns it."""
    job = (
        session.get(Job, job_id, populate_existing=True)
        if worker is None
        else _owned(session, job_id, worker)
    )
    if job is None or job.status in TERMINAL:
        return None
    job.status, job.error, job.traceback = status, error, tb
    job.message, job.finished_at, job.heartbeat = error.splitlines()[0][:500] if error else "", utcnow(), None
    return job


def release(
    session: Session, job_id: int, worker: str, reason: str, *, spend_attempt: bool = False
) -> Job | None:
    """Give a job back to the queue: without spending its attempt (a clean shutdown), or spending
    it (``spend_attempt``: a job process killed from outside, so a job killed on every attempt
    still ends; the worker retries such a kill once, on the job's first attempt)."""
    job = _owned(session, job_id, worker)
    if job is None:
        return None
    if job.cancel_requested:
        return fail(session, job_id, worker, "cancelled", status=JobStatus.CANCELLED)
    job.status, job.worker, job.pid, job.heartbeat = JobStatus.QUEUED, None, None, None
    if not spend_attempt:
        job.attempts = max(job.attempts - 1, 0)
    job.message = f"re-queued: {reason}"
    return job


def request_cancel(session: Session, job_id: int) -> Job:
    """Cancel a queued job now; ask the worker of a running one to kill it (it then says
    ``cancelled``). Finished jobs cannot be cancelled."""
    job = get(session, job_id)
    if job.status in TERMINAL:
        raise Conflict(f"job {job_id} is already {job.status}")
    if job.status == JobStatus.QUEUED or job.kind == JobKind.ABLATION:
        job.status, job.finished_at, job.message = JobStatus.CANCELLED, utcnow(), "cancelled"
        job.error = "cancelled"
    else:
        job.cancel_requested, job.message = True, "cancelling"
    return job


def reap_stale(session: Session, stale_after_s: float, now: datetime | None = None) -> list[Reaped]:
    """Running jobs whose heartbeat is older than ``stale_after_s``: re-queued while attempts are
    left, otherwise failed with the reason (cancelled when a cancel was pending)."""
    now = now or utcnow()
    cutoff = now - timedelta(seconds=stale_after_s)
    stale = session.exec(
        select(Job).where(
            Job.status == JobStatus.RUNNING, Job.kind != JobKind.ABLATION, col(Job.heartbeat) < cutoff
        )
    ).all()
    out = []
    for job in stale:
        age = (now - job.heartbeat).total_seconds() if job.heartbeat else float("inf")
        reason = f"worker {job.worker} stopped heart-beating ({age:.0f} s ago) on attempt {job.attempts}"
        if job.cancel_requested:
            fail(session, row_id(job), None, f"cancelled ({reason})", status=JobStatus.CANCELLED)
            out.append(Reaped(job, requeued=False))
        elif job.attempts < job.max_attempts:
            job.status, job.worker, job.pid, job.heartbeat = JobStatus.QUEUED, None, None, None
            job.message = f"re-queued: {reason}"
            log.warning("job %s re-queued: %s", job.id, reason)
            out.append(Reaped(job, requeued=True))
        else:
            fail(session, row_id(job), None, f"{reason}; gave up after {job.attempts} attempts")
            log.warning("job %s failed: %s", job.id, reason)
            out.append(Reaped(job, requeued=False))
    return out


def fail_dependants(session: Session, job: Job) -> list[Job]:
    """Fail (transitively) the queued jobs that need ``job``, naming it as the reason; a cancelled
    job's dependants are cancelled."""
    out, frontier = [], [job]
    while frontier:
        cause = frontier.pop()
        rows = session.exec(
            select(Job)
            .join(JobDep, and_(col(JobDep.job_id) == col(Job.id), col(JobDep.dep_id) == cause.id))
            .where(col(Job.status).in_([JobStatus.QUEUED]))
        ).all()
        for dep in rows:
            why = f"dependency {cause.id} ({cause.label}) {cause.status}"
            cancelled = cause.status == JobStatus.CANCELLED
            reason = why if cancelled or not cause.error else f"{why}: {cause.error}"
            status = JobStatus.CANCELLED if cancelled else JobStatus.FAILED
            fail(session, row_id(dep), None, reason, status=status)
            out.append(dep)
            frontier.append(dep)
    return out


def succeed_same_key(session: Session, job: Job) -> list[Job]:
    """Queued jobs of the same step as the succeeded ``job`` succeed too, without running. A job
    without a key is the same step as no other."""
    if job.key is None:
        return []
    rows = session.exec(
        select(Job).where(Job.key == job.key, Job.id != job.id, Job.status == JobStatus.QUEUED)
    ).all()
    out = []
    for twin in rows:
        twin.status, twin.result, twin.progress = JobStatus.SUCCEEDED, job.result, 1.0
        twin.message, twin.finished_at = f"cached: same step as job {job.id}", utcnow()
        out.append(twin)
    return out


def find_succeeded(session: Session, key: str) -> Job | None:
    """The latest succeeded job of a step, if any (its result is the cached one)."""
    return session.exec(
        select(Job).where(Job.key == key, Job.status == JobStatus.SUCCEEDED).order_by(col(Job.id).desc())
    ).first()


def counts(session: Session) -> dict[str, int]:
    rows = session.exec(select(Job.status, func.count()).group_by(Job.status)).all()
    out = {str(s): 0 for s in JobStatus}
    out.update({str(s): n for s, n in rows})
    return out
