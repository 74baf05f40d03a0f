"""What the service records, on top of the queue: ablations expanded into jobs, the artifacts of
finished steps (datasets, models, bench results and their episodes), and the results table.

Each function runs in the caller's transaction. Finished steps are recorded by step key, once:
a second job of the same step (another ablation, a retry after a lost worker) adds no row.
"""

from __future__ import annotations

import json
import logging
import math
import threading
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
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
    AblationPublic,
    BenchRef,
    BenchResult,
    BenchResultPublic,
    CellRef,
    ComparisonPublic,
    Dataset,
    DatasetCounts,
    DatasetRef,
    DatasetsPublic,
    DatasetSummary,
    Episode,
    EstimationQuality,
    Job,
    JobDep,
    JobKind,
    JobPublic,
    JobsPublic,
    JobStatus,
    Model,
    ModelRef,
    ModelsPublic,
    ModelSummary,
    PairedRunsPublic,
    ResultCell,
    ResultsPublic,
    row_id,
    utcnow,
)
from lbw import pipeline, tables
from lbw.bench.suites import SUITES
from lbw.sim.town_types import Movement
from lbw.stats import Outcomes, excludes_zero, paired_difference
from lbw.steps import VALIDATION_STEP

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


def _jobs_public(session: Session, *where: Any, offset: int = 0, limit: int | None = None) -> list[JobPublic]:
    """The jobs matching ``where`` as the API shows them, in id order. The rows are read as plain
    columns and validated once as a list: ORM objects first cost twice as much, and these are the
    reads the dashboard polls."""
    page = select(*sa_inspect(Job).columns).where(*where).order_by(col(Job.id)).offset(offset).limit(limit)
    rows = session.execute(page).mappings().all()
    deps = queue.deps_of(session, [row["id"] for row in rows])
    return _JOBS_PUBLIC.validate_python([{**row, "deps": deps[row["id"]]} for row in rows])


def list_jobs(
    session: Session,
    *,
    status: JobStatus | None = None,
    kind: JobKind | None = None,
    ablation: int | None = None,
    limit: int = 100,
    offset: int = 0,
) -> JobsPublic:
    """A page of the queue as the API shows it, with the total count."""
    where = []
    if status is not None:
        where.append(col(Job.status) == status)
    if kind is not None:
        where.append(col(Job.kind) == kind)
    if ablation is not None:
        where.append(col(Job.ablation_id) == ablation)
    total = session.exec(select(func.count()).select_from(Job).where(*where)).one()
    return JobsPublic(data=_jobs_public(session, *where, offset=offset, limit=limit), count=total)


