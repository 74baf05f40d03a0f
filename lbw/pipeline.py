"""Ablation plans (DESIGN.md section 4): a spec expands into a DAG of collect -> train -> bench.

Every step is keyed by the content hash of its config, which is also its artifact folder for
collect and train steps (``runs/datasets/<key>``, ``runs/models/<key>``); a step whose artifact
exists is reused, never recomputed. Ego and LbW variants share one dataset per budget,
refurbishment depends on the ego model of the same data and seed, and every training run
depends on the one validation collection, so nothing is computed twice even in parallel.

``tables(bench_rows(steps, results))`` turns the bench results into the paper's tables, ``markdown`` prints
them beside the paper's numbers, and ``results_report`` is the JSON of a finished plan built from
its stored artifacts alone (``lbw tables``; what ``docs/results.json`` is). The same plan has
two front ends: ``run_plan`` (``lbw ablate``, a local process pool) and the backend's job queue,
which stores each step as a job and calls ``run_step`` in a worker.
"""

from __future__ import annotations

import enum
import math
import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field, fields, replace
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError, field_validator

from lbw.artifacts import config_dict, config_hash
from lbw.bench.runner import BenchConfig, bench
from lbw.bench.runner import is_done as bench_done
from lbw.bench.suites import SUITES
from lbw.data.collect import CollectConfig, collect, dataset_path
from lbw.data.drive import DriveConfig
from lbw.sim.town_spec import TownFileError, town_path
from lbw.sim.world import Traffic
from lbw.tables import markdown, tables
from lbw.train.bc import VALIDATION, TrainConfig, Variant, model_dir, model_key_for, stored_model

Progress = Callable[[float, str], None]
DATA_SEED = 0  # one dataset per budget; the training seed varies, the data does not (PROTOCOL.md)
TOWN02_SUITES = ("nc-regular", "nc-dense", "ob")
TOWN03_SUITES = ("t3-nc-regular", "t3-nc-dense", "t3-ob")
EXPERT = "expert"
ORACLE = "oracle"
REFERENCES = (EXPERT, ORACLE)  # benches without a model: the reference rows
__all__ = [
    "AblationSpec",
    "NoiseStudy",
    "PRESETS",
    "Step",
    "StepKind",
    "expand",
    "is_done",
    "markdown",
    "preset",
    "results_report",
    "run_plan",
    "stored_results",
    "run_step",
    "tables",
]


TRAIN_OVERRIDES = frozenset(f.name for f in fields(TrainConfig)) - {
    "variant", "seed", "refurbish", "wp_noise", "sample_budget", "init",
}  # fmt: skip
"""The TrainConfig fields an ablation may set for all its models (``AblationSpec.train``)."""


def apply_train_overrides(cfg: TrainConfig, overrides: dict[str, Any]) -> TrainConfig:
    """``cfg`` with the fields of ``overrides`` (JSON values: enums by value, ``augment`` as an
    object), validated as TrainConfig validates itself; a ``ValueError`` names the problem."""
    if not overrides:
        return cfg
    try:
        checked = TypeAdapter(TrainConfig).validate_python({**config_dict(cfg), **overrides})
    except ValidationError as exc:
        problems = "; ".join(
            ": ".join(
                [
                    *([".".join(map(str, e["loc"]))] if e["loc"] else []),
                    e["msg"].removeprefix("Value error, "),
                ]
            )
            for e in exc.errors()
        )
        raise ValueError(problems) from None
    return replace(cfg, **{name: getattr(checked, name) for name in overrides})  # the rest exactly as given


class StepKind(enum.StrEnum):
    COLLECT = "collect"
    TRAIN = "train"
    BENCH = "bench"


