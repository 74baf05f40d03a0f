"""The typed pipeline steps: a job row's JSON is the step again, the CLI names its data as a plan
would, malformed rows and bad combinations are refused with a reason."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import pytest
from tiny_spec import TINY

from lbw.cli_common import dataset_step
from lbw.pipeline import PRESETS, AblationSpec, StepKind, expand
from lbw.steps import (
    VALIDATION_STEP,
    BenchStep,
    CollectStep,
    DatasetFolder,
    TrainStep,
    run_step,
    step_from_dict,
)
from lbw.train.bc import VALIDATION, Variant, model_key_for

MIXED = AblationSpec(
    variants=["ego", "lbw"],
    budgets=[0.1, 2],
    refurbish=[None, 0.5],
    wp_noise=[0.0, 1.0],
    suites=["nc-empty", "t3-nc-regular"],
    train={"epochs": 2, "speed_input": True},
    controller={"lookahead_min": 3.0},
    expert=True,
    oracle=True,
)


@pytest.mark.parametrize("spec", [*PRESETS.values(), MIXED], ids=[*PRESETS, "mixed"])
def test_a_job_rows_json_is_the_step_again(spec) -> None:
    for step in expand(spec):
        again = step_from_dict(str(step.kind), json.loads(json.dumps(step.params)))
        assert again == step.config and again.key() == step.key, step.label


def test_a_plans_steps_are_typed_all_the_way_down() -> None:
    steps = expand(MIXED)
    tuned = next(s.config for s in steps if s.kind == StepKind.TRAIN and s.config.init is not None)
    assert isinstance(tuned.init, TrainStep) and tuned.init.data.town == "Town01"
    assert tuned.data == CollectStep(
        "Town03", MIXED.adaptation_minutes, MIXED.data_seed, "dense", held_out=True
    )
    assert tuned.train_config().init == tuned.init.key()  # fine-tuning names its start by key
    model_bench = next(s for s in steps if s.kind == StepKind.BENCH and s.deps)
    assert model_bench.config.model.key() == model_bench.deps[0]
    assert model_bench.config.bench_config().controller.lookahead_min == 3.0
    expert = next(s.config for s in steps if s.tags.get("variant") == "expert")
    assert expert.controller == () and expert.bench_config().controller is None


def test_the_validation_step_is_the_validation_collection() -> None:
    assert VALIDATION_STEP.collect_config() == VALIDATION and VALIDATION_STEP.key() == VALIDATION.key()
    plain = TrainStep(CollectStep("Town01", 1), Variant.EGO)
    assert plain.to_dict()["validate"] is True and TrainStep.from_dict(plain.to_dict()) == plain
    none = TrainStep(CollectStep("Town01", 1), Variant.EGO, val=None)
    assert none.to_dict()["validate"] is False and TrainStep.from_dict(none.to_dict()).val is None
    other = TrainStep(CollectStep("Town01", 1), Variant.EGO, val=DatasetFolder("/somewhere"))
    assert TrainStep.from_dict(json.loads(json.dumps(other.to_dict()))) == other


@pytest.mark.parametrize(
    ("kind", "params", "message"),
    [
        ("collect", {"town": "Town01"}, "not a valid 'collect' step: KeyError 'minutes'"),
        ("collect", {"town": "Town01", "minutes": 1, "seed": 0, "traffic": "rush"}, "'rush' is not a valid"),
        ("train", {"data": {"town": "Town01", "minutes": 1, "seed": 0, "traffic": "dense"}}, "'variant'"),
        ("bench", {"model": "expert", "suite": "nc-empty", "seed": 0, "controller": {"x": 1}}, "expert"),
        ("explode", {}, "not a valid 'explode' step"),
    ],
)
def test_a_malformed_job_row_is_refused_with_its_reason(kind, params, message) -> None:
    with pytest.raises(ValueError, match=message):
        step_from_dict(kind, params)


def test_a_bench_steps_controller_is_validated_and_the_expert_has_none() -> None:
    with pytest.raises(ValueError, match="without the waypoint controller"):
        BenchStep("expert", "nc-empty", controller=(("lookahead_min", 3.0),))
    with pytest.raises(ValueError, match="unknown controller field"):
        BenchStep("oracle", "nc-empty", controller=(("lookahead", 3.0),)).bench_config()


def test_the_cli_names_a_dataset_as_the_plan_does_and_a_copy_by_its_folder(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("LBW_RUNS_DIR", str(tmp_path / "runs"))
    plan = expand(AblationSpec.model_validate(TINY))
    collect = next(s for s in plan if s.kind == StepKind.COLLECT)
    run_step(str(collect.kind), collect.params)
    assert dataset_step(collect.key) == collect.config  # by key under runs/datasets
    assert dataset_step(str(collect.config.path())) == collect.config  # by its folder
    copy = tmp_path / "elsewhere"
    shutil.copytree(collect.config.path(), copy)
    moved = dataset_step(str(copy))
    assert moved == DatasetFolder(str(copy)) and moved.key() == collect.key and moved.is_done()
    train = next(s.config for s in plan if s.kind == StepKind.TRAIN)
    on_copy = replace(train, data=moved)
    assert on_copy.key() == train.key() == model_key_for(train.train_config(), collect.key, None)
    summary = on_copy.run()  # trains from the copy into the plan's model folder
    assert Path(summary["model"]).parent.name == train.key() and not summary["reused"]
    assert train.is_done() and run_step("train", train.to_dict())["reused"]
