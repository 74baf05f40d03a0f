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
import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field, replace
from typing import Any

from lbw.ablation import (
    DATA_SEED,
    PRESETS,
    TOWN02_SUITES,
    TOWN03_SUITES,
    TRAIN_OVERRIDES,
    AblationSpec,
    NoiseStudy,
    apply_train_overrides,
    controller_config,
    preset,
)
from lbw.artifacts import config_hash
from lbw.bench.runner import BenchConfig, bench
from lbw.bench.runner import is_done as bench_done
from lbw.data.collect import CollectConfig, collect, dataset_path
from lbw.data.drive import DriveConfig
from lbw.sim.world_types import Traffic
from lbw.tables import markdown, tables
from lbw.train.bc import VALIDATION, TrainConfig, Variant, model_dir, model_key_for, stored_model

Progress = Callable[[float, str], None]
EXPERT = "expert"
ORACLE = "oracle"
REFERENCES = (EXPERT, ORACLE)  # benches without a model: the reference rows
__all__ = [  # the spec's names too (lbw.ablation), as the CLI and the service use them from here
    "DATA_SEED",
    "TOWN02_SUITES",
    "TOWN03_SUITES",
    "TRAIN_OVERRIDES",
    "AblationSpec",
    "NoiseStudy",
    "PRESETS",
    "apply_train_overrides",
    "bench_rows",
    "controller_config",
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


class StepKind(enum.StrEnum):
    COLLECT = "collect"
    TRAIN = "train"
    BENCH = "bench"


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
    controller = controller_config(p["controller"]) if p.get("controller") else None
    return BenchConfig(
        model=model, suite=p["suite"], seed=int(p["seed"]), episodes=p.get("episodes"), controller=controller
    )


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
    """A bench step's params: the model's train params (or "expert") on ``suite``, and the
    controller's settings when the spec changes them (the expert drives without it)."""
    params = {
        "model": model,
        "suite": suite,
        "seed": spec.bench_seed,
        "episodes": spec.episodes,
        "record": spec.record_episodes,
    }
    if spec.controller and model != EXPERT:  # only then: the keys of other plans stay what they were
        params["controller"] = dict(spec.controller)
    return params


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
