"""Tables and HTTP schemas, in the template's families: ``XBase`` (shared fields), ``X`` (the
table), ``XCreate`` (a request body), ``XPublic`` (a response).

Times are UTC (timezone-aware). JSON columns hold what the pipeline returns, unchanged.
"""

from __future__ import annotations

from datetime import UTC, datetime
from enum import StrEnum
from typing import Any, Protocol

from pydantic import BaseModel, ConfigDict, field_validator, model_validator
from pydantic import Field as PydanticField
from sqlalchemy import JSON, UniqueConstraint
from sqlalchemy import Enum as SAEnum
from sqlmodel import Field, SQLModel

from lbw.pipeline import PRESETS, AblationSpec, preset
from lbw.sim.town_spec import available_towns


def utcnow() -> datetime:
    return datetime.now(UTC)


class _Row(Protocol):
    id: int | None


def row_id(row: _Row) -> int:
    """The id of a stored row (SQLModel types ``id`` as optional: it is ``None`` until a flush)."""
    if row.id is None:
        raise ValueError(f"{type(row).__name__} has no id yet: it was never flushed")
    return row.id


class JobKind(StrEnum):
    COLLECT = "collect"
    TRAIN = "train"
    BENCH = "bench"
    ABLATION = "ablation"


class JobStatus(StrEnum):
    QUEUED = "queued"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"


TERMINAL = (JobStatus.SUCCEEDED, JobStatus.FAILED, JobStatus.CANCELLED)


def _by_value(enum: type[StrEnum]) -> SAEnum:
    """Store an enum's values ("queued"), not its names, so the table reads plainly in SQL."""
    return SAEnum(enum, values_callable=lambda e: [m.value for m in e], native_enum=False, length=16)


# --- jobs -------------------------------------------------------------------------------------


class JobBase(SQLModel):
    kind: JobKind = Field(index=True, sa_type=_by_value(JobKind))
    key: str | None = Field(default=None, index=True)
    """The pipeline step's content hash (its artifact folder); ``None`` for ablation jobs."""
    label: str = ""
    params: dict[str, Any] = Field(default_factory=dict, sa_type=JSON)
    tags: dict[str, Any] = Field(default_factory=dict, sa_type=JSON)
    ablation_id: int | None = Field(default=None, foreign_key="ablation.id", index=True)


class Job(JobBase, table=True):
    """One unit of work; this table is the queue."""

    id: int | None = Field(default=None, primary_key=True)
    status: JobStatus = Field(default=JobStatus.QUEUED, index=True, sa_type=_by_value(JobStatus))
    progress: float = 0.0
    """0..1, from the pipeline's ``on_progress``."""
    message: str = ""
    attempts: int = 0
    """Claims so far (a lost worker's claim counts; a clean shutdown's does not)."""
    max_attempts: int = 3
    worker: str | None = None
    pid: int | None = None
    """The process running the job (local executor)."""
    node: str | None = None
    """Where the latest attempt ran: the host (local executor), or the Ray node id and host."""
    heartbeat: datetime | None = None
    cancel_requested: bool = False
    result: dict[str, Any] | None = Field(default=None, sa_type=JSON)
    error: str | None = None
    traceback: str | None = None
    created_at: datetime = Field(default_factory=utcnow)
    started_at: datetime | None = None
    finished_at: datetime | None = None


class JobDep(SQLModel, table=True):
    """``job_id`` may run once ``dep_id`` succeeded."""

    job_id: int = Field(foreign_key="job.id", primary_key=True)
    dep_id: int = Field(foreign_key="job.id", primary_key=True, index=True)


class JobPublic(JobBase):
    id: int
    status: JobStatus
    progress: float
    message: str
    attempts: int
    max_attempts: int
    worker: str | None
    pid: int | None
    node: str | None = None
    heartbeat: datetime | None
    cancel_requested: bool
    result: dict[str, Any] | None
    error: str | None
    traceback: str | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    deps: list[int] = []


class JobsPublic(SQLModel):
    data: list[JobPublic]
    count: int


# --- ablations --------------------------------------------------------------------------------


class AblationBase(SQLModel):
    name: str = ""
    preset: str | None = None
    spec: dict[str, Any] = Field(default_factory=dict, sa_type=JSON)


class Ablation(AblationBase, table=True):
    id: int | None = Field(default=None, primary_key=True)
    job_id: int | None = Field(default=None, foreign_key="job.id")
    """The ablation's own job, which finishes when its steps do."""
    created_at: datetime = Field(default_factory=utcnow)


class AblationPublic(AblationBase):
    id: int
    job_id: int
    created_at: datetime
    job: JobPublic
    jobs: list[JobPublic]