class NoiseStudy(BaseModel):
    """The paper's Table 3: one variant and budget under waypoint noise, with and without
    refurbishment."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    variant: Variant = Variant.LBW_LATE
    budget: float = Field(default=60.0, gt=0, description="minutes")
    wp_noise: float = Field(default=1.0, ge=0, description="[m]")
    refurbish: float = Field(default=0.5, ge=0, le=1, description="beta")


class AblationSpec(BaseModel):
    """Variants x budgets x seeds x (refurbish x wp_noise) x suites. Rows with refurbishment or
    waypoint noise make the paper's Table 3; the plain rows Table 1."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    variants: list[Variant] = Field(min_length=1)
    budgets: list[float] = Field(min_length=1, description="minutes of ego driving in the training town")
    seeds: list[int] = Field(default=[0], min_length=1, description="training seeds")
    suites: list[str] = Field(default=list(TOWN02_SUITES), min_length=1)
    episodes: int | None = Field(default=None, ge=1, description="first N episodes of each suite")
    refurbish: list[float | None] = Field(default=[None], min_length=1, description="betas; null = off")
    wp_noise: list[float] = Field(default=[0.0], min_length=1, description="[m] noise on LbW labels")
    sample_budget: int | None = Field(default=None, ge=1, description="training samples per model")
    town: str = "Town01"
    traffic: Traffic = Traffic.DENSE
    validate_models: bool = Field(
        default=True, description="measure val_l1 on the held-out Town01 collection"
    )
    expert: bool = Field(default=True, description="also bench the expert: the reference row")
    oracle: bool = Field(
        default=True,
        description="also bench the oracle (true-route waypoints through the controller): "
        "what the controller alone costs",
    )
    bench_seed: int = 0
    record_episodes: int = Field(
        default=2, ge=0, description="Rerun recordings of each bench's first N episodes"
    )
    adaptation_minutes: float = Field(default=10.0, gt=0, description="Town03 data for the t3 suites")
    adaptation_samples: int = Field(default=50_000, ge=1, description="fine-tuning samples per model")
    noise_study: NoiseStudy | None = None
    data_seed: int = Field(
        default=DATA_SEED,
        ge=0,
        description="seed of every collection (traffic, spawns); the training seeds vary, the data does not",
    )
    train: dict[str, Any] = Field(
        default_factory=dict,
        description="TrainConfig fields for every model the plan trains: "
        + ", ".join(sorted(TRAIN_OVERRIDES))
        + " (the grid sets variant, seed, refurbish, wp_noise, sample_budget and init)",
    )

    @field_validator("train")
    @classmethod
    def _train_fields(cls, v: dict[str, Any]) -> dict[str, Any]:
        unknown = sorted(set(v) - TRAIN_OVERRIDES)
        if unknown:
            raise ValueError(
                f"unknown or grid-set training field(s) {', '.join(unknown)}; "
                f"settable: {', '.join(sorted(TRAIN_OVERRIDES))}"
            )
        apply_train_overrides(TrainConfig(), v)  # refused here, not in the training job
        return v

    @field_validator("budgets")
    @classmethod
    def _positive_budgets(cls, v: list[float]) -> list[float]:
        if any(not math.isfinite(b) or b <= 0 for b in v):
            raise ValueError("every budget must be a positive number of minutes")
        return v

    @field_validator("suites")
    @classmethod
    def _known_suites(cls, v: list[str]) -> list[str]:
        unknown = [s for s in v if s not in SUITES]
        if unknown:
            raise ValueError(f"unknown suite(s) {', '.join(unknown)}; available: {', '.join(SUITES)}")
        return v

    @field_validator("town")
    @classmethod
    def _known_town(cls, v: str) -> str:
        try:
            town_path(v)  # a shipped town's name or a town file: refused here, not at the collect step
        except TownFileError as exc:
            raise ValueError(str(exc)) from None
        return v

    @field_validator("refurbish")
    @classmethod
    def _betas(cls, v: list[float | None]) -> list[float | None]:
        if any(b is not None and not 0.0 <= b <= 1.0 for b in v):
            raise ValueError("every refurbish beta must be in [0, 1] (or null for none)")
        return v

    @field_validator("wp_noise")
    @classmethod
    def _noise(cls, v: list[float]) -> list[float]:
        if any(not math.isfinite(s) or s < 0 for s in v):
            raise ValueError("every wp_noise must be >= 0 m")
        return v


PRESETS: dict[str, AblationSpec] = {
    # PROTOCOL.md's full design: Table 1 (4 variants x 3 budgets x 3 seeds x 3 suites x 50 episodes),
    # Table 2 (the 60-minute models fine-tuned on 10 minutes of Town03, 3 Town03 suites) and
    # Table 3 (lbw-late on 60 minutes with 1 m waypoint noise, with and without refurbishment).
    "paper": AblationSpec(
        variants=list(Variant),
        budgets=[60, 30, 10],
        seeds=[0, 1, 2],
        suites=[*TOWN02_SUITES, *TOWN03_SUITES],
        noise_study=NoiseStudy(),
    ),
    # Answers "does LbW beat Ego at 10 minutes?" with power: one budget, three training seeds, every
    # episode of NC-R, NC-D and OB, the plain and the late-fusion LbW variant and the late one
    # refurbished at beta 0.5 (late fusion is the paper's best variant; the choice reads none of
    # our test scores), 100k samples per model. Paired comparisons with CIs (lbw.stats).
    "quick": AblationSpec(
        variants=[Variant.EGO, Variant.LBW, Variant.LBW_LATE],
        budgets=[10],
        seeds=[0, 1, 2],
        suites=list(TOWN02_SUITES),
        sample_budget=100_000,
        noise_study=NoiseStudy(variant=Variant.LBW_LATE, budget=10, wp_noise=0.0, refurbish=0.5),
    ),
}


