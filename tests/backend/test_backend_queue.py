"""The job table as a queue: atomic claims, dependencies, heartbeats, reaping, cancelling."""

from __future__ import annotations

import logging
import threading
from datetime import timedelta

import pytest
from sqlalchemy import event, text

from backend import crud, queue
from backend.db import init_db, make_engine, read_session, write_session
from backend.errors import Conflict, NotFound
from backend.models import Ablation, Job, JobKind, JobStatus, utcnow


@pytest.fixture
def engine(tmp_path):
    eng = make_engine(f"sqlite:///{tmp_path / 'q.db'}")
    init_db(eng)
    yield eng
    eng.dispose()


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


def test_the_database_is_in_wal_mode(engine) -> None:
    with engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert conn.exec_driver_sql("PRAGMA busy_timeout").scalar() >= 1000


def test_concurrent_claimers_never_get_the_same_job(tmp_path) -> None:
    url = f"sqlite:///{tmp_path / 'race.db'}"
    init_db(make_engine(url))
    ids = _enqueue(make_engine(url), 120)
    claimed: list[list[int]] = [[] for _ in range(6)]
    start = threading.Barrier(6)

    def claimer(k: int) -> None:
        eng = make_engine(url)  # its own connection, as a separate worker process would have
        start.wait()
        while (job := _claim(eng, f"w{k}")) is not None:
            claimed[k].append(job.id)
        eng.dispose()

    threads = [threading.Thread(target=claimer, args=(k,)) for k in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    every = [i for c in claimed for i in c]
    assert sorted(every) == ids  # each job claimed exactly once
    assert sum(1 for c in claimed if c) >= 2  # and the claimers really raced


def test_a_job_waits_for_its_dependencies_and_twins(engine) -> None:
    (collect,) = _enqueue(engine, kind=JobKind.COLLECT, key="data")
    (train,) = _enqueue(engine, deps=[collect], key="model")
    (twin,) = _enqueue(engine, kind=JobKind.COLLECT, key="data")  # the same step in another ablation
    job = _claim(engine)
    assert job.id == collect and job.status == JobStatus.RUNNING and job.attempts == 1
    assert _claim(engine) is None  # train waits for collect; the twin for the running step
    with write_session(engine) as s:
        crud.finish_job(s, collect, "w", {"path": "runs/datasets/data"})
    assert _get(engine, twin).status == JobStatus.SUCCEEDED  # cached, never ran
    assert "same step as job" in _get(engine, twin).message
    assert _claim(engine).id == train


def test_heartbeats_carry_progress_and_tell_a_lost_worker(engine) -> None:
    (jid,) = _enqueue(engine)
    _claim(engine, "w1")
    with write_session(engine) as s:
        assert (
            queue.heartbeat(s, jid, "w1", progress=0.4, message="epoch 2/5", pid=123) == queue.Signal.CONTINUE
        )
        assert queue.heartbeat(s, jid, "w2") == queue.Signal.LOST
    job = _get(engine, jid)
    assert (job.progress, job.message, job.pid) == (0.4, "epoch 2/5", 123)
    with write_session(engine) as s:
        assert queue.finish(s, jid, "w2", {}) is None  # only the owner records


def test_a_stale_job_is_requeued_then_failed_after_its_attempts(engine) -> None:
    (jid,) = _enqueue(engine, max_attempts=2)
    (dep,) = _enqueue(engine, deps=[jid], key="after")
    later = utcnow() + timedelta(seconds=60)
    for attempt in (1, 2):
        assert _claim(engine, f"w{attempt}").attempts == attempt
        with write_session(engine) as s:
            assert crud.reap(s, stale_after_s=10) == []  # fresh heartbeat: left alone
            reaped = crud.reap(s, stale_after_s=10, now=later)
        assert [r.requeued for r in reaped] == [attempt == 1]
    job = _get(engine, jid)
    assert (
        job.status == JobStatus.FAILED and "stopped heart-beating" in job.error and "2 attempts" in job.error
    )
    dependant = _get(engine, dep)
    assert dependant.status == JobStatus.FAILED and f"dependency {jid}" in dependant.error


def test_a_clean_shutdown_requeues_without_spending_an_attempt(engine) -> None:
    (jid,) = _enqueue(engine)
    _claim(engine, "w1")
    with write_session(engine) as s:
        queue.release(s, jid, "w1", "the service stopped")
    job = _get(engine, jid)
    assert (job.status, job.attempts, job.worker) == (JobStatus.QUEUED, 0, None)


def test_cancelling(engine) -> None:
    a, b = _enqueue(engine, 2)
    (after_a,) = _enqueue(engine, deps=[a], key="after")
    with write_session(engine) as s:
        crud.cancel_job(s, a)  # queued: cancelled now, with its dependants
    assert _get(engine, a).status == JobStatus.CANCELLED
    assert _get(engine, after_a).status == JobStatus.CANCELLED
    _claim(engine, "w")  # b runs
    with write_session(engine) as s:
        assert crud.cancel_job(s, b).status == JobStatus.RUNNING  # its worker kills it
        assert queue.heartbeat(s, b, "w") == queue.Signal.CANCEL
    with write_session(engine) as s, pytest.raises(Conflict):
        crud.cancel_job(s, a)
    with write_session(engine) as s, pytest.raises(NotFound):
        crud.cancel_job(s, 999)


# --- each rule on its own -----------------------------------------------------------------------


@pytest.fixture
def reversed_engine(engine):
    """``engine``, with SQLite returning the rows of a SELECT without ORDER BY in reverse order: an
    order the queue relies on must be asked for, not taken from the table's layout."""
    event.listen(engine, "connect", lambda conn, _record: conn.execute("PRAGMA reverse_unordered_selects=ON"))
    return engine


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


def test_enqueue_stores_what_it_is_given_and_defaults_the_rest(engine) -> None:
    with write_session(engine) as s:
        ablation = Ablation(name="a", spec={})
        s.add(ablation)
        s.flush()
        dep = queue.enqueue(s, kind=JobKind.COLLECT, params={})
        job = queue.enqueue(
            s,
            kind=JobKind.BENCH,
            params={"seed": 7},
            key="step",
            label="bench 7",
            tags={"row": "a"},
            deps=[dep.id, dep.id],
            ablation_id=ablation.id,
            max_attempts=5,
            status=JobStatus.RUNNING,
        )
        ids = (dep.id, job.id, ablation.id)
    dep_id, jid, ablation_id = ids
    got = _get(engine, jid)
    assert (got.kind, got.key, got.label, got.params, got.tags) == (
        JobKind.BENCH,
        "step",
        "bench 7",
        {"seed": 7},
        {"row": "a"},
    )
    assert (got.ablation_id, got.max_attempts, got.status, got.attempts) == (
        ablation_id,
        5,
        JobStatus.RUNNING,
        0,
    )
    plain = _get(engine, dep_id)
    assert (plain.key, plain.label, plain.params, plain.tags, plain.ablation_id) == (None, "", {}, {}, None)
    assert (plain.max_attempts, plain.status) == (3, JobStatus.QUEUED)
    with read_session(engine) as s:
        assert queue.deps_of(s, [jid, dep_id]) == {jid: [dep_id], dep_id: []}  # a repeated dep once


def test_get_names_a_missing_job(engine) -> None:
    (jid,) = _enqueue(engine)
    with read_session(engine) as s:
        assert queue.get(s, jid).id == jid
        with pytest.raises(NotFound) as err:
            queue.get(s, 999)
    assert (err.value.what, err.value.ident, str(err.value)) == ("job", 999, "job 999 not found")


def test_deps_of_lists_each_jobs_deps_in_id_order(reversed_engine) -> None:
    a, b, c = _enqueue(reversed_engine, 3)
    (d,) = _enqueue(reversed_engine, deps=[c, a, b], key="d")
    (e,) = _enqueue(reversed_engine, deps=[b], key="e")
    with read_session(reversed_engine) as s:
        assert queue.deps_of(s, [d, a]) == {d: [a, b, c], a: []}  # only the jobs asked for
        assert queue.deps_of(s, [e]) == {e: [b]}


def test_claim_takes_the_oldest_queued_job_and_only_it(reversed_engine) -> None:
    ids = _enqueue(reversed_engine, 3)
    for n, jid in enumerate(ids):
        assert _claim(reversed_engine, f"w{n}").id == jid
        assert [_get(reversed_engine, i).status for i in ids] == [JobStatus.RUNNING] * (n + 1) + [
            JobStatus.QUEUED
        ] * (len(ids) - n - 1)
    assert _claim(reversed_engine) is None


def test_claim_never_takes_an_ablation_job(engine) -> None:
    (ablation,) = _enqueue(engine, kind=JobKind.ABLATION, key=None)
    (step,) = _enqueue(engine, key="step")
    assert _claim(engine).id == step
    assert _claim(engine) is None
    assert _get(engine, ablation).status == JobStatus.QUEUED


def test_a_claim_starts_a_retried_job_afresh(engine) -> None:
    first = _running(engine, "w1")
    with write_session(engine) as s:
        queue.heartbeat(s, first.id, "w1", progress=0.5, message="epoch 3", pid=42)
        queue.reap_stale(s, 10, now=first.heartbeat + timedelta(seconds=60))
    _set(engine, first.id, error="boom", traceback="Traceback ...")
    before = utcnow()
    job = _claim(engine, "w2")
    assert job.id == first.id and before <= job.started_at <= utcnow()
    stored = _get(engine, first.id)
    assert (stored.status, stored.worker, stored.attempts) == (JobStatus.RUNNING, "w2", 2)
    assert (stored.progress, stored.message, stored.error, stored.traceback) == (0.0, "started", None, None)
    assert stored.started_at == job.started_at == stored.heartbeat and stored.started_at > first.started_at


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
