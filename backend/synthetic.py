"""Synthetic rows at the scale of a long project, for load measurements: the dashboard's scale
test (``tests/web/test_dashboard_scale.py``) and ``benchmarks/service_load.py``. Nothing in the service
calls this; the rows are labelled ``scale-*`` so they are never mistaken for real runs.

:func:`model_meta` and :func:`dataset_meta` write ``meta.json`` files of the pipeline's shape
(``lbw.train.bc.train``, ``lbw.data.collect.collect``), also for the registry's tests."""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import insert
from sqlmodel import Session

from backend import crud, queue
from backend.db import init_db, make_engine, write_session
from backend.models import Ablation, BenchResult, Dataset, Episode, JobKind, JobStatus, Model
from lbw.tables import table_of

VARIANTS = ("ego", "lbw", "lbw-early", "lbw-late")
SUITES = ("nc-regular", "nc-dense", "ob", "nc-empty", "t3-ob")
BUDGETS = (1, 2, 5, 10, 15, 20, 30, 40, 50, 60)
FINISHED = (JobStatus.SUCCEEDED, JobStatus.FAILED, JobStatus.CANCELLED)


def dataset_meta(
    key: str, town: str = "Town01", minutes: float = 1.0, seed: int = 0, ego: int = 600, lbw: int = 1500
) -> dict[str, Any]:
    """A dataset's ``meta.json`` of the shape ``lbw.data.collect.collect`` writes."""
    return {
        "format": "lbw-dataset",
        "version": 3,
        "config": {"drive": {"town": town, "minutes": minutes, "seed": seed, "traffic": "dense"}},
        "key": key,
        "code": {"package": "0.1.0", "commit": "0" * 40, "dirty": False},
        "counts": {
            "frames": int(minutes * 600),
            "segments": 1,
            "detections": 8 * lbw,
            "ego_samples": ego,
            "lbw_samples": lbw,
            "lbw_per_ego": round(lbw / max(ego, 1), 4),
            "tracks_watched": max(1, lbw // 100),
        },
        "dropped": {"future_not_tracked": lbw // 3, "too_short": lbw // 10},
        "estimation": {
            "command_accuracy": 0.93,
            "speed_mae": 0.21,
            "waypoint_ade": 0.11,
            "waypoint_fde": 0.13,
            "pose_error": 0.07,
            "heading_error_deg": 0.54,
            "bev_iou_visible": 0.79,
            "bev_iou_occluded": 0.28,
            "bev_iou_samples": lbw,
        },
        "causes": {"lbw_brakes": 0.7, "lbw_hidden_true_cause_kind": {"vehicle": 1.0, "light": 0.0}},
        "wall_s": {"drive": 4.3, "extract": 0.24, "measure": 0.21, "total": 4.76},
        "data_bytes": 800 * (ego + lbw),
    }


def model_meta(
    key: str,
    dataset_key: str,
    variant: str = "lbw",
    seed: int = 0,
    minutes: float = 1.0,
    epochs: int = 5,
    val_dataset_key: str | None = "scale-val",
) -> dict[str, Any]:
    """A model's ``meta.json`` of the shape ``lbw.train.bc.train`` writes (validated when
    ``val_dataset_key`` is given)."""
    val = val_dataset_key is not None
    history = [
        {
            "epoch": e + 1,
            "train_l1": round(3.0 / (e + 1), 4),
            **({"val_l1": round(4.0 / (e + 1), 4)} if val else {}),
        }
        for e in range(epochs)
    ]
    return {
        "config": {
            "variant": variant,
            "seed": seed,
            "sample_budget": 4000,
            "refurbish": None,
            "wp_noise": 0.0,
        },
        "key": key,
        "code": {"package": "0.1.0", "commit": "0" * 40, "dirty": False},
        "dataset": {
            "key": dataset_key,
            "path": f"runs/datasets/{dataset_key}",
            "config": {"drive": {"town": "Town01", "minutes": minutes}},
        },
        "val_dataset": {"key": val_dataset_key, "path": f"runs/datasets/{val_dataset_key}"} if val else None,
        "model_config": {"fusion": "none" if variant == "ego" else "late", "waypoints": 5},
        "parameters": 233252,
        "device": "cpu",
        "train_samples": 900,
        "train_samples_by_source": {"ego": 275, "lbw": 625},
        "samples_per_epoch": 503,
        "epochs": epochs,
        "steps": 8 * epochs,
        "samples_per_s": 137.1,
        "history": history,
        "loss_curve": [round(3.0 / (k + 1), 4) for k in range(4 * epochs // 5)],
        "wall_s": 32.5,
        "val": {
            "l1": history[-1]["val_l1"],
            "ade": 1.2,
            "fde": 2.3,
            "samples": 300,
            "l1_per_command": {"0": 0.5, "1": 0.9, "2": 0.8, "3": 0.6},
        }
        if val
        else None,
        "refurbish": None,
    }


def write_meta(folder: Path, meta: dict[str, Any]) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / crud.META_FILE).write_text(json.dumps(meta, indent=2) + "\n")
    return folder


def seed_scale(
    url: str,
    results: int = 1000,
    jobs: int = 500,
    finished_only: bool = False,
    episodes: int = 50,
    models: int = 0,
    datasets: int = 0,
    runs_dir: Path | None = None,
) -> None:
    """``results`` bench results (4 variants x 10 budgets x 5 suites x 5 seeds) of ``episodes``
    episodes each (the same episode ids per suite, as real runs of one suite have) and ``jobs``
    jobs (10 ablations of ``jobs // 10`` steps) into the database at ``url``. The steps take every
    status, or with ``finished_only`` only finished ones, so a running service's workers find
    nothing of them to claim or recover. ``models`` (4 variants x 10 budgets x 5 seeds) and
    ``datasets`` (10 budgets x data seeds) rows as the workers record them, each bench result of a
    model naming its folder; with ``runs_dir``, their ``meta.json`` files there too."""
    engine = make_engine(url)
    init_db(engine)
    rng = np.random.default_rng(0)
    grid = itertools.product(VARIANTS, BUDGETS, SUITES, range(5))
    folders = Path(runs_dir) if runs_dir is not None else Path("runs")
    with write_session(engine) as session:
        model_keys = _registry(session, models, datasets, runs_dir)
        rows: list[dict] = []
        for i, (v, b, s, seed) in enumerate(itertools.islice(grid, results)):
            wins = int(rng.integers(0, episodes + 1))
            rate = wins / episodes
            result = BenchResult(
                key=f"scale-{i}",
                table=table_of({"variant": v, "suite": s}),
                variant=v,
                budget=float(b),
                seed=seed,
                suite=s,
                wp_noise=0.0,
                episodes=episodes,
                success_rate=rate,
                collision_rate=(1 - rate) / 2,
                timeout_rate=(1 - rate) / 2,
                route_completion=min(1.0, rate + 0.1),
                model=str(folders / "models" / model_keys[v, b, seed])
                if (v, b, seed) in model_keys
                else None,
            )
            session.add(result)
            session.flush()
            success = set(rng.permutation(episodes)[:wins].tolist())
            rows += [
                {
                    "result_id": result.id,
                    "episode": f"{s}-scale-r{k // 2:02d}-s{k % 2}",
                    "route": k // 2,
                    "traffic_seed": k % 2,
                    "outcome": "success" if k in success else ("collision", "timeout")[k % 2],
                    "collisions": {},
                    "collision_events": [],
                    "turn_deviation": {},
                    "extra": {},
                }
                for k in range(episodes)
            ]
        if rows:
            session.execute(insert(Episode), rows)
        statuses = list(FINISHED if finished_only else JobStatus)
        per = jobs // 10
        for a in range(10):
            parent = queue.enqueue(session, kind=JobKind.ABLATION, label=f"scale ablation {a}", params={})
            ablation = Ablation(name=f"scale {a}", spec={}, job_id=parent.id)
            session.add(ablation)
            session.flush()
            parent.ablation_id = ablation.id
            if finished_only:
                parent.status, parent.progress, parent.message = JobStatus.SUCCEEDED, 1.0, "done"
            else:
                parent.status, parent.progress = JobStatus.RUNNING, 0.5
                parent.message = f"{per // 2}/{per - 1} steps"
            for j in range(per - 1):
                kind = (JobKind.COLLECT, JobKind.TRAIN, JobKind.BENCH)[j % 3]
                job = queue.enqueue(
                    session,
                    kind=kind,
                    key=f"scale-{a}-{j}",
                    label=f"{kind} step {j}",
                    params={"j": j},
                    ablation_id=ablation.id,
                )
                job.status = statuses[(a + j) % len(statuses)]
                job.progress = 1.0 if job.status == JobStatus.SUCCEEDED else float(rng.random())
                job.message = f"step {j}: {job.status}"
    engine.dispose()


def _registry(
    session: Session, models: int, datasets: int, runs_dir: Path | None
) -> dict[tuple[str, int, int], str]:
    """``datasets`` dataset rows (budget ``j % 10``, data seed ``j // 10``) and ``models`` model
    rows (variant, budget, seed; each trained on its budget's dataset of data seed 0), with the
    ``summary.registry`` a worker records; the model keys by (variant, budget, seed)."""
    data_keys = {}
    for j in range(datasets):
        minutes, data_seed = float(BUDGETS[j % len(BUDGETS)]), j // len(BUDGETS)
        key = f"scale-d{j}"
        meta = dataset_meta(
            key, minutes=minutes, seed=data_seed, ego=int(60 * minutes), lbw=int(150 * minutes)
        )
        if runs_dir is not None:
            write_meta(runs_dir / "datasets" / key, meta)
        params = {"town": "Town01", "minutes": minutes, "seed": data_seed, "traffic": "dense"}
        counts = {k: meta["counts"][k] for k in ("ego_samples", "lbw_samples", "lbw_per_ego")}
        facts = crud.dataset_facts(params, meta)
        path = str((runs_dir or Path("runs")) / "datasets" / key)
        session.add(Dataset(key=key, path=path, summary={**counts, "registry": facts}))
        if data_seed == 0:
            data_keys[minutes] = key
    keys = {}
    grid = itertools.product(range(5), BUDGETS, VARIANTS)
    for i, (seed, b, v) in enumerate(itertools.islice(grid, models)):
        key = f"scale-m{i}"
        data_key = data_keys.get(float(b), f"scale-missing-{b}")
        meta = model_meta(key, data_key, variant=v, seed=seed, minutes=float(b))
        if runs_dir is not None:
            write_meta(runs_dir / "models" / key, meta)
        result = {k: meta[k] for k in ("train_samples", "epochs", "samples_per_s", "wall_s")}
        facts = crud.model_facts({"seed": seed, "data": {"minutes": float(b)}}, [], meta)
        path = str((runs_dir or Path("runs")) / "models" / key)
        summary = {"variant": v, **result, "val_l1": meta["val"]["l1"], "registry": facts}
        session.add(Model(key=key, variant=v, path=path, summary=summary))
        keys[v, b, seed] = key
    session.flush()
    return keys
