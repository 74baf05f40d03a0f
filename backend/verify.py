"""Check every artifact the database points to against the digests recorded when it was made
(``POST /api/artifacts/verify``; lbw.digests).

A dataset, model or bench result whose files changed or went missing is invalidated: its row
leaves the database (a bench result with its episodes, so the tables stop counting it), its job
says why, and the next ablation that needs the step runs it again (``crud.create_ablation``
reuses a step only when its artifact is intact). Nothing on disk is deleted here. An artifact
made before digests existed is recorded now.
"""

from __future__ import annotations

import logging
from collections import Counter
from typing import Any

from sqlmodel import Session, col, delete, select

from backend.models import ArtifactCheck, ArtifactsVerified, BenchResult, Dataset, Episode, Job, Model
from lbw import digests
from lbw.steps import step_from_dict

log = logging.getLogger(__name__)
TABLES: tuple[tuple[str, Any], ...] = (("collect", Dataset), ("train", Model), ("bench", BenchResult))


def _check(kind: str, row: Any, job: Job | None) -> ArtifactCheck:
    found = ArtifactCheck(kind=kind, key=row.key, job_id=row.job_id, status="ok")
    verdict = digests.check(kind, row.key)
    if verdict.status == "changed":
        return found.model_copy(update={"status": "changed", "detail": verdict.detail})
    if job is None:  # nothing says what its files are: only a recorded digest could tell
        detail = "no job describes its step"
        return found.model_copy(
            update={"status": "ok" if verdict.status == "ok" else "unchecked", "detail": detail}
        )
    step = step_from_dict(kind, job.params)
    files = step.artifact_files()
    if not files:
        return found.model_copy(update={"status": "missing", "detail": "its files are gone"})
    if verdict.status == "unrecorded":
        digests.record(kind, row.key, files)
        return found.model_copy(update={"status": "recorded"})
    return found


def _invalidate(session: Session, row: Any, check: ArtifactCheck) -> None:
    if isinstance(row, BenchResult):
        session.exec(delete(Episode).where(col(Episode.result_id) == row.id))  # type: ignore[call-overload]
    session.delete(row)
    if check.job_id is not None and (job := session.get(Job, check.job_id)) is not None:
        job.message = f"artifact invalidated by verify: {check.status} ({check.detail})"[:500]


def verify_artifacts(session: Session) -> ArtifactsVerified:
    """Check (and, where changed or missing, invalidate) every stored artifact row."""
    checks: list[ArtifactCheck] = []
    for kind, table in TABLES:
        for row in session.exec(select(table).order_by(col(table.id))).all():
            job = session.get(Job, row.job_id) if row.job_id is not None else None
            try:
                check = _check(kind, row, job)
            except (OSError, ValueError) as exc:
                check = ArtifactCheck(
                    kind=kind,
                    key=row.key,
                    job_id=row.job_id,
                    status="missing",
                    detail=f"{type(exc).__name__}: {exc}",
                )
            if check.status in ("changed", "missing"):
                log.warning("artifact %s %s %s: %s", kind, row.key, check.status, check.detail)
                _invalidate(session, row, check)
            checks.append(check)
    counts = Counter(c.status for c in checks)
    problems = [c for c in checks if c.status in ("changed", "missing")]
    return ArtifactsVerified(checked=len(checks), counts=dict(counts), problems=problems)
