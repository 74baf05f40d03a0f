"""The training curve a job shows (backend.curves): what passes the throttle, how stages merge,
and what a damaged curve file or a reused model answers."""

from __future__ import annotations

import json

from backend import curves
from backend.curves import job_curve, merge_stage, throttled_curve, write_curve
from backend.models import Job, JobKind, JobStatus


def _report(stage: str = "model", points: int = 1, rows: int = 0) -> dict:
    history = [{"epoch": i + 1, "train_l1": 1.0} for i in range(rows)]
    return {"stage": stage, "loss_curve": [1.0] * points, "loss_curve_every": 10, "history": history}


def test_the_throttle_holds_back_points_but_never_an_epoch_row_or_a_stage(monkeypatch) -> None:
    clock = [100.0]
    monkeypatch.setattr(curves.time, "monotonic", lambda: clock[0])
    sent: list[dict] = []
    on_curve = throttled_curve(sent.append)
    on_curve(_report(points=1))  # the first goes
    on_curve(_report(points=2))  # held back: the same epoch, 0 s later
    on_curve(_report(points=3, rows=1))  # an epoch row: goes at once
    on_curve(_report("ego model", points=1, rows=1))  # another stage: goes
    clock[0] += curves.CURVE_EVERY_S
    on_curve(_report("ego model", points=2, rows=1))  # a second later: goes
    assert [(r["stage"], len(r["loss_curve"])) for r in sent] == [
        ("model", 1),
        ("model", 3),
        ("ego model", 1),
        ("ego model", 2),
    ]


def test_a_stage_is_replaced_by_its_next_report_and_new_stages_follow() -> None:
    stages = merge_stage([], _report("ego model", 1))
    stages = merge_stage(stages, _report("ego model", 2))
    stages = merge_stage(stages, _report("model", 1))
    assert [(s["stage"], len(s["loss_curve"])) for s in stages] == [("ego model", 2), ("model", 1)]


def test_the_curve_file_a_damaged_one_and_a_reused_model(tmp_path) -> None:
    job = Job(id=7, kind=JobKind.TRAIN, key="k", label="train", status=JobStatus.RUNNING)
    assert job_curve(job, tmp_path).stages == [] and job_curve(job, tmp_path).live
    write_curve(tmp_path, 7, [_report(points=4, rows=2)])
    (stage,) = job_curve(job, tmp_path).stages
    assert stage.loss_curve == [1.0] * 4 and [r.epoch for r in stage.history] == [1, 2]
    curves.curve_path(tmp_path, 7).write_text("{half a fi")
    assert job_curve(job, tmp_path).stages == []  # shown as no curve, not as an error
    curves.curve_path(tmp_path, 7).unlink()
    model = tmp_path / "models" / "abc"
    model.mkdir(parents=True)
    meta = {"loss_curve": [0.9, 0.5], "history": [{"epoch": 1, "train_l1": 0.7}], "epochs": 1, "steps": 20}
    (model / "meta.json").write_text(json.dumps(meta))
    done = Job(
        id=7,
        kind=JobKind.TRAIN,
        key="k",
        label="train",
        status=JobStatus.SUCCEEDED,
        result={"model": str(model / "model.pt")},
    )
    (stage,) = job_curve(done, tmp_path).stages  # reused: nothing reported, the meta has it
    assert stage.loss_curve == [0.9, 0.5] and stage.steps_total == 20 and not job_curve(done, tmp_path).live
