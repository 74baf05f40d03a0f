"""What the service records, on top of the queue: ablations expanded into jobs, the artifacts of
finished steps (datasets, models, bench results and their episodes), and the results table.

Each function runs in the caller's transaction. Finished steps are recorded by step key, once:
a second job of the same step (another ablation, a retry after a lost worker) adds no row.
"""

from __future__ import annotations

import logging
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from pydantic import TypeAdapter
from sqlalchemy import inspect as sa_inspect
from sqlmodel import Session, col, func, or_, select

from backend import queue
from backend.db import get_row
from backend.errors import InvalidRequest
from backend.models import (
    TERMINAL,
    Ablation,
    BenchResult,
    BenchResultPublic,
    CellRef,
    ComparisonPublic,
    Dataset,
    Episode,
    Job,
    JobKind,
    JobPublic,
    JobsPublic,
    JobStatus,
    Model,
    ResultCell,
    ResultsPublic,
    row_id,
    utcnow,
)
from lbw import pipeline, tables
from lbw.stats import Outcomes, paired_difference

log = logging.getLogger(__name__)

EPISODE_FIELDS = (
    "episode",
    "route",
    "traffic_seed",
    "outcome",
    "reason",
    "route_completion",
    "km_driven",
    "collisions",
    "red_lights",
    "recording",
    "collision_events",
    "turn_deviation",
)
RESULT_FIELDS = (
    "success_rate",
    "collision_rate",
    "timeout_rate",
    "route_completion",
    "km_driven",
    "red_lights",
    "wall_s",
    "path",
    "model",
)


# --- jobs as the API shows them ---------------------------------------------------------------

_JOBS_PUBLIC = TypeAdapter(list[JobPublic])
_RUNS_PUBLIC = TypeAdapter(list[BenchResultPublic])


def job_public(session: Session, jobs: list[Job]) -> list[JobPublic]:
    deps = queue.deps_of(session, [row_id(j) for j in jobs])
    return [JobPublic.model_validate(j, update={"deps": deps[row_id(j)]}) for j in jobs]


def list_jobs(
    session: Session,
    *,
    status: JobStatus | None = None,
    kind: JobKind | None = None,
    ablation: int | None = None,
    limit: int = 100,
    offset: int = 0,
) -> JobsPublic:
    """A page of the queue as the API shows it, with the total count. The rows are read as plain
    columns and validated once as a list: ORM objects first cost twice as much, and this is the
    read the dashboard polls."""
    where = []
    if status is not None:
        where.append(col(Job.status) == status)
    if kind is not None:
        where.append(col(Job.kind) == kind)
    if ablation is not None:
        where.append(col(Job.ablation_id) == ablation)
    total = session.exec(select(func.count()).select_from(Job).where(*where)).one()
    page = select(*sa_inspect(Job).columns).where(*where).order_by(col(Job.id)).offset(offset).limit(limit)
    rows = session.execute(page).mappings().all()
    deps = queue.deps_of(session, [row["id"] for row in rows])
    data = _JOBS_PUBLIC.validate_python([{**row, "deps": deps[row["id"]]} for row in rows])
    return JobsPublic(data=data, count=total)


# --- ablations --------------------------------------------------------------------------------


