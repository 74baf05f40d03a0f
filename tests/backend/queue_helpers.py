"""Jobs put in place for the queue tests (tests/backend/test_backend_queue*.py): enqueued, claimed,
read back, or set into a state directly."""

from __future__ import annotations

from backend import queue
from backend.db import read_session, write_session
from backend.models import Job, JobKind


def _enqueue(engine, n=1, **kw) -> list[int]:
    with write_session(engine) as s:
        return [
            queue.enqueue(
                s,
                kind=kw.get("kind", JobKind.TRAIN),
                params={"i": i},
                key=kw.get("key", f"k{i}"),
                label=f"job {i}",
                deps=kw.get("deps", []),
                max_attempts=kw.get("max_attempts", 3),
            ).id
            for i in range(n)
        ]


def _claim(engine, worker="w"):
    with write_session(engine) as s:
        return queue.claim(s, worker)


def _get(engine, job_id) -> Job:
    with read_session(engine) as s:
        return s.get(Job, job_id)


def _set(engine, job_id, **fields) -> None:
    """Put a row into a state directly (as another statement, or an older version, could have)."""
    with write_session(engine) as s:
        job = s.get(Job, job_id)
        for name, value in fields.items():
            setattr(job, name, value)


def _running(engine, worker="w", **kw) -> Job:
    """A job claimed by ``worker``."""
    (jid,) = _enqueue(engine, **kw)
    job = _claim(engine, worker)
    assert job.id == jid
    return job