# --- artifacts of finished steps --------------------------------------------------------------


class Dataset(SQLModel, table=True):
    id: int | None = Field(default=None, primary_key=True)
    key: str = Field(unique=True)
    job_id: int | None = Field(default=None, foreign_key="job.id")
    path: str | None = None
    digest: str | None = None
    """SHA-256 over the artifact's files when it was made (lbw.digests)."""
    summary: dict[str, Any] = Field(default_factory=dict, sa_type=JSON)
    created_at: datetime = Field(default_factory=utcnow)


class Model(SQLModel, table=True):
    id: int | None = Field(default=None, primary_key=True)
    key: str = Field(unique=True)
    job_id: int | None = Field(default=None, foreign_key="job.id")
    variant: str | None = None
    path: str | None = None
    digest: str | None = None
    summary: dict[str, Any] = Field(default_factory=dict, sa_type=JSON)
    created_at: datetime = Field(default_factory=utcnow)


class BenchResultBase(SQLModel):
    key: str = Field(unique=True)
    """The bench step's key: a result is recorded once however many jobs ran that step."""
    table: str | None = Field(default=None, index=True)
    variant: str | None = Field(default=None, index=True)
    budget: float | None = None
    seed: int | None = None
    suite: str = Field(index=True)
    refurbish: float | None = None
    wp_noise: float | None = None
    model: str | None = None
    episodes: int = 0
    success_rate: float | None = None
    """0..1, like the other rates."""
    collision_rate: float | None = None
    timeout_rate: float | None = None
    route_completion: float | None = None
    km_driven: float | None = None
    red_lights: int | None = None
    wall_s: float | None = None
    path: str | None = None


class BenchResult(BenchResultBase, table=True):
    id: int | None = Field(default=None, primary_key=True)
    job_id: int | None = Field(default=None, foreign_key="job.id")
    digest: str | None = None
    created_at: datetime = Field(default_factory=utcnow)


class BenchResultPublic(BenchResultBase):
    id: int
    job_id: int | None
    created_at: datetime


class CellRef(SQLModel):
    """Which cell: a table (``table1``, ``table2``, ``table3``, or the reference rows ``expert`` and
    ``oracle``) and its axes."""

    table: str
    variant: str
    budget: float | None
    suite: str
    refurbish: float | None
    wp_noise: float | None


class ResultCell(CellRef):
    """One cell of a results table: the runs of one variant x budget x suite (and Table 3 axes).

    The runs of one training seed are one sample set: their episodes are merged by episode id, so
    a re-run episode counts once (``lbw.tables.sample_set``)."""

    metric: str = "success %"
    mean: float | None
    """Mean over the training seeds of each seed's success % over its episodes."""
    std: float | None
    """Population standard deviation of the seeds' success % (0 for one seed), as ``lbw.tables``."""
    n: int
    """Training seeds (sample sets), not runs."""
    ci95: list[float] | None = None
    """``[lo, hi]``: the 95 % bootstrap CI of the success % over episodes and seeds (``lbw.stats``);
    None when a seed's runs carry no per-episode outcomes."""
    episodes: int = 0
    """Distinct episodes behind the cell (0 without per-episode outcomes)."""
    runs: list[BenchResultPublic]


class PairedRunsPublic(SQLModel):
    """``GET /api/results/{a}/paired/{b}``: run A's success minus run B's over the episodes both
    ran, with the paired bootstrap CI (``lbw.stats.paired_difference``, one seed each)."""

    a: int
    b: int
    diff: float | None
    """[percentage points]; None when the two runs share no episode."""
    ci95: list[float] | None
    episodes: int
    """Episodes both ran (by episode id: route and traffic seed)."""
    excludes_zero: bool


class ComparisonPublic(SQLModel):
    """A paired difference A - B of two cells over the episodes both ran (``lbw.tables``)."""

    a: str
    b: str
    budget: float | None
    """A's budget [minutes]."""
    budget_b: float | None
    """B's: the same as A's but in the data-efficiency pairs (LbW on less data vs Ego on the most)."""
    suite: str
    diff: float
    """[percentage points] A's success % minus B's over the shared episodes."""
    ci95: list[float] | None
    """``[lo, hi]`` of the paired bootstrap (the same episode draw for both, seeds drawn apart)."""
    episodes: int
    """Episodes both cells ran."""
    a_cell: CellRef
    b_cell: CellRef


class ResultsPublic(SQLModel):
    cells: list[ResultCell]
    count: int
    comparisons: list[ComparisonPublic] = []