def submit_ablation(
    session: Session,
    spec: pipeline.AblationSpec,
    *,
    preset: str | None = None,
    name: str = "",
    max_attempts: int = 3,
    max_steps: int | None = None,
) -> Ablation:
    """Record an ablation and its steps as jobs with dependencies. A step that already succeeded
    in an earlier job is recorded as succeeded (cached) and not rerun. A spec that cannot be
    expanded, or expands into more than ``max_steps`` steps, is refused (``InvalidRequest``)
    before anything is written."""
    try:
        steps = pipeline.expand(spec)
    except ValueError as exc:  # a combination the fields allow one by one but a step refuses
        raise InvalidRequest("spec", str(exc)) from None
    if max_steps is not None and len(steps) > max_steps:
        raise InvalidRequest("spec", f"it expands into {len(steps)} steps; one ablation may have {max_steps}")
    dumped = spec.model_dump(mode="json")
    label = name or (f"preset {preset}" if preset else f"ablation of {len(steps)} steps")
    parent = queue.enqueue(
        session, kind=JobKind.ABLATION, params={"spec": dumped}, label=label, status=JobStatus.RUNNING
    )
    parent.started_at, parent.message = utcnow(), f"0/{len(steps)} steps finished"
    ablation = Ablation(name=name, preset=preset, spec=dumped, job_id=parent.id)
    session.add(ablation)
    session.flush()
    parent.ablation_id = ablation.id
    ids: dict[str, int] = {}
    cached_steps = 0
    for step in steps:
        job = queue.enqueue(
            session,
            kind=JobKind(str(step.kind)),
            key=step.key,
            label=step.label,
            params=step.params,
            tags=step.tags,
            deps=[ids[d] for d in step.deps],
            ablation_id=ablation.id,
            max_attempts=max_attempts,
        )
        ids[step.key] = row_id(job)
        cached = queue.find_succeeded(session, step.key)
        if cached is not None and not step.config.is_done():  # its files went or changed since
            job.message = f"not reused: the artifact of job {cached.id} is missing or changed; it runs again"
            cached = None
        if cached is not None:
            cached_steps += 1
            job.status, job.result, job.progress = JobStatus.SUCCEEDED, cached.result, 1.0
            job.message, job.finished_at = f"cached: same step as job {cached.id}", utcnow()
    settle_ablation(session, ablation.id)
    log.info("ablation %s: %s steps (%s cached)", ablation.id, len(steps), cached_steps)
    return ablation


def get_ablation(session: Session, ablation_id: int) -> Ablation:
    return get_row(session, Ablation, ablation_id, "ablation")


def settle_ablation(session: Session, ablation_id: int | None) -> None:
    """Bring an ablation's own job up to date with its steps: progress while they run; succeeded
    (with the paper's tables) or failed (naming the failed steps) once all have finished."""
    if ablation_id is None:
        return
    ablation = get_ablation(session, ablation_id)
    parent = session.get(Job, ablation.job_id)
    if parent is None or parent.status in TERMINAL:
        return
    steps = session.exec(
        select(Job).where(Job.ablation_id == ablation_id, Job.kind != JobKind.ABLATION).order_by(col(Job.id))
    ).all()
    done = [j for j in steps if j.status in TERMINAL]
    parent.progress = len(done) / len(steps) if steps else 1.0
    parent.message = f"{len(done)}/{len(steps)} steps finished"
    if len(done) < len(steps):
        return
    bad = [j for j in steps if j.status != JobStatus.SUCCEEDED]
    parent.finished_at = utcnow()
    if bad:
        first = "; ".join(f"job {j.id} ({j.label}) {j.status}: {j.error}" for j in bad[:3])
        failed = any(j.status == JobStatus.FAILED for j in bad)
        parent.status = JobStatus.FAILED if failed else JobStatus.CANCELLED
        parent.error = f"{len(bad)} of {len(steps)} steps did not succeed: {first}"
        parent.message = parent.error[:500]
    else:
        parent.status = JobStatus.SUCCEEDED
    parent.result = {"tables": _tables(ablation, steps), "steps": len(steps), "failed": len(bad)}


def _tables(ablation: Ablation, jobs: Sequence[Job]) -> dict[str, Any] | None:
    """The ablation's tables from its succeeded bench jobs: each job row keeps its step's tags
    (the cell it is a result of), so nothing is re-expanded."""
    try:
        rows = [
            (j.tags, j.result)
            for j in jobs
            if j.kind == JobKind.BENCH and j.status == JobStatus.SUCCEEDED and j.result is not None
        ]
        return pipeline.tables(rows)
    except Exception:  # a table that cannot be built must not lose the jobs' results
        log.exception("ablation %s: tables failed", ablation.id)
        return None


# --- finishing jobs ---------------------------------------------------------------------------


def finish_job(session: Session, job_id: int, worker: str, result: dict[str, Any]) -> Job | None:
    """A worker's job succeeded: record its artifact once, let queued twins of the same step
    succeed, update the ablations involved. ``None`` when the job was no longer the worker's."""
    job = queue.finish(session, job_id, worker, result)
    if job is None:
        return None
    record_artifact(session, job, result)
    twins = queue.succeed_same_key(session, job)
    for ablation_id in {job.ablation_id, *(t.ablation_id for t in twins)}:
        settle_ablation(session, ablation_id)
    return job


