"""The queue rule by rule: enqueueing, reading jobs and their dependencies, claims (the oldest
queued job, never an ablation, a retried job afresh)."""

from __future__ import annotations

from datetime import timedelta

import pytest
from queue_helpers import _claim, _enqueue, _get, _running, _set
from sqlalchemy import event

from backend import queue
from backend.db import read_session, write_session
from backend.errors import NotFound
from backend.models import Ablation, JobKind, JobStatus, utcnow


@pytest.fixture
def reversed_engine(engine):
    """``engine``, with SQLite returning the rows of a SELECT without ORDER BY in reverse order: an
    order the queue relies on must be asked for, not taken from the table's layout."""
    event.listen(engine, "connect", lambda conn, _record: conn.execute("PRAGMA reverse_unordered_selects=ON"))
    return engine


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