def ablations_public(session: Session, ablations: Sequence[Ablation]) -> list[AblationPublic]:
    """The ablations as the API shows them, each with its own job and its steps' jobs, read in
    one query for all of them (a paper preset is 257 jobs; a page of them used to be read and
    validated ablation by ablation, as ORM objects)."""
    ids = [row_id(a) for a in ablations]
    by_ablation: dict[int, list[JobPublic]] = defaultdict(list)
    for job in _jobs_public(session, col(Job.ablation_id).in_(ids)) if ids else []:
        by_ablation[job.ablation_id].append(job)  # type: ignore[index]
    out = []
    for a in ablations:
        jobs = by_ablation[row_id(a)]
        parent = next(j for j in jobs if j.id == a.job_id)
        steps = [j for j in jobs if j.id != a.job_id]
        out.append(AblationPublic.model_validate(a, update={"job": parent, "jobs": steps}))
    return out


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
    try:  # PlanTooLarge, or a combination the fields allow one by one but a step refuses
        steps = pipeline.expand(spec, max_steps)
    except ValueError as exc:
        raise InvalidRequest("spec", str(exc)) from None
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
    """The step's artifact row, once per key. A dataset's and a model's ``summary`` is the step's
    result plus ``registry``: what the lists of ``/api/datasets`` and ``/api/models`` show and
    filter by, read once here from the job and the artifact's ``meta.json`` (a missing or
    unreadable file leaves out what only it knows)."""
    if job.key is None:
        return
    if job.kind == JobKind.COLLECT and _absent(session, Dataset, job.key):
        folder = result.get("path") or result.get("dataset")  # a collect step's result names it "dataset"
        meta = read_meta(Path(folder))[0] if folder else None
        summary = {**result, "registry": dataset_facts(job.params, meta)}
        digest = result.get("digest")
        session.add(Dataset(key=job.key, job_id=job.id, path=folder, digest=digest, summary=summary))
    elif job.kind == JobKind.TRAIN and _absent(session, Model, job.key):
        variant = job.tags.get("variant") or job.params.get("variant")
        folder = result.get("path") or _folder_of(result.get("model"))  # "model": its model.pt
        meta = read_meta(Path(folder))[0] if folder else None
        deps = _dep_steps(session, [row_id(job)]).get(row_id(job), [])
        summary = {**result, "registry": model_facts(job.params, deps, meta)}
        session.add(
            Model(
                key=job.key,
                job_id=job.id,
                variant=variant,
                path=folder,
                digest=result.get("digest"),
                summary=summary,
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


def paired_runs(session: Session, a: BenchResult, b: BenchResult) -> PairedRunsPublic:
    """Run ``a`` minus run ``b`` over their shared episodes (each run one sample set)."""
    outcomes: dict[int, dict[str, bool]] = {row_id(a): {}, row_id(b): {}}
    episodes = select(Episode.result_id, Episode.episode, Episode.outcome).where(
        col(Episode.result_id).in_(list(outcomes))
    )
    for result_id, episode, outcome in session.execute(episodes):
        outcomes[result_id][episode] = outcome == "success"
    diff = _paired(Outcomes.from_seeds([outcomes[row_id(a)]]), Outcomes.from_seeds([outcomes[row_id(b)]]))
    if diff is None:
        return PairedRunsPublic(
            a=row_id(a), b=row_id(b), diff=None, ci95=None, episodes=0, excludes_zero=False
        )
    return PairedRunsPublic(
        a=row_id(a),
        b=row_id(b),
        diff=diff["diff"],
        ci95=diff["ci95"],
        episodes=diff["episodes"],
        excludes_zero=excludes_zero(diff["ci95"]),
    )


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


# --- the registry: collected datasets and trained models --------------------------------------

META_FILE = "meta.json"
COMMAND_NAMES = {str(m.value): m.name.lower() for m in Movement}
"""The high-level commands by their index in ``meta.json`` (``lbw.sim.town_types.Movement``)."""
_LEGACY_COUNTS = ("ego_samples", "lbw_samples", "lbw_per_ego")
_LEGACY_ESTIMATION = ("command_accuracy", "speed_mae", "waypoint_ade")
"""What a collect step's result (``CollectResult.summary``) has of a dataset's counts and
estimation quality: all a row recorded before ``registry`` existed knows without its file."""


def read_meta(folder: Path) -> tuple[dict[str, Any] | None, str | None]:
    """An artifact folder's ``meta.json``, or ``None`` and why not, in words that never quote
    the file (missing, unreadable, not JSON, not an object)."""
    path = folder / META_FILE
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        return None, f"{META_FILE} is missing"
    except OSError as exc:
        return None, f"{META_FILE} cannot be read ({exc.strerror or type(exc).__name__})"
    try:
        meta = json.loads(raw)
    except UnicodeDecodeError:
        return None, f"{META_FILE} is not UTF-8 text"
    except json.JSONDecodeError as exc:
        return None, f"{META_FILE} is not JSON ({exc.msg} at line {exc.lineno} column {exc.colno})"
    except RecursionError:
        return None, f"{META_FILE} is nested too deeply to read"
    if not isinstance(meta, dict):
        return None, f"{META_FILE} is not a JSON object"
    return meta, None


class MetaCache:
    """:func:`read_meta` kept per file while its modification time and size stay the same (an
    artifact's ``meta.json`` is written once; a replaced or damaged one is read again). A
    missing file is not kept. The dicts it returns are shared: read them, never change them."""

    def __init__(self, max_entries: int = 1024) -> None:
        self.max_entries = max_entries
        self._entries: dict[Path, tuple[tuple[int, int], dict[str, Any] | None, str | None]] = {}
        self._lock = threading.Lock()

    def read(self, folder: Path) -> tuple[dict[str, Any] | None, str | None]:
        path = folder / META_FILE
        try:
            st = path.stat()
        except OSError:
            return read_meta(folder)
        stamp = (st.st_mtime_ns, st.st_size)
        kept = self._entries.get(path)
        if kept is not None and kept[0] == stamp:
            return kept[1], kept[2]
        meta, error = read_meta(folder)
        with self._lock:
            if len(self._entries) >= self.max_entries:
                self._entries.clear()
            self._entries[path] = (stamp, meta, error)
        return meta, error


def as_number(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        return None
    return float(v)


def as_int(v: Any) -> int | None:
    if isinstance(v, bool):
        return None
    if isinstance(v, int):
        return v
    return int(v) if isinstance(v, float) and v.is_integer() else None


def as_str(v: Any) -> str | None:
    return v if isinstance(v, str) else None


def _first(*values: Any) -> Any:
    return next((v for v in values if v is not None), None)


def section(d: Any, *path: str) -> dict[str, Any]:
    """``d[path[0]][path[1]]...`` when each is an object, else ``{}``."""
    for name in path:
        d = d.get(name) if isinstance(d, dict) else None
    return d if isinstance(d, dict) else {}


def numbers_of(d: Any) -> dict[str, float]:
    """The finite numbers of an object (ints stay ints)."""
    if not isinstance(d, dict):
        return {}
    return {str(k): v for k, v in d.items() if as_number(v) is not None}


def _folder_of(checkpoint: Any) -> str | None:
    return str(Path(checkpoint).parent) if isinstance(checkpoint, str) and checkpoint else None


def dataset_facts(params: dict[str, Any], meta: dict[str, Any] | None) -> dict[str, Any]:
    """What ``/api/datasets`` shows of a collect step without reading its file: its drive (the
    job's params, else ``meta.json``'s config) and, from ``meta.json``, its counts, estimation
    quality and dropped samples."""
    drive = section(meta, "config", "drive")
    facts: dict[str, Any] = {
        "town": _first(as_str(params.get("town")), as_str(drive.get("town"))),
        "minutes": _first(as_number(params.get("minutes")), as_number(drive.get("minutes"))),
        "seed": _first(as_int(params.get("seed")), as_int(drive.get("seed"))),
        "traffic": _first(as_str(params.get("traffic")), as_str(drive.get("traffic"))),
        "held_out": bool(params.get("held_out", drive.get("held_out", False))) if params or drive else None,
    }
    if meta is not None:
        facts["counts"] = numbers_of(meta.get("counts"))
        facts["estimation"] = numbers_of(meta.get("estimation"))
        facts["dropped"] = {k: v for k, v in numbers_of(meta.get("dropped")).items() if isinstance(v, int)}
    return facts


def model_facts(
    params: dict[str, Any], deps: list[tuple[JobKind, str, dict[str, Any]]], meta: dict[str, Any] | None
) -> dict[str, Any]:
    """What ``/api/models`` shows and filters by without reading a file: the training step's
    budget (the minutes of its data, or of its base model's for a fine-tuned one), seed, town,
    refurbishment and noise (the job's params); the keys of its data, validation data and base
    model (the steps it waited for; ``meta.json`` when given); and from ``meta.json`` its size and
    validation ADE / FDE."""
    data = section(params, "data")
    init = params.get("init") if isinstance(params.get("init"), dict) else None
    validate = params.get("validate", True)
    val = validate if isinstance(validate, dict) else (VALIDATION_STEP.to_dict() if validate else None)

    def dep(kind: JobKind, wanted: dict[str, Any] | None) -> str | None:
        return next((key for k, key, p in deps if k == kind and p == wanted), None) if wanted else None

    facts: dict[str, Any] = {
        "budget": as_number(section(init, "data").get("minutes") if init else data.get("minutes")),
        "seed": as_int(params.get("seed")),
        "town": as_str(data.get("town")),
        "refurbish": as_number(params.get("refurbish")),
        "wp_noise": as_number(params.get("wp_noise")),
        "fine_tuned": init is not None,
        "init_key": dep(JobKind.TRAIN, init),
        "dataset_key": dep(JobKind.COLLECT, data),
        "val_dataset_key": dep(JobKind.COLLECT, val),
    }
    if meta is None:
        return facts
    trained_on = section(meta, "dataset")
    drive = section(trained_on, "config", "drive")
    config, validation = section(meta, "config"), section(meta, "val")
    from_meta = {
        "dataset_key": as_str(trained_on.get("key")),
        "val_dataset_key": as_str(section(meta, "val_dataset").get("key")),
        "init_key": as_str(config.get("init")),
        "town": as_str(drive.get("town")),
        "seed": as_int(config.get("seed")),
        "refurbish": as_number(config.get("refurbish")),
        "parameters": as_int(meta.get("parameters")),
        "val_ade": as_number(validation.get("ade")),
        "val_fde": as_number(validation.get("fde")),
    }
    facts.update({k: v for k, v in from_meta.items() if v is not None})
    facts["fine_tuned"] = facts["fine_tuned"] or facts["init_key"] is not None
    if facts["budget"] is None and not facts["fine_tuned"]:  # data named by its folder
        facts["budget"] = as_number(drive.get("minutes"))
    return facts


def _dep_steps(session: Session, job_ids: Any) -> dict[int, list[tuple[JobKind, str, dict[str, Any]]]]:
    """``(kind, key, params)`` of the steps each job waited for; ``job_ids`` a list or a select."""
    query = (
        select(JobDep.job_id, Job.kind, Job.key, Job.params)
        .join(Job, col(Job.id) == col(JobDep.dep_id))
        .where(col(JobDep.job_id).in_(job_ids), col(Job.key).is_not(None))
    )
    out: dict[int, list[tuple[JobKind, str, dict[str, Any]]]] = defaultdict(list)
    for job_id, kind, key, params in session.execute(query):
        out[job_id].append((JobKind(kind), key, params or {}))
    return out


def _params_of(session: Session, job_ids: Any) -> dict[int, dict[str, Any]]:
    query = select(Job.id, Job.params).where(col(Job.id).in_(job_ids))
    return {job_id: params or {} for job_id, params in session.execute(query)}


def _ablations_of(session: Session, table: type[Dataset] | type[Model]) -> dict[str, list[int]]:
    """The ablations that have each artifact's step (a job of its key)."""
    query = (
        select(table.key, Job.ablation_id)
        .join(Job, col(Job.key) == col(table.key))
        .where(col(Job.ablation_id).is_not(None))
        .distinct()
    )
    out: dict[str, list[int]] = defaultdict(list)
    for key, ablation_id in session.execute(query):
        out[key].append(ablation_id)
    return {key: sorted(ids) for key, ids in out.items()}


def _in_ablation(session: Session, table: type[Dataset] | type[Model], ablation: int) -> Any:
    get_ablation(session, ablation)  # 404 for an unknown one, as /api/results
    keys = select(Job.key).where(Job.ablation_id == ablation, col(Job.key).is_not(None))
    return col(table.key).in_(keys)


def dataset_refs(session: Session) -> dict[str, DatasetRef]:
    """Every dataset row by key, as models name their data."""
    rows = session.execute(select(Dataset.id, Dataset.key, Dataset.job_id, Dataset.summary)).all()
    params = _params_of(session, select(Dataset.job_id))
    out = {}
    for dataset_id, key, job_id, summary in rows:
        facts = {**dataset_facts(params.get(job_id, {}), None), **section(summary, "registry")}
        out[key] = DatasetRef(id=dataset_id, key=key, town=facts.get("town"), minutes=facts.get("minutes"))
    return out


def model_summaries(session: Session, where: Sequence[Any] = ()) -> list[ModelSummary]:
    """The model rows (``where``: their columns), oldest first, as ``/api/models`` lists them:
    from the database alone. A row's ``summary.registry`` (recorded when its step finished) has
    the last word; a row recorded before it existed is described from its job."""
    rows = (
        session.execute(select(*sa_inspect(Model).columns).where(*where).order_by(col(Model.id)))
        .mappings()
        .all()
    )
    if not rows:
        return []
    job_ids = select(Model.job_id).where(*where)
    params, deps = _params_of(session, job_ids), _dep_steps(session, job_ids)
    datasets, ablations = dataset_refs(session), _ablations_of(session, Model)
    out = []
    for row in rows:
        summary = row["summary"] if isinstance(row["summary"], dict) else {}
        job_id = row["job_id"]
        facts = model_facts(params.get(job_id, {}), deps.get(job_id, []), None)
        facts.update(section(summary, "registry"))
        key, val_key = facts.get("dataset_key"), facts.get("val_dataset_key")
        out.append(
            ModelSummary(
                id=row["id"],
                key=row["key"],
                job_id=job_id,
                variant=row["variant"],
                budget=facts.get("budget"),
                seed=facts.get("seed"),
                town=facts.get("town"),
                refurbish=facts.get("refurbish"),
                wp_noise=facts.get("wp_noise"),
                fine_tuned=bool(facts.get("fine_tuned")),
                init_key=facts.get("init_key"),
                dataset=_dataset_ref(datasets, key),
                val_dataset=_dataset_ref(datasets, val_key),
                train_samples=as_int(summary.get("train_samples")),
                samples_requested=as_int(summary.get("samples_requested")),
                samples_trained=as_int(summary.get("samples_trained")),
                epochs=as_int(summary.get("epochs")),
                samples_per_s=as_number(summary.get("samples_per_s")),
                wall_s=as_number(summary.get("wall_s")),
                parameters=facts.get("parameters"),
                val_l1=as_number(summary.get("val_l1")),
                val_ade=facts.get("val_ade"),
                val_fde=facts.get("val_fde"),
                ablations=ablations.get(row["key"], []),
                created_at=row["created_at"],
            )
        )
    return out


def _dataset_ref(datasets: dict[str, DatasetRef], key: Any) -> DatasetRef | None:
    """The dataset of ``key``: its row's, or the key alone (data no row describes)."""
    if not isinstance(key, str):
        return None
    return datasets.get(key) or DatasetRef(key=key)


@dataclass(frozen=True)
class ModelFilter:
    variant: str | None = None
    budget: float | None = None
    seed: int | None = None
    dataset: str | None = None
    """A dataset's key: the models trained on it."""
    ablation: int | None = None


def list_models(session: Session, f: ModelFilter, *, limit: int = 200, offset: int = 0) -> ModelsPublic:
    """A page of the models that pass the filter, oldest first, with their number."""
    where: list[Any] = []
    if f.variant is not None:
        where.append(col(Model.variant) == f.variant)
    if f.ablation is not None:
        where.append(_in_ablation(session, Model, f.ablation))
    models = [
        m
        for m in model_summaries(session, where)
        if (f.budget is None or m.budget == f.budget)
        and (f.seed is None or m.seed == f.seed)
        and (f.dataset is None or (m.dataset is not None and m.dataset.key == f.dataset))
    ]
    return ModelsPublic(data=models[offset : offset + limit], count=len(models))


def dataset_summaries(session: Session, where: Sequence[Any] = ()) -> list[DatasetSummary]:
    """The dataset rows (``where``: their columns), oldest first, as ``/api/datasets`` lists
    them, from the database alone (see :func:`model_summaries`)."""
    rows = (
        session.execute(select(*sa_inspect(Dataset).columns).where(*where).order_by(col(Dataset.id)))
        .mappings()
        .all()
    )
    if not rows:
        return []
    params = _params_of(session, select(Dataset.job_id).where(*where))
    ablations = _ablations_of(session, Dataset)
    trained = _model_counts(session)
    out = []
    for row in rows:
        summary = row["summary"] if isinstance(row["summary"], dict) else {}
        facts = dataset_facts(params.get(row["job_id"], {}), None)
        facts["counts"] = {k: summary[k] for k in _LEGACY_COUNTS if as_number(summary.get(k)) is not None}
        facts["estimation"] = {
            k: summary[k] for k in _LEGACY_ESTIMATION if as_number(summary.get(k)) is not None
        }
        facts.update(section(summary, "registry"))
        dropped = numbers_of(facts.get("dropped"))
        out.append(
            DatasetSummary(
                id=row["id"],
                key=row["key"],
                job_id=row["job_id"],
                town=facts.get("town"),
                minutes=facts.get("minutes"),
                seed=facts.get("seed"),
                traffic=facts.get("traffic"),
                held_out=facts.get("held_out"),
                counts=DatasetCounts.model_validate(section(facts, "counts")),
                estimation=EstimationQuality.model_validate(section(facts, "estimation")),
                dropped_total=int(sum(dropped.values())) if "dropped" in facts else None,
                wall_s=as_number(summary.get("wall_s")),
                bytes=as_int(summary.get("bytes")),
                model_count=trained.get(row["key"], 0),
                ablations=ablations.get(row["key"], []),
                created_at=row["created_at"],
            )
        )
    return out


def _model_counts(session: Session) -> dict[str, int]:
    counts: dict[str, int] = defaultdict(int)
    for m in model_summaries(session):
        if m.dataset is not None and m.dataset.key is not None:
            counts[m.dataset.key] += 1
    return counts


@dataclass(frozen=True)
class DatasetFilter:
    town: str | None = None
    minutes: float | None = None
    seed: int | None = None
    ablation: int | None = None


def list_datasets(session: Session, f: DatasetFilter, *, limit: int = 200, offset: int = 0) -> DatasetsPublic:
    """A page of the datasets that pass the filter, oldest first, with their number."""
    where = [_in_ablation(session, Dataset, f.ablation)] if f.ablation is not None else []
    datasets = [
        d
        for d in dataset_summaries(session, where)
        if (f.town is None or d.town == f.town)
        and (f.minutes is None or d.minutes == f.minutes)
        and (f.seed is None or d.seed == f.seed)
    ]
    return DatasetsPublic(data=datasets[offset : offset + limit], count=len(datasets))


def models_trained_on(session: Session, key: str) -> list[ModelRef]:
    return [
        ModelRef(id=m.id, key=m.key, variant=m.variant, budget=m.budget, seed=m.seed)
        for m in model_summaries(session)
        if m.dataset is not None and m.dataset.key == key
    ]


def benches_of_model(session: Session, model: Model) -> list[BenchRef]:
    """The bench results that drove ``model``, oldest first: those of bench jobs that waited for
    its training step, and those whose ``model`` is its folder."""
    benched = select(JobDep.job_id).join(Job, col(Job.id) == col(JobDep.dep_id)).where(Job.key == model.key)
    by_path = [col(BenchResult.model).endswith(f"/models/{model.key}", autoescape=True)]
    if model.path:
        by_path.append(col(BenchResult.model) == model.path)
    query = (
        select(BenchResult, Job.params)
        .outerjoin(Job, col(Job.id) == col(BenchResult.job_id))
        .where(or_(col(BenchResult.job_id).in_(benched), *by_path))
        .order_by(col(BenchResult.id))
    )
    out = []
    for result, params in session.execute(query):
        town = as_str((params or {}).get("town"))
        if town is None and result.suite in SUITES:
            town = SUITES[result.suite].default_town
        out.append(
            BenchRef(
                id=row_id(result),
                key=result.key,
                table=result.table,
                suite=result.suite,
                town=town,
                seed=result.seed,
                episodes=result.episodes,
                success_rate=result.success_rate,
                created_at=result.created_at,
            )
        )
    return out
