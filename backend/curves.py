"""A training job's curve while it runs, and after: ``GET /api/jobs/{id}/curve``.

The job's process reports the curve as it grows (:func:`lbw.train.bc.train`'s ``on_curve``)
through its executor (the local executor's pipe, Ray's progress board); the worker writes the
latest one beside the job's log, ``<logs>/<id>.curve.json``, at each heartbeat it changed. So
the curve outlives the worker and the job: a finished train job keeps the curve it showed, and
one whose model was reused (nothing trained) is answered from the model's ``meta.json``.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from backend.models import Job, JobKind, JobStatus
from lbw.train.bc import CURVE_EVERY

CURVE_SUFFIX = ".curve.json"
CURVE_EVERY_S = 1.0
"""A job's process passes on at most one curve report this often [s] (a new epoch row always)."""


class CurveEpoch(BaseModel):
    epoch: int
    train_l1: float | None = None
    val_l1: float | None = None


class CurveStage(BaseModel):
    """One training run's curve: ``"model"``, or a refurbished model's ``"ego model"`` first."""

    stage: str
    loss_curve: list[float]
    """Mean training loss [m] of each ``loss_curve_every`` optimiser steps."""
    loss_curve_every: int
    history: list[CurveEpoch]
    epochs: int | None = None
    steps_total: int | None = None


class JobCurve(BaseModel):
    job_id: int
    status: JobStatus
    live: bool
    """The job runs: the curve may grow (poll again)."""
    stages: list[CurveStage]
    """Empty for a job that trains nothing (collect, bench) or has not reported yet."""


def curve_path(logs_dir: Path, job_id: int) -> Path:
    return logs_dir / f"{job_id}{CURVE_SUFFIX}"


def write_curve(logs_dir: Path, job_id: int, stages: list[dict[str, Any]]) -> None:
    """Replace the job's curve file in one step (a reader never sees half of it)."""
    path = curve_path(logs_dir, job_id)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(stages))
    tmp.replace(path)


def merge_stage(stages: list[dict[str, Any]], report: dict[str, Any]) -> list[dict[str, Any]]:
    """``stages`` with ``report`` replacing the stage of its name (or added after the others)."""
    name = report.get("stage")
    if any(s.get("stage") == name for s in stages):
        return [report if s.get("stage") == name else s for s in stages]
    return [*stages, report]


def throttled_curve(send: Callable[[dict[str, Any]], None]) -> Callable[[dict[str, Any]], None]:
    """``on_curve`` that passes a report on at most every :data:`CURVE_EVERY_S`, but always when
    it brings a new epoch row or a new stage (an epoch's validation L1 is never held back, and
    the last report of a training, at its last epoch's end, always goes)."""
    last_t: list[float] = [0.0]
    last_key: list[tuple[Any, int] | None] = [None]

    def on_curve(report: dict[str, Any]) -> None:
        now, key = time.monotonic(), (report.get("stage"), len(report.get("history", ())))
        if now - last_t[0] >= CURVE_EVERY_S or key != last_key[0]:
            last_t[0], last_key[0] = now, key
            send(report)

    return on_curve


def job_curve(job: Job, logs_dir: Path) -> JobCurve:
    """What the job showed of its training: its curve file, else (a train job that succeeded
    without one: the model was already there) its model's ``meta.json``."""
    assert job.id is not None
    stages = _read_stages(curve_path(logs_dir, job.id))
    if stages is None and job.kind == JobKind.TRAIN and job.status == JobStatus.SUCCEEDED:
        stages = _model_stages(job.result or {})
    return JobCurve(
        job_id=job.id, status=job.status, live=job.status == JobStatus.RUNNING, stages=stages or []
    )


def _read_stages(path: Path) -> list[CurveStage] | None:
    try:
        data = json.loads(path.read_text())
        return [CurveStage.model_validate(s) for s in data]
    except FileNotFoundError:
        return None
    except (OSError, ValueError, TypeError, ValidationError):
        return None  # a damaged file shows no curve rather than an error


def _model_stages(result: dict[str, Any]) -> list[CurveStage] | None:
    model = result.get("model")
    if not isinstance(model, str):
        return None
    meta_file = Path(model).parent / "meta.json" if model.endswith(".pt") else Path(model) / "meta.json"
    try:
        meta = json.loads(meta_file.read_text())
        return [
            CurveStage(
                stage="model",
                loss_curve=meta.get("loss_curve") or [],
                loss_curve_every=CURVE_EVERY,
                history=[CurveEpoch.model_validate(r) for r in meta.get("history") or []],
                epochs=meta.get("epochs"),
                steps_total=meta.get("steps"),
            )
        ]
    except (OSError, ValueError, TypeError, ValidationError):
        return None