# --- episodes ---------------------------------------------------------------------------------


class EpisodeBase(SQLModel):
    episode: str
    """The episode's id in its suite, e.g. ``nc-regular-Town02-r03-s1``."""
    route: int | None = None
    traffic_seed: int | None = None
    outcome: str
    """``success`` | ``collision`` | ``timeout``."""
    reason: str | None = None
    route_completion: float | None = None
    """0..1."""
    km_driven: float | None = None
    collisions: dict[str, int] = Field(default_factory=dict, sa_type=JSON)
    """Collisions by kind (``collision_vehicle``, ``collision_static``, ...)."""
    red_lights: int | None = None
    recording: str | None = None
    """The episode's Rerun ``.rrd`` file, when it was recorded."""
    collision_events: list[dict[str, Any]] = Field(
        default_factory=list, sa_type=JSON, sa_column_kwargs={"server_default": "[]"}
    )
    """Each contact of the ego, at its first step: ``t`` [s], ``type``, ``counterpart``,
    ``other_kind`` (``vehicle`` | ``pedestrian`` | ``static``), ``other_speed`` [m/s] (null for
    static), ``other_pose`` ``[x, y, yaw]`` [m, m, rad] in the ego frame (x forward, y left; null
    for static), ``ego_speed`` [m/s], ``ego_lateral_deviation`` [m] (+ = left of the route)."""
    turn_deviation: dict[str, list[float]] = Field(
        default_factory=dict, sa_type=JSON, sa_column_kwargs={"server_default": "{}"}
    )
    """``{"left": [...], "right": [...]}``: the largest lateral deviation [m] from the route in each
    left and right turn driven through."""
    extra: dict[str, Any] = Field(default_factory=dict, sa_type=JSON)
    """The rest of the pipeline's episode result, as it came."""


class Episode(EpisodeBase, table=True):
    __table_args__ = (UniqueConstraint("result_id", "episode"),)

    id: int | None = Field(default=None, primary_key=True)
    result_id: int = Field(foreign_key="benchresult.id", index=True)


class EpisodePublic(EpisodeBase):
    id: int
    result_id: int
    recording_url: str | None = None
    """``/api/artifacts/...`` for the recording, when it lies under runs/."""


class EpisodesPublic(SQLModel):
    data: list[EpisodePublic]
    count: int


# --- the registry: collected datasets and trained models --------------------------------------


class CodeVersion(SQLModel):
    """The code that made an artifact (``meta.json`` ``code``)."""

    package: str | None = None
    commit: str | None = None
    dirty: bool | None = None


class DatasetCounts(SQLModel):
    """What a collection holds (``meta.json`` ``counts``)."""

    frames: int | None = None
    segments: int | None = None
    """Drive segments (the ego is relocated between them)."""
    detections: int | None = None
    ego_samples: int | None = None
    lbw_samples: int | None = None
    """Samples of watched vehicles (Learning by Watching)."""
    lbw_per_ego: float | None = None
    tracks_watched: int | None = None
    """Distinct tracked vehicles that gave LbW samples."""


class EstimationQuality(SQLModel):
    """How good the LbW estimates are against the simulator's truth (``meta.json``
    ``estimation``; valid watched samples only)."""

    command_accuracy: float | None = None
    """0..1: the inferred high-level command is the true one."""
    speed_mae: float | None = None
    """[m/s]"""
    waypoint_ade: float | None = None
    """[m] mean displacement of the estimated waypoints."""
    waypoint_fde: float | None = None
    """[m] displacement of the last waypoint."""
    pose_error: float | None = None
    """[m] position error of the watched vehicle's estimated pose."""
    heading_error_deg: float | None = None
    bev_iou_visible: float | None = None
    """Vehicle-channel IoU of the estimated BEV inside the part the ego perceived."""
    bev_iou_occluded: float | None = None
    """The same outside it."""
    bev_iou_samples: int | None = None


class DatasetRef(SQLModel):
    """A dataset as a model names it: ``id`` is the ``/api/datasets/{id}`` row (``None`` when the
    database has no row of that key)."""

    id: int | None = None
    key: str | None = None
    town: str | None = None
    minutes: float | None = None


class ModelRef(SQLModel):
    """A model as a dataset lists it (``/api/models/{id}``)."""

    id: int
    key: str
    variant: str | None = None
    budget: float | None = None
    seed: int | None = None


class BenchRef(SQLModel):
    """A bench result of a model (``/api/results/{id}``, its episodes at ``/api/episodes?result=id``)."""

    id: int
    key: str
    table: str | None = None
    suite: str
    town: str | None = None
    seed: int | None = None
    episodes: int = 0
    success_rate: float | None = None
    """0..1."""
    created_at: datetime


