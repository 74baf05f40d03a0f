"""Ablation plans (docs/design.md section 4): a spec expands into a DAG of collect -> train -> bench.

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

import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field, replace
from functools import cached_property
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
from lbw.steps import (
    EXPERT,
    ORACLE,
    REFERENCES,
    VALIDATION_STEP,
    BenchStep,
    CollectStep,
    PipelineStep,
    StepKind,
    TrainStep,
    frozen,
    run_step,
    step_from_dict,
)
from lbw.tables import markdown, paper_cells, tables
from lbw.train.bc import Variant

Progress = Callable[[float, str], None]
__all__ = [  # the spec's and the steps' names too, as the CLI and the service use them from here
    "DATA_SEED",
    "EXPERT",
    "ORACLE",
    "REFERENCES",
    "TOWN02_SUITES",
    "TOWN03_SUITES",
    "TRAIN_OVERRIDES",
    "AblationSpec",
    "BenchStep",
    "CollectStep",
    "NoiseStudy",
    "PRESETS",
    "TrainStep",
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
    "step_from_dict",
    "tables",
]


@dataclass(frozen=True)
class Step:
    """One node of a plan: its typed step config, the keys of the steps it waits for, a label for
    people and the results cell a bench belongs to."""

    config: PipelineStep
    deps: tuple[str, ...] = ()
    label: str = ""
    tags: dict[str, Any] = field(default_factory=dict)  # what a bench result is a cell of

    @cached_property
    def key(self) -> str:
        """The config's content hash; the artifact folder of collect and train steps."""
        return self.config.key()

    @property
    def kind(self) -> StepKind:
        return self.config.kind

    @property
    def params(self) -> dict[str, Any]:
        """The JSON a job row stores: ``step_from_dict(kind, params)`` is the config again."""
        return self.config.to_dict()


# -- expansion -------------------------------------------------------------------------------------
class PlanTooLarge(ValueError):
    """A spec expands into more steps than the caller allows (:func:`expand`'s ``max_steps``)."""


def expand(spec: AblationSpec, max_steps: int | None = None) -> list[Step]:
    """The plan's steps in dependency order, each once. Town02 suites bench the Town01 models;
    Town03 suites bench each variant fine-tuned on the adaptation data from its model of the
    largest budget (Table 2), and each noisy or refurbished model fine-tuned the same way (Table
    3's Town03 half: the refurbished model's Town03 LbW labels are refurbished by the ego model
    fine-tuned on the same data). With ``max_steps``, a plan of more steps is refused
    (:class:`PlanTooLarge`) as soon as its step ``max_steps + 1`` is made: the largest spec the
    schema allows would expand into millions of steps, minutes of work, before a later refusal."""
    steps: dict[str, Step] = {}

    def add(step: Step) -> str:
        if step.key not in steps:
            if max_steps is not None and len(steps) >= max_steps:
                raise PlanTooLarge(
                    f"it expands into more than {max_steps} steps; one ablation may have {max_steps}"
                )
            steps[step.key] = step
        return step.key

    val = VALIDATION_STEP if spec.validate_models else None
    val_key = add(Step(val, (), "collect validation")) if val else None
    town02 = [s for s in spec.suites if s not in TOWN03_SUITES]
    town03 = [s for s in spec.suites if s in TOWN03_SUITES]
    adapt = CollectStep("Town03", spec.adaptation_minutes, spec.data_seed, spec.traffic, held_out=True)
    for variant, budget, seed, beta, noise in _grid(spec):
        data = CollectStep(spec.town, budget, spec.data_seed, spec.traffic)
        data_key = add(Step(data, (), f"collect {spec.town} {budget:g} min"))
        base = TrainStep(
            data, Variant.EGO, seed, sample_budget=spec.sample_budget, val=val, options=frozen(spec.train)
        )
        deps = tuple(k for k in (data_key, val_key) if k)
        ego_key = None
        if beta is not None:  # refurbishment reuses the ego model of the same data and seed
            ego_key = add(_train_step(base, deps))
            deps += (ego_key,)
        train = replace(base, variant=variant, refurbish=beta, wp_noise=noise)
        model_key = add(_train_step(train, deps))
        plain = beta is None and noise == 0
        tags = {"variant": str(variant), "budget": budget, "seed": seed, "refurbish": beta, "wp_noise": noise}
        for suite in town02:
            add(
                _model_bench(
                    spec, train, model_key, {**tags, "table": "table1" if plain else "table3"}, suite
                )
            )
        if town03 and (budget == max(spec.budgets) or not plain):
            label = f"collect Town03 {spec.adaptation_minutes:g} min adaptation"
            adapt_key = add(Step(adapt, (), label))

            town03_deps = tuple(k for k in (adapt_key, val_key) if k)
            tuned_deps: tuple[str, ...] = (*town03_deps, model_key)
            if ego_key is not None:  # relabelled by the ego model fine-tuned on the same Town03 data
                tuned_ego = _adapted(base, adapt, spec)
                tuned_deps += (add(_train_step(tuned_ego, (*town03_deps, ego_key))),)
            tuned = _adapted(train, adapt, spec)
            tuned_key = add(_train_step(tuned, tuned_deps))
            for suite in town03:
                table = "table2" if plain else "table3"
                add(_model_bench(spec, tuned, tuned_key, {**tags, "table": table}, suite))
    for reference, wanted in ((EXPERT, spec.expert), (ORACLE, spec.oracle)):
        if wanted:
            for suite in spec.suites:
                tags = {"variant": reference, "suite": suite, "table": reference}
                add(Step(_bench(spec, reference, suite), (), f"bench {reference} {suite}", tags))
    return list(steps.values())