def preset(name: str) -> AblationSpec:
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; choose {' or '.join(PRESETS)}") from None


@dataclass(frozen=True)
class Step:
    kind: StepKind
    key: str  # content hash of the config; the artifact folder of collect and train steps
    params: dict[str, Any]  # JSON; run_step(kind, params) rebuilds the config from it
    deps: tuple[str, ...]
    label: str
    tags: dict[str, Any] = field(default_factory=dict)  # what a bench result is a cell of


# -- configs from params (the JSON a job row stores) ----------------------------------------------
def collect_config(p: dict[str, Any]) -> CollectConfig:
    drive = DriveConfig(
        town=p["town"],
        minutes=float(p["minutes"]),
        seed=int(p["seed"]),
        traffic=Traffic(p["traffic"]),
        held_out=bool(p.get("held_out", False)),
    )
    return CollectConfig(drive=drive)


def train_config(p: dict[str, Any]) -> TrainConfig:
    cfg = TrainConfig(
        variant=Variant(p["variant"]),
        seed=int(p["seed"]),
        refurbish=p.get("refurbish"),
        wp_noise=float(p.get("wp_noise", 0.0)),
        init=_train_key(p["init"]) if p.get("init") else None,
    )
    cfg = apply_train_overrides(cfg, p.get("train") or {})
    return replace(cfg, sample_budget=int(p["sample_budget"])) if p.get("sample_budget") else cfg


def _train_key(p: dict[str, Any]) -> str:
    val = VALIDATION.key() if p["validate"] else None
    return model_key_for(train_config(p), collect_config(p["data"]).key(), val)


def bench_config(p: dict[str, Any]) -> BenchConfig:
    model = p["model"] if p["model"] in REFERENCES else str(model_dir(_train_key(p["model"])))
    return BenchConfig(model=model, suite=p["suite"], seed=int(p["seed"]), episodes=p.get("episodes"))


# -- expansion -------------------------------------------------------------------------------------
def _collect_step(p: dict[str, Any], label: str) -> Step:
    return Step(StepKind.COLLECT, collect_config(p).key(), p, (), label)


def _train_step(p: dict[str, Any], deps: tuple[str, ...]) -> Step:
    extra = f" beta {p['refurbish']}" if p.get("refurbish") is not None else ""
    extra += f" noise {p['wp_noise']} m" if p.get("wp_noise") else ""
    extra += f" fine-tuned on {p['data']['town']}" if p.get("init") else ""
    minutes = p["init"]["data"]["minutes"] if p.get("init") else p["data"]["minutes"]
    label = f"train {p['variant']} {minutes:g} min seed {p['seed']}{extra}"
    return Step(StepKind.TRAIN, _train_key(p), p, deps, label)


def _bench_step(p: dict[str, Any], dep: str | None, tags: dict[str, Any], label: str) -> Step:
    return Step(StepKind.BENCH, config_hash(p, salt="bench-step"), p, (dep,) if dep else (), label, tags)