class DatasetSummary(SQLModel):
    """A row of ``GET /api/datasets``: what the database holds (no file is read)."""

    id: int
    key: str
    job_id: int | None = None
    town: str | None = None
    minutes: float | None = None
    """The collection's length: the budget of the models trained on it."""
    seed: int | None = None
    traffic: str | None = None
    held_out: bool | None = None
    """Driven on the town's held-out routes (validation and adaptation data)."""
    counts: DatasetCounts
    estimation: EstimationQuality
    dropped_total: int | None = None
    """Candidate LbW samples dropped (their reasons: ``dropped`` of ``GET /api/datasets/{id}``)."""
    wall_s: float | None = None
    bytes: int | None = None
    model_count: int = 0
    """Models trained on it."""
    ablations: list[int] = []
    """The ablations that have its step."""
    created_at: datetime


class DatasetsPublic(SQLModel):
    data: list[DatasetSummary]
    count: int


class DatasetPublic(DatasetSummary):
    """``GET /api/datasets/{id}``: the row and its ``meta.json``."""

    path: str | None = None
    meta_url: str | None = None
    """``/api/artifacts/...`` of its ``meta.json``, when the file is there."""
    recording_url: str | None = None
    """``/api/artifacts/.../drive.rrd``: the Rerun recording of the drive (``lbw collect --record``)."""
    figure_url: str | None = None
    """``/api/datasets/{id}/figure.png`` (the paper's Fig. 2 for one of its frames), when its
    data file is there."""
    dropped: dict[str, int] = {}
    """Candidate LbW samples dropped, by reason."""
    causes: dict[str, float] = {}
    """The braking-cause fractions of the samples (``lbw.data.cause_metrics``; 0..1)."""
    wall_s_by_stage: dict[str, float] = {}
    """[s] ``drive``, ``extract``, ``measure``, ``total``."""
    config: dict[str, Any] | None = None
    """The collection's config (drive, samples, bev), as ``meta.json`` has it."""
    code: CodeVersion | None = None
    models: list[ModelRef] = []
    """The models trained on it."""
    meta_error: str | None = None
    """Why ``meta.json`` could not be read whole (missing, not JSON, a field of another shape);
    the answer then holds what the database has."""


class ValidationMetrics(SQLModel):
    """The model on the validation data's ego samples (``meta.json`` ``val``)."""

    l1: float | None = None
    """[m] waypoint L1 of the commanded head."""
    ade: float | None = None
    """[m]"""
    fde: float | None = None
    """[m]"""
    samples: int | None = None
    l1_per_command: dict[str, float] = {}
    """[m] by command: ``follow``, ``left``, ``right``, ``straight``."""


class EpochMetrics(SQLModel):
    epoch: int
    train_l1: float | None = None
    """[m] mean training loss of the epoch."""
    val_l1: float | None = None
    """[m] validation L1 after the epoch."""


class Refurbishment(SQLModel):
    """How the LbW labels were refurbished by an ego model (``meta.json`` ``refurbish``)."""

    beta: float | None = None
    ego_model: str | None = None
    mean_label_change_m: float | None = None


class ModelSummary(SQLModel):
    """A row of ``GET /api/models``: what the database holds (no file is read)."""

    id: int
    key: str
    job_id: int | None = None
    variant: str | None = None
    budget: float | None = None
    """[min] of the data it was trained on (a fine-tuned model: of its base model's data)."""
    seed: int | None = None
    """The training seed."""
    town: str | None = None
    """The town of its training data."""
    refurbish: float | None = None
    wp_noise: float | None = None
    fine_tuned: bool = False
    """Fine-tuned from the model ``init_key`` (the Town03 adaptation)."""
    init_key: str | None = None
    dataset: DatasetRef | None = None
    """The data it was trained on."""
    val_dataset: DatasetRef | None = None
    """The data its ``val_*`` figures were measured on (``None``: trained without validation)."""
    train_samples: int | None = None
    samples_requested: int | None = None
    """The sample budget asked for (``None``: a number of epochs was, or an older record)."""
    samples_trained: int | None = None
    """Samples drawn: the budget rounded up to whole epochs."""
    epochs: int | None = None
    samples_per_s: float | None = None
    wall_s: float | None = None
    parameters: int | None = None
    val_l1: float | None = None
    """[m] on the validation data (``None``: trained without it)."""
    val_ade: float | None = None
    val_fde: float | None = None
    ablations: list[int] = []
    """The ablations that have its step."""
    created_at: datetime


