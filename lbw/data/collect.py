"""``collect(CollectConfig) -> CollectResult``: drive, extract samples, measure, store.

A collection is a pure function of its config: the folder is ``runs/datasets/<config hash>/`` and
a finished one is reused, never recomputed.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lbw.artifacts import code_version, config_dict, config_hash, runs_dir
from lbw.bev.render import BevConfig, BevRenderer
from lbw.code_versions import CODE_VERSIONS
from lbw.data.cause_metrics import cause_metrics
from lbw.data.drive import DriveConfig, drive
from lbw.data.samples import (
    EGO,
    LBW,
    PerceivedScenes,
    SampleConfig,
    bev_iou,
    estimation_metrics,
    extract_samples,
)
from lbw.data.store import VERSION, DatasetError, read_meta, write_dataset
from lbw.sim.town import load_town

Progress = Callable[[float, str], None]


@dataclass(frozen=True)
class CollectConfig:
    drive: DriveConfig = DriveConfig()
    samples: SampleConfig = SampleConfig()
    bev: BevConfig = field(default_factory=BevConfig)  # the grid the BEV IoU figures are measured on

    def key(self) -> str:
        return config_hash(self, salt=f"dataset-v{VERSION}-code{CODE_VERSIONS['dataset']}")


@dataclass(frozen=True)
class CollectResult:
    path: Path
    meta: dict[str, Any]
    reused: bool

    def summary(self) -> dict[str, Any]:
        m = self.meta
        return {
            "dataset": str(self.path),
            "ego_samples": m["counts"]["ego_samples"],
            "lbw_samples": m["counts"]["lbw_samples"],
            "lbw_per_ego": m["counts"]["lbw_per_ego"],
            "command_accuracy": m["estimation"]["command_accuracy"],
            "speed_mae": m["estimation"]["speed_mae"],
            "waypoint_ade": m["estimation"]["waypoint_ade"],
            # watched samples whose label brakes, and those with no perceived cause (lbw.data.hidden)
            "lbw_brakes": m["causes"]["lbw_brakes"],
            "lbw_hidden_cause": m["causes"]["lbw_hidden_cause"],
            "lbw_hidden_of_braking": m["causes"]["lbw_hidden_of_braking"],
            "lbw_hidden_true_cause": m["causes"]["lbw_hidden_true_cause"],
            "lbw_ahead_perceived": m["causes"]["lbw_ahead_perceived"],
            "wall_s": m["wall_s"]["total"],
            "code": m.get("code"),
            "bytes": m["data_bytes"],
            "reused": self.reused,
        }


def dataset_path(config: CollectConfig) -> Path:
    return runs_dir() / "datasets" / config.key()


def collect(config: CollectConfig, *, on_progress: Progress | None = None) -> CollectResult:
    path = dataset_path(config)
    if (path / "meta.json").is_file():
        try:
            return CollectResult(path, read_meta(path), reused=True)
        except DatasetError:
            pass  # an unreadable old folder is replaced below
    report = on_progress or (lambda f, m: None)
    t0 = time.perf_counter()
    town = load_town(config.drive.town)  # town errors surface before any work
    log, truth = drive(config.drive, lambda f, m: report(0.9 * f, m))
    t1 = time.perf_counter()
    report(0.9, "extracting samples")
    samples, drops = extract_samples(log, truth, town, config.samples)
    t2 = time.perf_counter()
    report(0.95, "measuring estimates")
    estimation = estimation_metrics(samples)
    estimation |= bev_iou(samples, PerceivedScenes(log), truth, BevRenderer(town, config.bev))
    t3 = time.perf_counter()
    n_ego, n_lbw = int((samples.source == EGO).sum()), int((samples.source == LBW).sum())
    meta: dict[str, Any] = {
        "config": config_dict(config),
        "key": config.key(),
        "code": code_version(),
        "counts": {
            "frames": log.frames,
            "segments": int(log.segment.max()) + 1,
            "detections": len(log.det_xy),
            "ego_samples": n_ego,
            "lbw_samples": n_lbw,
            "lbw_per_ego": round(n_lbw / max(n_ego, 1), 4),
            "tracks_watched": int(len(np.unique(samples.track[samples.source == LBW]))),
        },
        "dropped": dict(sorted(drops.items())),
        "estimation": {k: (round(v, 5) if isinstance(v, float) else v) for k, v in estimation.items()},
        "causes": {
            **cause_metrics(samples, config.samples.causes),
            "config": config_dict(config.samples.causes),  # the definitions' constants
        },
        "wall_s": {
            "drive": round(t1 - t0, 2),
            "extract": round(t2 - t1, 2),
            "measure": round(t3 - t2, 2),
            "total": round(time.perf_counter() - t0, 2),
        },
    }
    write_dataset(path, meta, log, samples)
    report(1.0, "done")
    return CollectResult(path, read_meta(path), reused=False)
