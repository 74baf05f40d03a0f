"""The job table as a queue: atomic claims, dependencies, heartbeats, reaping, cancelling. Each
rule on its own: tests/backend/test_backend_queue_*.py."""

from __future__ import annotations

import threading
from datetime import timedelta

import pytest
from queue_helpers import _claim, _enqueue, _get

from backend import crud, queue
from backend.db import init_db, make_engine, write_session
from backend.errors import Conflict, NotFound
from backend.models import JobKind, JobStatus, utcnow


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
