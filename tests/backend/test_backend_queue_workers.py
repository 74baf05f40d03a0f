"""The queue rule by rule: what a worker does with its running job (heartbeats, finishing,
failing, releasing) and cancel requests; only the job's owner may."""

from __future__ import annotations

from datetime import timedelta

import pytest
from queue_helpers import _claim, _enqueue, _get, _running, _set
from sqlalchemy import text

from backend import queue
from backend.db import write_session
from backend.errors import Conflict
from backend.models import Job, JobKind, JobStatus, utcnow


def test_heartbeats_stamp_clamp_and_cut(engine) -> None:
    job = _running(engine, "w")
    before = utcnow()
    with write_session(engine) as s:
        assert queue.heartbeat(s, job.id, "w", progress=1.7, message="x" * 600) == queue.Signal.CONTINUE
    got = _get(engine, job.id)
    assert (got.progress, got.message) == (1.0, "x" * 500)
    assert before <= got.heartbeat <= utcnow()
    with write_session(engine) as s:
        queue.heartbeat(s, job.id, "w", progress=-0.3)
    assert (_get(engine, job.id).progress, _get(engine, job.id).message) == (0.0, "x" * 500)
    with write_session(engine) as s:
        queue.heartbeat(s, job.id, "w", progress=0.4)
        queue.heartbeat(s, job.id, "w", progress=float("nan"))  # not a progress: the last one stays
    assert _get(engine, job.id).progress == 0.4


def test_only_the_owner_of_a_running_job_beats_finishes_or_fails_it(engine) -> None:
    job = _running(engine, "w")
    with write_session(engine) as s:
        assert queue.heartbeat(s, 999, "w") == queue.Signal.LOST
        assert queue.finish(s, 999, "w", {}) is None
        assert queue.fail(s, 999, "w", "boom") is None
        assert queue.fail(s, job.id, "w2", "boom") is None
        assert queue.release(s, job.id, "w2", "stop") is None
    assert _get(engine, job.id).status == JobStatus.RUNNING
    with write_session(engine) as s:
        assert queue.finish(s, job.id, "w", {"ok": 1}) is not None
        assert queue.heartbeat(s, job.id, "w") == queue.Signal.LOST  # its own worker, but finished
        assert queue.finish(s, job.id, "w", {"ok": 2}) is None
        assert queue.fail(s, job.id, "w", "late") is None
        assert queue.release(s, job.id, "w", "stop") is None
    got = _get(engine, job.id)
    assert (got.status, got.result, got.error) == (JobStatus.SUCCEEDED, {"ok": 1}, None)


def test_ownership_is_read_from_the_row_not_from_the_session(engine) -> None:
    job = _running(engine, "w")
    with write_session(engine) as s:
        loaded = s.get(Job, job.id)  # held in the session's identity map
        assert loaded.status == JobStatus.RUNNING
        s.execute(text("UPDATE job SET status = 'queued', worker = NULL WHERE id = :i"), {"i": job.id})
        assert queue.heartbeat(s, job.id, "w") == queue.Signal.LOST
        s.execute(text("UPDATE job SET status = 'succeeded' WHERE id = :i"), {"i": job.id})
        assert queue.fail(s, job.id, None, "boom") is None
    assert _get(engine, job.id).status == JobStatus.SUCCEEDED


def test_finish_records_the_result(engine) -> None:
    job = _running(engine, "w")
    with write_session(engine) as s:
        queue.heartbeat(s, job.id, "w", progress=0.3, message="epoch 1")
        before = utcnow()
        done = queue.finish(s, job.id, "w", {"path": "runs/x"})
        assert done.id == job.id
    got = _get(engine, job.id)
    assert (got.status, got.result, got.progress, got.message) == (
        JobStatus.SUCCEEDED,
        {"path": "runs/x"},
        1.0,
        "done",
    )
    assert got.heartbeat is None and before <= got.finished_at <= utcnow()


def test_a_worker_fails_its_job_with_the_first_line_as_message(engine) -> None:
    job = _running(engine, "w")
    before = utcnow()
    with write_session(engine) as s:
        failed = queue.fail(s, job.id, "w", "ValueError: bad\nmore detail", "Traceback ...")
        assert failed.id == job.id
    got = _get(engine, job.id)
    assert (got.status, got.error, got.traceback, got.message) == (
        JobStatus.FAILED,
        "ValueError: bad\nmore detail",
        "Traceback ...",
        "ValueError: bad",
    )
    assert got.heartbeat is None and before <= got.finished_at <= utcnow()
    with write_session(engine) as s:
        assert queue.fail(s, job.id, None, "again") is None  # finished: left as it is
    assert _get(engine, job.id).error == "ValueError: bad\nmore detail"