def expand(spec: AblationSpec) -> list[Step]:
    """The plan's steps in dependency order, each once. Town02 suites bench the Town01 models;
    Town03 suites (Table 2) bench each variant fine-tuned on the adaptation data from its model
    of the largest budget."""
    steps: dict[str, Step] = {}

    def add(step: Step) -> str:
        steps.setdefault(step.key, step)
        return step.key

    val_key = None
    if spec.validate_models:
        val_key = add(
            Step(StepKind.COLLECT, VALIDATION.key(), _drive_params(VALIDATION), (), "collect validation")
        )
    town02 = [s for s in spec.suites if s not in TOWN03_SUITES]
    town03 = [s for s in spec.suites if s in TOWN03_SUITES]
    adapt = {"town": "Town03", "minutes": spec.adaptation_minutes, "seed": spec.data_seed}
    adapt |= {"traffic": str(spec.traffic), "held_out": True}
    for variant, budget, seed, beta, noise in _grid(spec):
        data = {
            "town": spec.town,
            "minutes": float(budget),
            "seed": spec.data_seed,
            "traffic": str(spec.traffic),
        }
        data_key = add(_collect_step(data, f"collect {spec.town} {budget:g} min"))
        base = {
            "data": data,
            "seed": seed,
            "sample_budget": spec.sample_budget,
            "validate": spec.validate_models,
        }
        if spec.train:  # only then: the keys of plans without overrides stay what they were
            base["train"] = dict(spec.train)
        deps = tuple(k for k in (data_key, val_key) if k)
        if beta is not None:  # refurbishment reuses the ego model of the same data and seed
            deps += (add(_train_step({**base, "variant": "ego", "refurbish": None, "wp_noise": 0.0}, deps)),)
        train = {**base, "variant": str(variant), "refurbish": beta, "wp_noise": noise}
        model_key = add(_train_step(train, deps))
        plain = beta is None and noise == 0
        tags = {"variant": str(variant), "budget": budget, "seed": seed, "refurbish": beta, "wp_noise": noise}
        for suite in town02:
            _add_bench(add, spec, train, model_key, {**tags, "table": "table1" if plain else "table3"}, suite)
        if town03 and plain and budget == max(spec.budgets):
            adapt_key = add(
                _collect_step(adapt, f"collect Town03 {spec.adaptation_minutes:g} min adaptation")
            )
            tuned = {**train, "data": adapt, "init": train, "sample_budget": spec.adaptation_samples}
            tuned_key = add(_train_step(tuned, tuple(k for k in (adapt_key, val_key, model_key) if k)))
            for suite in town03:
                _add_bench(add, spec, tuned, tuned_key, {**tags, "table": "table2"}, suite)
    for reference, wanted in ((EXPERT, spec.expert), (ORACLE, spec.oracle)):
        if wanted:
            for suite in spec.suites:
                tags = {"variant": reference, "suite": suite, "table": reference}
                add(
                    _bench_step(
                        _bench_params(spec, reference, suite), None, tags, f"bench {reference} {suite}"
                    )
                )
    return list(steps.values())


def _add_bench(
    add: Callable[[Step], str],
    spec: AblationSpec,
    train: dict[str, Any],
    model_key: str,
    tags: dict[str, Any],
    suite: str,
) -> None:
    label = f"bench {train['variant']} {tags['budget']:g} min s{tags['seed']} {suite}"
    add(_bench_step(_bench_params(spec, train, suite), model_key, {**tags, "suite": suite}, label))


def _bench_params(spec: AblationSpec, model: dict[str, Any] | str, suite: str) -> dict[str, Any]:
    """A bench step's params: the model's train params (or "expert") on ``suite``."""
    return {
        "model": model,
        "suite": suite,
        "seed": spec.bench_seed,
        "episodes": spec.episodes,
        "record": spec.record_episodes,
    }


def _grid(spec: AblationSpec) -> list[tuple[Variant, float, int, float | None, float]]:
    rows: list[tuple[Variant, float, int, float | None, float]] = [
        (v, b, s, beta, noise)
        for v in spec.variants
        for b in spec.budgets
        for s in spec.seeds
        for beta in spec.refurbish
        for noise in spec.wp_noise
        if not (v == Variant.EGO and beta is not None)  # the ego variant has nothing to refurbish
    ]
    study = spec.noise_study
    if study is not None:
        for s in spec.seeds:
            for beta in (None, study.refurbish):
                row = (study.variant, study.budget, s, beta, study.wp_noise)
                if row not in rows:
                    rows.append(row)
    return rows


def _drive_params(cfg: CollectConfig) -> dict[str, Any]:
    d = cfg.drive
    return {"town": d.town, "minutes": d.minutes, "seed": d.seed, "traffic": str(d.traffic)}


# -- running ---------------------------------------------------------------------------------------
def is_done(step: Step) -> bool:
    if step.kind == StepKind.COLLECT:
        return (dataset_path(collect_config(step.params)) / "meta.json").is_file()
    if step.kind == StepKind.TRAIN:
        return stored_model(step.key) is not None  # the rule train() reuses a model by
    cfg = bench_config(step.params)
    trained = cfg.model in REFERENCES or stored_model(_train_key(step.params["model"])) is not None
    return trained and bench_done(cfg, int(step.params.get("record", 0)))