def _adapted(model: TrainStep, adapt: CollectStep, spec: AblationSpec) -> TrainStep:
    """``model`` fine-tuned on the Town03 adaptation data."""
    return replace(model, data=adapt, init=model, sample_budget=spec.adaptation_samples)


def _train_step(train: TrainStep, deps: tuple[str, ...]) -> Step:
    return Step(train, deps, train.label())


def _model_bench(
    spec: AblationSpec, train: TrainStep, model_key: str, tags: dict[str, Any], suite: str
) -> Step:
    label = f"bench {train.variant} {tags['budget']:g} min s{tags['seed']} {suite}"
    return Step(_bench(spec, train, suite), (model_key,), label, {**tags, "suite": suite})


def _bench(spec: AblationSpec, model: TrainStep | str, suite: str) -> BenchStep:
    """A bench of ``model`` (a train step, "expert" or "oracle") on ``suite``, with the spec's
    controller settings (the expert drives without the controller)."""
    controller = frozen(spec.controller) if model != EXPERT else ()
    return BenchStep(model, suite, spec.bench_seed, spec.episodes, spec.record_episodes, controller)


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


# -- running ---------------------------------------------------------------------------------------
def is_done(step: Step) -> bool:
    return step.config.is_done()


def stored_results(steps: list[Step]) -> dict[str, dict[str, Any]]:
    """Every step's result read from its stored artifact, nothing run; a ``ValueError`` names the
    steps that are not done."""
    missing = [s.label for s in steps if not is_done(s)]
    if missing:
        shown = ", ".join(missing[:5]) + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
        raise ValueError(f"{len(missing)} of {len(steps)} steps are not done ({shown})")
    return {s.key: s.config.run() for s in steps}


def results_report(
    spec: AblationSpec,
    steps: list[Step],
    results: dict[str, dict[str, Any]],
    *,
    preset_name: str | None,
    commands: list[str],
) -> dict[str, Any]:
    """The JSON of a plan's results: the spec, the tables (with the reference rows and the paired
    comparisons), the paper's numbers for the cells it has (``paper``, :func:`lbw.tables.paper_cells`),
    every model's validation figures, and the code versions that made the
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
    cells = tables(bench_rows(steps, results))
    return {
        "preset": preset_name,
        "spec": spec.model_dump(mode="json"),
        "commands": commands,
        **cells,
        "paper": paper_cells(cells),  # the paper's numbers beside the cells it has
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