def fail_job(
    session: Session,
    job_id: int,
    worker: str | None,
    error: str,
    tb: str | None = None,
    *,
    status: JobStatus = JobStatus.FAILED,
) -> Job | None:
    """A job failed or was cancelled: its dependants fail with the reason."""
    job = queue.fail(session, job_id, worker, error, tb, status=status)
    if job is not None:
        after_stop(session, job)
    return job


def after_stop(session: Session, job: Job) -> None:
    dependants = queue.fail_dependants(session, job)
    for ablation_id in {job.ablation_id, *(d.ablation_id for d in dependants)}:
        settle_ablation(session, ablation_id)


def cancel_job(session: Session, job_id: int) -> Job:
    """Cancel a job; for an ablation, every unfinished step of it."""
    job = queue.request_cancel(session, job_id)
    if job.kind == JobKind.ABLATION:
        steps = session.exec(
            select(Job).where(
                Job.ablation_id == job.ablation_id,
                Job.kind != JobKind.ABLATION,
                col(Job.status).in_([JobStatus.QUEUED, JobStatus.RUNNING]),
            )
        ).all()
        for step in steps:
            queue.request_cancel(session, row_id(step))
    elif job.status == JobStatus.CANCELLED:
        after_stop(session, job)
    return job


def reap(session: Session, stale_after_s: float, now: datetime | None = None) -> list[queue.Reaped]:
    """Re-queue or fail the jobs of dead workers (and what depended on those that failed)."""
    reaped = queue.reap_stale(session, stale_after_s, now)
    for r in reaped:
        if not r.requeued:
            after_stop(session, r.job)
    return reaped


# --- artifacts --------------------------------------------------------------------------------


def record_artifact(session: Session, job: Job, result: dict[str, Any]) -> None:
    if job.key is None:
        return
    if job.kind == JobKind.COLLECT and _absent(session, Dataset, job.key):
        digest = result.get("digest")
        session.add(
            Dataset(key=job.key, job_id=job.id, path=result.get("path"), digest=digest, summary=result)
        )
    elif job.kind == JobKind.TRAIN and _absent(session, Model, job.key):
        variant = job.tags.get("variant") or job.params.get("variant")
        session.add(
            Model(
                key=job.key,
                job_id=job.id,
                variant=variant,
                path=result.get("path"),
                digest=result.get("digest"),
                summary=result,
            )
        )
    elif job.kind == JobKind.BENCH and _absent(session, BenchResult, job.key):
        record_bench(session, job, result)


def _absent(session: Session, table: type[Dataset] | type[Model] | type[BenchResult], key: str) -> bool:
    return session.exec(select(table).where(col(table.key) == key)).first() is None


def record_bench(session: Session, job: Job, result: dict[str, Any]) -> BenchResult:
    if job.key is None:
        raise ValueError(f"job {job.id} has no step key: only bench steps record results")
    tags = job.tags
    suite = tags.get("suite") or result.get("suite") or ""
    table = tables.table_of({**tags, "suite": suite})  # the one rule of which table a row is in
    numbers: dict[str, Any] = {f: result.get(f) for f in RESULT_FIELDS}
    row = BenchResult(
        key=job.key,
        job_id=job.id,
        table=table,
        variant=tags.get("variant"),
        budget=tags.get("budget"),
        seed=tags.get("seed", result.get("seed")),
        suite=suite,
        refurbish=tags.get("refurbish"),
        wp_noise=tags.get("wp_noise"),
        episodes=int(result.get("episodes") or 0),
        digest=result.get("digest"),
        **numbers,
    )
    session.add(row)
    session.flush()
    for i, ep in enumerate(result.get("episode_results") or []):
        fields = {f: ep[f] for f in EPISODE_FIELDS if ep.get(f) is not None}
        fields["episode"], fields["outcome"] = str(ep.get("episode", i)), str(ep.get("outcome", "unknown"))
        extra = {k: v for k, v in ep.items() if k not in EPISODE_FIELDS}
        session.add(Episode(result_id=row_id(row), extra=extra, **fields))
    return row


