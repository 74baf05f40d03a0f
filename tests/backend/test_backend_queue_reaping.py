"""The queue rule by rule: reaping stale running jobs (requeued naming the worker and the silence,
failed out of attempts, cancelled when asked to be)."""

from __future__ import annotations

import logging
from datetime import timedelta

from queue_helpers import _get, _running, _set

from backend import queue
from backend.db import write_session
from backend.models import Job, JobKind, JobStatus


def test_reap_takes_only_running_step_jobs_strictly_older_than_the_cutoff(engine) -> None:
    stale = _running(engine, "w1", key="a")
    fresh = _running(engine, "w2", key="b")
    done = _running(engine, "w3", key="c")
    with write_session(engine) as s:
        queue.finish(s, done.id, "w3", {})
        ablation = queue.enqueue(s, kind=JobKind.ABLATION, params={}, status=JobStatus.RUNNING).id
    t = stale.heartbeat
    _set(engine, fresh.id, heartbeat=t + timedelta(microseconds=1))
    _set(engine, done.id, heartbeat=t - timedelta(seconds=1))  # a stamp left on a finished job
    _set(engine, ablation, heartbeat=t - timedelta(seconds=1))
    with write_session(engine) as s:
        reaped = queue.reap_stale(s, 10, now=t + timedelta(seconds=10, microseconds=1))
    assert [(r.job.id, r.requeued) for r in reaped] == [(stale.id, True)]
    assert _get(engine, fresh.id).status == JobStatus.RUNNING  # exactly at the cutoff: not yet
    assert _get(engine, done.id).status == JobStatus.SUCCEEDED
    assert _get(engine, ablation).status == JobStatus.RUNNING


def test_reap_requeues_naming_the_worker_and_the_silence(engine, caplog) -> None:
    caplog.set_level(logging.INFO, logger="backend.queue")
    job = _running(engine, "w1")
    with write_session(engine) as s:
        queue.heartbeat(s, job.id, "w1", pid=5)
        beat = s.get(Job, job.id).heartbeat
        reaped = queue.reap_stale(s, 10, now=beat + timedelta(seconds=60))
    assert [(r.job.id, r.requeued) for r in reaped] == [(job.id, True)]
    got = _get(engine, job.id)
    assert (got.status, got.worker, got.pid, got.heartbeat, got.attempts) == (
        JobStatus.QUEUED,
        None,
        None,
        None,
        1,
    )
    reason = "worker w1 stopped heart-beating (60 s ago) on attempt 1"
    assert got.message == f"re-queued: {reason}"
    assert [r.getMessage() for r in caplog.records] == [
        f"w1 claimed job {job.id} (job 0), attempt 1",
        f"job {job.id} re-queued: {reason}",
    ]


def test_reap_fails_a_job_out_of_attempts(engine, caplog) -> None:
    caplog.set_level(logging.INFO, logger="backend.queue")
    job = _running(engine, "w", max_attempts=1)
    with write_session(engine) as s:
        reaped = queue.reap_stale(s, 10, now=job.heartbeat + timedelta(seconds=60))
    assert [(r.job.id, r.requeued) for r in reaped] == [(job.id, False)]
    reason = "worker w stopped heart-beating (60 s ago) on attempt 1"
    got = _get(engine, job.id)
    assert (got.status, got.error, got.heartbeat) == (
        JobStatus.FAILED,
        f"{reason}; gave up after 1 attempts",
        None,
    )
    assert caplog.records[-1].getMessage() == f"job {job.id} failed: {reason}"


def test_reap_cancels_a_stale_job_whose_cancel_was_requested(engine) -> None:
    job = _running(engine, "w")  # attempts left, but it was to be killed anyway
    with write_session(engine) as s:
        queue.request_cancel(s, job.id)
        reaped = queue.reap_stale(s, 10, now=job.heartbeat + timedelta(seconds=60))
    assert [(r.job.id, r.requeued) for r in reaped] == [(job.id, False)]
    got = _get(engine, job.id)
    reason = "worker w stopped heart-beating (60 s ago) on attempt 1"
    assert (got.status, got.error, got.message) == (
        JobStatus.CANCELLED,
        f"cancelled ({reason})",
        f"cancelled ({reason})",
    )
