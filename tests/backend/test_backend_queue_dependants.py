"""The queue rule by rule: dependants of a failed job, twins completed by a success of the same
key, the latest success of a step, the counts per status."""

from __future__ import annotations

from queue_helpers import _claim, _enqueue, _get

from backend import queue
from backend.db import read_session, write_session
from backend.models import Job, JobKind, JobStatus


def test_fail_dependants_fails_only_what_needs_the_cause(engine) -> None:
    a, b = _enqueue(engine, 2)
    (needs_a,) = _enqueue(engine, deps=[a], key="needs a")
    (needs_b,) = _enqueue(engine, deps=[b], key="needs b")
    (needs_both,) = _enqueue(engine, deps=[needs_a, b], key="needs both")
    with write_session(engine) as s:
        cause = queue.fail(s, a, None, "boom\nTraceback")
        failed = queue.fail_dependants(s, cause)
        assert sorted(j.id for j in failed) == [needs_a, needs_both]
    assert _get(engine, needs_a).error == f"dependency {a} (job 0) failed: boom\nTraceback"
    assert (
        _get(engine, needs_both).error
        == f"dependency {needs_a} (job 0) failed: dependency {a} (job 0) failed: boom\nTraceback"
    )
    assert _get(engine, needs_a).status == _get(engine, needs_both).status == JobStatus.FAILED
    assert (_get(engine, b).status, _get(engine, needs_b).status) == (JobStatus.QUEUED, JobStatus.QUEUED)


def test_a_dependant_names_its_cause_and_its_error_unless_cancelled(engine) -> None:
    silent, cancelled = _enqueue(engine, 2)
    (after_silent,) = _enqueue(engine, deps=[silent], key="after silent")
    (after_cancelled,) = _enqueue(engine, deps=[cancelled], key="after cancelled")
    with write_session(engine) as s:
        queue.fail_dependants(s, queue.fail(s, silent, None, ""))
        queue.fail_dependants(s, queue.request_cancel(s, cancelled))
    got = _get(engine, after_silent)
    assert (got.status, got.error) == (JobStatus.FAILED, f"dependency {silent} (job 0) failed")
    got = _get(engine, after_cancelled)
    assert (got.status, got.error) == (JobStatus.CANCELLED, f"dependency {cancelled} (job 1) cancelled")


def test_succeed_same_key_completes_only_the_queued_twins(engine) -> None:
    job, twin, gone, other = _enqueue(engine, 4, key="same")
    with write_session(engine) as s:
        s.get(Job, gone).status = JobStatus.CANCELLED
        s.get(Job, other).key = "other"
    with write_session(engine) as s:
        src = s.get(Job, job)
        src.result = {"path": "p"}
        assert [j.id for j in queue.succeed_same_key(s, src)] == [twin]  # not the job itself
    got = _get(engine, twin)
    assert (got.status, got.result, got.progress) == (JobStatus.SUCCEEDED, {"path": "p"}, 1.0)
    assert got.message == f"cached: same step as job {job}" and got.finished_at is not None
    assert [_get(engine, i).status for i in (job, gone, other)] == [
        JobStatus.QUEUED,
        JobStatus.CANCELLED,
        JobStatus.QUEUED,
    ]


def test_a_job_without_a_key_has_no_twins(engine) -> None:
    with write_session(engine) as s:
        ids = [queue.enqueue(s, kind=JobKind.TRAIN, params={}, key=None).id for _ in range(3)]
    with write_session(engine) as s:
        assert queue.succeed_same_key(s, s.get(Job, ids[0])) == []
    assert [_get(engine, i).status for i in ids] == [JobStatus.QUEUED] * 3


def test_find_succeeded_takes_the_latest_success_of_the_step(engine) -> None:
    with write_session(engine) as s:
        ids = [
            queue.enqueue(s, kind=JobKind.TRAIN, params={}, key=key, status=status).id
            for key, status in [
                ("k", JobStatus.SUCCEEDED),
                ("k", JobStatus.SUCCEEDED),
                ("k", JobStatus.FAILED),
                ("other", JobStatus.SUCCEEDED),
            ]
        ]
    with read_session(engine) as s:
        assert queue.find_succeeded(s, "k").id == ids[1]
        assert queue.find_succeeded(s, "other").id == ids[3]
        assert queue.find_succeeded(s, "none") is None


def test_counts_per_status(engine) -> None:
    with read_session(engine) as s:
        assert queue.counts(s) == {str(st): 0 for st in JobStatus}
    queued, _, failed = _enqueue(engine, 3)
    _claim(engine)
    with write_session(engine) as s:
        queue.fail(s, failed, None, "boom")
    with read_session(engine) as s:
        assert queue.counts(s) == {"queued": 1, "running": 1, "succeeded": 0, "failed": 1, "cancelled": 0}