# --- the results table ------------------------------------------------------------------------


@dataclass(frozen=True)
class ResultFilter:
    variant: str | None = None
    budget: float | None = None
    seed: int | None = None
    suite: str | None = None
    refurbish: float | None = None
    no_refurbish: bool = False
    """Only rows without refurbishment (``refurbish=none`` in the query)."""
    wp_noise: float | None = None
    table: str | None = None
    ablation: int | None = None
    exclude_seeds: tuple[int, ...] = ()
    """Leave out these training seeds (the reference rows, which have none, stay)."""


def _where(session: Session, f: ResultFilter) -> list[Any]:
    where: list[Any] = []
    for name in ("variant", "budget", "seed", "suite", "refurbish", "wp_noise", "table"):
        value = getattr(f, name)
        if value is not None:
            where.append(getattr(BenchResult, name) == value)
    if f.no_refurbish:
        where.append(col(BenchResult.refurbish).is_(None))
    if f.exclude_seeds:
        seed = col(BenchResult.seed)
        where.append(or_(seed.is_(None), seed.not_in(f.exclude_seeds)))
    if f.ablation is not None:
        get_ablation(session, f.ablation)
        keys = select(Job.key).where(Job.ablation_id == f.ablation, col(Job.key).is_not(None))
        where.append(col(BenchResult.key).in_(keys))
    return where


def results_table(session: Session, f: ResultFilter) -> ResultsPublic:
    """Bench results grouped into cells (table, variant, budget, suite, refurbish, wp_noise), each
    with its runs, and the paired comparisons between cells, computed by ``lbw.tables`` as the
    CLI's tables are. Within a cell the runs of one training seed are one sample set whose
    episodes are merged by id, so no episode counts twice; ``n`` counts seeds."""
    where = _where(session, f)
    query = select(*sa_inspect(BenchResult).columns).where(*where).order_by(col(BenchResult.id))
    ids = select(BenchResult.id).where(*where)
    outcomes: dict[int, list[tuple[str, bool]]] = defaultdict(list)
    episodes = select(Episode.result_id, Episode.episode, Episode.outcome).where(
        col(Episode.result_id).in_(ids)
    )
    for result_id, episode, outcome in session.execute(episodes.order_by(col(Episode.id))):
        outcomes[result_id].append((episode, outcome == "success"))
    groups: dict[tables.CellKey, list[dict[str, Any]]] = defaultdict(list)
    for row in session.execute(query).mappings():
        run = dict(row)
        groups[tables.cell_key(run)].append(run)
    cells, samples = [], {}
    for key, rows in groups.items():
        cell, samples[key] = _cell(key, rows, outcomes)
        cells.append(cell)
    comparisons = [
        ComparisonPublic(**tables.comparison(a, b, diff), a_cell=_ref(a), b_cell=_ref(b))
        for a, b in tables.comparison_pairs(samples)
        if (diff := _paired(samples[a], samples[b])) is not None
    ]
    return ResultsPublic(cells=cells, count=len(cells), comparisons=comparisons)


def _paired(a: Outcomes | None, b: Outcomes | None) -> dict[str, Any] | None:
    return paired_difference(a, b) if a is not None and b is not None else None


def _ref(key: tables.CellKey) -> CellRef:
    return CellRef(**key._asdict())


def _cell(
    key: tables.CellKey, rows: list[dict[str, Any]], outcomes: dict[int, list[tuple[str, bool]]]
) -> tuple[ResultCell, Outcomes | None]:
    """A cell from its runs (in recording order) and their episodes' outcomes by result id."""
    by_seed: dict[int | None, list[tuple[list[tuple[str, bool]] | None, float | None, int]]] = {}
    for r in rows:
        run = (outcomes.get(r["id"]), r["success_rate"], r["episodes"])
        by_seed.setdefault(r["seed"], []).append(run)
    summary, samples = tables.summarize(tables.sample_set(runs) for runs in by_seed.values())
    cell = ResultCell(
        **key._asdict(),
        **summary,
        episodes=0 if samples is None else len(samples.episodes),
        runs=_RUNS_PUBLIC.validate_python(rows),
    )
    return cell, samples