class ModelsPublic(SQLModel):
    data: list[ModelSummary]
    count: int


class ModelPublic(ModelSummary):
    """``GET /api/models/{id}``: the row, its ``meta.json`` and the bench results of it."""

    path: str | None = None
    meta_url: str | None = None
    checkpoint_url: str | None = None
    """``/api/artifacts/.../model.pt``, when the file is there."""
    config: dict[str, Any] | None = None
    """The training config (``lbw.train.bc.TrainConfig``), as ``meta.json`` has it."""
    network: dict[str, Any] | None = None
    """The network's config (``meta.json`` ``model_config``)."""
    validation: ValidationMetrics | None = None
    train_samples_by_source: dict[str, int] = {}
    """``ego``, ``lbw``."""
    samples_per_epoch: int | None = None
    steps: int | None = None
    device: str | None = None
    history: list[EpochMetrics] = []
    loss_curve: list[float] = []
    """[m] mean training loss over each ``loss_curve_every`` optimizer steps."""
    loss_curve_every: int = 10
    refurbishment: Refurbishment | None = None
    code: CodeVersion | None = None
    benches: list[BenchRef] = []
    """The bench results that drove it, oldest first."""
    meta_error: str | None = None
    """Why ``meta.json`` could not be read whole (missing, not JSON, a field of another shape);
    the answer then holds what the database has."""


# --- health -----------------------------------------------------------------------------------


class Health(SQLModel):
    status: str
    version: str
    executor: str
    workers: int
    """Worker processes (or Ray slots) alive in this service."""
    queue: dict[str, int]
    token_required: bool = False
    """Whether reads and writes need the API token (LBW_API_TOKEN; ``POST /api/session``)."""


class ArtifactCheck(SQLModel):
    """One stored artifact checked against the digests recorded when it was made."""

    kind: str
    key: str
    job_id: int | None
    status: str
    """``ok``; ``recorded`` (made before digests: trusted now and recorded); ``unchecked`` (a row
    no job describes, without a recorded digest: left as it is); ``changed`` or ``missing``
    (invalidated: its row is gone from the tables and its step runs again when
    asked)."""
    detail: str = ""


class ArtifactsVerified(SQLModel):
    checked: int
    counts: dict[str, int]
    problems: list[ArtifactCheck]
    """The changed and missing artifacts (the ok and recorded ones are only counted)."""


# --- request bodies ---------------------------------------------------------------------------


def _exactly_one_source(schema: dict[str, Any]) -> None:
    """The schema says what the model accepts: ``spec`` (an object) or ``preset`` (a name), exactly
    one of them, neither as null."""
    props = schema["properties"]
    for name in ("spec", "preset"):
        variants = [v for v in props[name].pop("anyOf", []) if v.get("type") != "null"]
        props[name].pop("default", None)
        if len(variants) == 1:
            props[name].update(variants[0])
    props["preset"]["enum"] = list(PRESETS)
    schema["oneOf"] = [{"required": ["spec"]}, {"required": ["preset"]}]


class AblationCreate(BaseModel):
    """``POST /api/ablations``: a spec, or the name of a preset (``quick``, ``paper``)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra=_exactly_one_source)

    spec: AblationSpec | None = None
    preset: str | None = None
    name: str = PydanticField(default="", max_length=200)

    @field_validator("preset")
    @classmethod
    def _known_preset(cls, v: str | None) -> str | None:
        if v is not None and v not in PRESETS:
            raise ValueError(f"unknown preset {v!r}; choose {' or '.join(PRESETS)}")
        return v

    @field_validator("spec")
    @classmethod
    def _installed_town(cls, v: AblationSpec | None) -> AblationSpec | None:
        """Over REST a town is the name of an installed town: a path would let a request read
        (and, through a job's error, show) any file of the server."""
        installed = available_towns()
        if v is not None and v.town not in installed:
            raise ValueError(f"town: over the API a town is an installed town's name: {', '.join(installed)}")
        return v

    @model_validator(mode="before")
    @classmethod
    def _no_nulls(cls, data: Any) -> Any:
        if isinstance(data, dict):
            for name in ("spec", "preset"):
                if name in data and data[name] is None:
                    raise ValueError(
                        f"{name}: leave it out instead of null (give exactly one of spec or preset)"
                    )
        return data

    @model_validator(mode="after")
    def _one_source(self) -> AblationCreate:
        if (self.spec is None) == (self.preset is None):
            raise ValueError("give exactly one of 'spec' (an AblationSpec) or 'preset'")
        return self

    def resolved(self) -> AblationSpec:
        return self.spec if self.spec is not None else preset(self.preset or "")