def run_step(kind: str, params: dict[str, Any], on_progress: Progress | None = None) -> dict[str, Any]:
    """Run one step here and return its JSON result (a reused artifact returns at once)."""
    from lbw.data.store import read_dataset
    from lbw.train.bc import train

    kind = StepKind(kind)
    if kind == StepKind.COLLECT:
        return collect(collect_config(params), on_progress=on_progress).summary()
    if kind == StepKind.TRAIN:
        if (stored := stored_model(_train_key(params))) is not None:
            return stored.summary()  # reused: no need to read the datasets
        data = read_dataset(dataset_path(collect_config(params["data"])))
        val = read_dataset(dataset_path(VALIDATION)) if params["validate"] else None
        return train(train_config(params), data, val=val, on_progress=on_progress).summary()
    result = bench(bench_config(params), record_first=int(params.get("record", 0)), on_progress=on_progress)
    return {**result.summary(), "episode_results": [r.to_json() for r in result.episodes]}


def stored_results(steps: list[Step]) -> dict[str, dict[str, Any]]:
    """Every step's result read from its stored artifact, nothing run; a ``ValueError`` names the
    steps that are not done."""
    missing = [s.label for s in steps if not is_done(s)]
    if missing:
        shown = ", ".join(missing[:5]) + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
        raise ValueError(f"{len(missing)} of {len(steps)} steps are not done ({shown})")
    return {s.key: run_step(str(s.kind), s.params) for s in steps}


def results_report(
    spec: AblationSpec,
    steps: list[Step],
    results: dict[str, dict[str, Any]],
    *,
    preset_name: str | None,
    commands: list[str],
) -> dict[str, Any]:
    """The JSON of a plan's results: the spec, the tables (with the reference rows and the paired
    comparisons), every model's validation figures, and the code versions that made the
    artifacts. Everything in it is read from the artifacts, so the same artifacts give the same
    bytes."""
    models = []
    for s in steps:
        if s.kind == StepKind.TRAIN and s.key in results:
            r = results[s.key]
            models.append(
                {
                    "step": s.label,
                    "key": s.key,
                    "val_l1": r.get("val_l1"),
                    "train_samples": r.get("train_samples"),
                }
            )
    made_by = sorted(
        {
            f"{c.get('commit') or c.get('package')}{' (dirty)' if c.get('dirty') else ''}"
            for r in results.values()
            if isinstance(c := r.get("code"), dict)
        }
    )
    return {
        "preset": preset_name,
        "spec": spec.model_dump(mode="json"),
        "commands": commands,
        **tables(bench_rows(steps, results)),
        "models": models,
        "steps": len(steps),
        "artifact_code": made_by,  # the checkouts that collected, trained and benchmarked
    }


def bench_rows(steps: list[Step], results: dict[str, dict[str, Any]]) -> list[tuple[dict, dict]]:
    """``(tags, result)`` of every bench step that has a result, in plan order: what
    :func:`lbw.tables.tables` is made of."""
    return [(s.tags, results[s.key]) for s in steps if s.kind == StepKind.BENCH and s.key in results]


_PRIORITY = {StepKind.COLLECT: 0, StepKind.TRAIN: 1, StepKind.BENCH: 2}


def _worker_init(threads: int) -> None:
    import torch

    torch.set_num_threads(threads)


def run_plan(
    steps: list[Step],
    *,
    workers: int = 2,
    on_step: Callable[[Step, str, dict[str, Any] | None], None] | None = None,
) -> dict[str, dict[str, Any]]:
    """Run ``steps`` in a pool of ``workers`` processes, each as soon as its dependencies are done.
    ``on_step(step, status, result)`` sees "started" and "done". Returns every step's result."""
    report = on_step or (lambda s, st, r: None)
    results: dict[str, dict[str, Any]] = {}
    waiting = list(steps)
    running: dict[Future, Step] = {}
    threads = max(1, (os.cpu_count() or 1) // workers)
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        workers, mp_context=spawn, initializer=_worker_init, initargs=(threads,)
    ) as pool:
        while waiting or running:
            ready = [s for s in waiting if all(d in results for d in s.deps)]
            ready.sort(key=lambda s: _PRIORITY[s.kind])  # trains first: they are the critical path
            for s in ready[: max(0, workers - len(running))]:
                waiting.remove(s)
                report(s, "started", None)
                running[pool.submit(run_step, str(s.kind), s.params)] = s
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for f in done:
                s = running.pop(f)
                results[s.key] = f.result()  # a failed step stops the plan with its error
                report(s, "done", results[s.key])
    return results