def test_fail_without_a_worker_takes_any_unfinished_job(engine) -> None:
    running = _running(engine, "w", key="r")
    queued, long, empty = _enqueue(engine, 3)
    with write_session(engine) as s:
        assert queue.fail(s, queued, None, "cancelled", status=JobStatus.CANCELLED).id == queued
        assert queue.fail(s, running.id, None, "lost").id == running.id
        assert queue.fail(s, long, None, "y" * 600 + "\nsecond").id == long
        assert queue.fail(s, empty, None, "").id == empty
        assert queue.fail(s, 999, None, "boom") is None
    assert (_get(engine, queued).status, _get(engine, queued).message) == (JobStatus.CANCELLED, "cancelled")
    assert (_get(engine, running.id).status, _get(engine, running.id).message) == (JobStatus.FAILED, "lost")
    assert _get(engine, long).message == "y" * 500
    assert (_get(engine, empty).status, _get(engine, empty).message) == (JobStatus.FAILED, "")


def test_release_gives_the_attempt_back(engine) -> None:
    job = _running(engine, "w1")
    with write_session(engine) as s:
        queue.reap_stale(s, 10, now=job.heartbeat + timedelta(seconds=60))
    _claim(engine, "w2")  # attempt 2
    with write_session(engine) as s:
        queue.heartbeat(s, job.id, "w2", pid=77)
        assert queue.release(s, job.id, "w2", "the service stopped").id == job.id
    got = _get(engine, job.id)
    assert (got.status, got.worker, got.pid, got.heartbeat, got.attempts) == (
        JobStatus.QUEUED,
        None,
        None,
        None,
        1,
    )
    assert got.message == "re-queued: the service stopped"
    _claim(engine, "w3")
    _set(engine, job.id, attempts=0)
    with write_session(engine) as s:
        queue.release(s, job.id, "w3", "stop")
    assert _get(engine, job.id).attempts == 0  # never below 0


def test_releasing_a_job_whose_cancel_was_requested_cancels_it(engine) -> None:
    job = _running(engine, "w")
    with write_session(engine) as s:
        queue.request_cancel(s, job.id)
        released = queue.release(s, job.id, "w", "the service stopped")
        assert released.id == job.id
    got = _get(engine, job.id)
    assert (got.status, got.error, got.message, got.attempts) == (
        JobStatus.CANCELLED,
        "cancelled",
        "cancelled",
        1,
    )
    assert got.finished_at is not None and got.heartbeat is None


def test_request_cancel_by_status(engine) -> None:
    running = _running(engine, "w", key="r")
    queued, done = _enqueue(engine, 2)
    with write_session(engine) as s:
        ablation = queue.enqueue(s, kind=JobKind.ABLATION, params={}, status=JobStatus.RUNNING).id
        s.get(Job, done).status = JobStatus.SUCCEEDED
    before = utcnow()
    with write_session(engine) as s:
        assert queue.request_cancel(s, queued).status == JobStatus.CANCELLED
        assert queue.request_cancel(s, running.id).status == JobStatus.RUNNING
        assert queue.request_cancel(s, ablation).status == JobStatus.CANCELLED  # nothing runs it
        with pytest.raises(Conflict, match=f"^job {done} is already succeeded$"):
            queue.request_cancel(s, done)
    for jid in (queued, ablation):
        got = _get(engine, jid)
        assert (got.status, got.message, got.error) == (JobStatus.CANCELLED, "cancelled", "cancelled")
        assert before <= got.finished_at <= utcnow()
    got = _get(engine, running.id)
    assert (got.status, got.cancel_requested, got.message) == (JobStatus.RUNNING, True, "cancelling")
    assert got.finished_at is None and got.error is None
    with write_session(engine) as s, pytest.raises(Conflict, match=f"^job {queued} is already cancelled$"):
        queue.request_cancel(s, queued)


def test_a_job_log_that_cannot_be_written_never_stops_the_worker(tmp_path, caplog) -> None:
    import logging

    from backend.worker import append_log

    blocked = tmp_path / "logs"
    blocked.write_text("a file where the folder should be")  # mkdir and open both fail
    with caplog.at_level(logging.WARNING, logger="backend.worker"):
        append_log(blocked / "7.log", "claimed by w")
    assert "cannot write the job log" in caplog.text and "claimed by w" in caplog.text
    good = tmp_path / "ok" / "7.log"
    append_log(good, "claimed by w")
    assert good.read_text().endswith("[worker] claimed by w\n")


def test_a_killed_job_is_queued_again_spending_its_attempt(engine) -> None:
    job = _running(engine, "w1")
    with write_session(engine) as s:
        assert queue.release(s, job.id, "w2", "killed", spend_attempt=True) is None  # not w2's job
        assert (
            queue.release(s, job.id, "w1", "job process killed by signal SIGKILL", spend_attempt=True).id
            == job.id
        )
    got = _get(engine, job.id)
    assert (got.status, got.worker, got.pid, got.attempts) == (JobStatus.QUEUED, None, None, 1)
    assert got.message == "re-queued: job process killed by signal SIGKILL"
    _claim(engine, "w1")
    _set(engine, job.id, cancel_requested=True)
    with write_session(engine) as s:
        assert queue.release(s, job.id, "w1", "killed", spend_attempt=True).status == JobStatus.CANCELLED
