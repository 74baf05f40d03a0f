"""Waypoint behaviour cloning and the LbW recipe: ``train(cfg, data, *, ...) -> TrainResult``.

Variants (docs/protocol.md Table 1): ``ego`` learns from the ego's samples only; ``lbw`` adds the
watched vehicles' samples; ``lbw-early`` and ``lbw-late`` also see the visibility map (early or
late fusion). The loss is L1 over the K waypoints of the commanded head. For watched vehicles
``watched_loss = min-over-commands`` uses LAV's alternative instead: the smallest L1 over the four
heads, ignoring the inferred command.

Refurbishment (the paper's three steps), on with ``refurbish = beta``: (1) train the ego-only
model on the same data with the same seed (reused when already trained); (2) relabel every LbW
sample as ``beta * observed + (1 - beta) * ego_model(estimated state)``; (3) train the variant
from scratch on the ego samples plus the relabelled LbW samples. ``wp_noise`` adds Gaussian noise
[m] to the observed LbW labels first (the paper's Table 3).

A model is a pure function of (config, dataset, validation dataset): it lives in
``runs/models/<hash>/`` (``model.pt`` + ``meta.json``) and a finished one is reused.
"""

from __future__ import annotations

import enum
import json
import math
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lbw.artifacts import OMIT_DEFAULT, code_version, config_dict, config_hash, runs_dir
from lbw.bev.render import BevConfig
from lbw.code_versions import CODE_VERSIONS
from lbw.data.collect import CollectConfig
from lbw.data.drive import DriveConfig
from lbw.data.samples import EGO, LBW
from lbw.data.store import StoredDataset
from lbw.data.torch_dataset import AugmentConfig, BevDataset, Source
from lbw.model.checkpoint import MODEL_FILE, load_checkpoint, save_checkpoint
from lbw.model.waypoint_net import Fusion, ModelConfig, WaypointNet, parameter_count, select_command
from lbw.perception.ego import EgoPerception
from lbw.sim.world_types import Traffic
from lbw.train.refurbish import refurbish

Progress = Callable[[float, str], None]
CurveReport = Callable[[dict[str, Any]], None]  # the training curve so far (_curve_so_far)
CURVE_EVERY = 10  # [steps] a point of the loss curve: the mean loss of this many steps
# the held-out validation collection: ego samples of 5 minutes of the training town (Town01) in
# dense traffic, as the training data, under another data seed (docs/protocol.md: no design choice may
# read the test towns; the validation drive was on Town02 before)
VALIDATION = CollectConfig(drive=DriveConfig(town="Town01", minutes=5.0, seed=100, traffic=Traffic.DENSE))


class Variant(enum.StrEnum):
    EGO = "ego"
    LBW = "lbw"
    LBW_EARLY = "lbw-early"
    LBW_LATE = "lbw-late"

    @property
    def source(self) -> Source:
        return Source.EGO if self == Variant.EGO else Source.BOTH

    @property
    def fusion(self) -> Fusion:
        return {Variant.LBW_EARLY: Fusion.EARLY, Variant.LBW_LATE: Fusion.LATE}.get(self, Fusion.NONE)


class WatchedLoss(enum.StrEnum):
    INFERRED = "inferred"  # LbW: the head of the command inferred from the track
    MIN_OVER_COMMANDS = "min-over-commands"  # LAV: the best of the four heads


def _widths(name: str, value: Any) -> tuple[int, ...]:
    """Four positive channel counts as a tuple (a JSON list or a tuple given)."""
    try:
        widths = tuple(value)
    except TypeError:
        widths = ()
    if len(widths) != 4 or not all(isinstance(w, int) and not isinstance(w, bool) and w >= 1 for w in widths):
        raise ValueError(f"{name} must be 4 channel counts >= 1 (strides 2, 4, 8, 16), got {value!r}")
    return widths


@dataclass(frozen=True)
class TrainConfig:
    variant: Variant = Variant.LBW
    seed: int = 0
    epochs: int | None = None  # None: as many as it takes to see ``sample_budget`` samples
    sample_budget: int = 150_000  # samples drawn in training when ``epochs`` is None
    batch_size: int = 64
    lr: float = 1e-3  # Adam
    lr_final: float = 0.1  # cosine decay to this fraction of ``lr``
    refurbish: float | None = None  # beta; None = labels as observed
    wp_noise: float = 0.0  # [m] Gaussian noise on the LbW labels
    watched_loss: WatchedLoss = WatchedLoss.INFERRED
    # ModelConfig.speed_input: off. With it, LbW models freeze at rest on Town01's dev routes (30 %
    # time-outs on dev-nc-regular; the watched cars' standing labels); ego models gain within
    # noise (docs/policy.md, benchmarks/speed_input.py)
    speed_input: bool = False
    # [m of waypoint L1 per m/s] weight of the speed head's L1 (CILRS's auxiliary task); > 0 adds the head
    speed_loss: float = field(default=0.0, metadata=OMIT_DEFAULT)
    # probability that a training sample's speed input reads 0 (the network must also drive from the BEV)
    speed_dropout: float = field(default=0.0, metadata=OMIT_DEFAULT)
    keep_stopped: float = 0.2  # fraction of standing-and-staying samples drawn per epoch
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    # fine-tuning: the key of the model (runs/models/<key>) whose weights training starts from
    init: str | None = field(default=None, metadata=OMIT_DEFAULT)
    # CPU threads torch trains with. The model depends on them (parallel sums add in another
    # order: one epoch on 1 and on 2 threads ends up to 1.1 apart in some weight), so they are part
    # of the key, and training sets them whatever its process had; 1 is what an ablation's
    # workers have on 2 cores
    threads: int = field(default=1, metadata=OMIT_DEFAULT)
    # the torch device it trains on ("cpu", "cuda", "cuda:1"; "auto" is resolved before a config
    # is made, by :func:`resolve_device`). A model trained on a GPU differs from the CPU one (other
    # kernels, other sums), so the device is part of the key: a CUDA model never lands under the
    # key of the CPU model of the same config
    device: str = field(default="cpu", metadata=OMIT_DEFAULT)
    # channels of the network's backbone at strides 2, 4, 8, 16, and of late fusion's own
    # visibility backbone (ModelConfig). Narrower networks train and run faster
    # (benchmarks/model_speed.py --candidate) and are other models: in the key unless the defaults
    # (typed any length, so that a wrong count gets __post_init__'s message, not the validator's)
    widths: tuple[int, ...] = field(default=ModelConfig.widths, metadata=OMIT_DEFAULT)
    visibility_widths: tuple[int, ...] = field(default=ModelConfig.visibility_widths, metadata=OMIT_DEFAULT)

    def __post_init__(self) -> None:
        for name in ("widths", "visibility_widths"):
            object.__setattr__(self, name, _widths(name, getattr(self, name)))
        if self.variant != Variant.LBW_LATE:  # only late fusion has that backbone: the same model
            object.__setattr__(self, "visibility_widths", ModelConfig.visibility_widths)
        if self.refurbish is not None and not 0.0 <= self.refurbish <= 1.0:
            raise ValueError(f"refurbish beta must be in [0, 1], got {self.refurbish}")
        if self.refurbish is not None and self.variant == Variant.EGO:
            raise ValueError("refurbishment relabels LbW samples; the ego variant has none")
        if self.wp_noise < 0:
            raise ValueError(f"wp_noise must be >= 0 m, got {self.wp_noise}")
        if not 0.0 < self.keep_stopped <= 1.0:
            raise ValueError(f"keep_stopped must be in (0, 1], got {self.keep_stopped}")
        if self.epochs is not None and self.epochs < 1:
            raise ValueError(f"epochs must be >= 1, got {self.epochs}")
        if not (math.isfinite(self.speed_loss) and self.speed_loss >= 0):
            raise ValueError(f"speed_loss must be >= 0, got {self.speed_loss}")
        if not 0.0 <= self.speed_dropout < 1.0:
            raise ValueError(f"speed_dropout must be in [0, 1), got {self.speed_dropout}")
        if (self.speed_loss > 0 or self.speed_dropout > 0) and not self.speed_input:
            raise ValueError("speed_loss and speed_dropout act on the speed input: set speed_input too")
        if self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {self.threads}")
        _check_device(self.device)

    def model_config(self, bev: BevConfig) -> ModelConfig:
        return ModelConfig.for_bev(
            bev,
            fusion=self.variant.fusion,
            speed_input=self.speed_input,
            speed_head=self.speed_loss > 0,
            widths=self.widths,
            visibility_widths=self.visibility_widths,
        )

    def ego_stage(self, init: str | None = None) -> TrainConfig:
        """Step 1 of refurbishment: the ego-only model on the same data and seed. A fine-tuned
        refurbished model's ego stage is fine-tuned too, from ``init``: the ego model that
        refurbished the model it starts from (:func:`ego_stage_init`)."""
        return replace(
            self,
            variant=Variant.EGO,
            refurbish=None,
            wp_noise=0.0,
            watched_loss=WatchedLoss.INFERRED,
            init=init,
        )


@dataclass(frozen=True)
class TrainResult:
    path: Path  # the model folder
    meta: dict[str, Any]
    reused: bool

    @property
    def checkpoint(self) -> Path:
        return self.path / MODEL_FILE

    def summary(self) -> dict[str, Any]:
        m = self.meta
        return {
            "model": str(self.checkpoint),
            "variant": m["config"]["variant"],
            "train_samples": m["train_samples"],
            # a sample budget is rounded up to whole epochs: say what was asked and what was drawn
            "samples_requested": None if m["config"].get("epochs") else m["config"].get("sample_budget"),
            "samples_trained": m["epochs"] * m["samples_per_epoch"],
            "epochs": m["epochs"],
            "samples_per_s": m["samples_per_s"],
            "wall_s": m["wall_s"],
            "val_l1": m["val"]["l1"] if m["val"] else None,
            "code": m.get("code"),
            "reused": self.reused,
        }


def resolve_device(device: str) -> str:
    """A training config's ``device`` for a user's choice: "auto" is "cuda" where this machine has
    a CUDA device, else "cpu"; any other choice as given."""
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    return device


def _check_device(device: str) -> None:
    if device == "auto":
        raise ValueError('device "auto" is resolved before training (resolve_device): give cpu or cuda')
    try:
        torch.device(device)
    except RuntimeError:
        raise ValueError(f"unknown device {device!r}; give cpu, cuda or cuda:N") from None


def usable_device(device: str) -> torch.device:
    """``device`` as torch's, refused with a clear error where this machine does not have it."""
    dev = torch.device(device)
    if dev.type != "cuda":
        return dev
    if not torch.cuda.is_available():
        raise ValueError(f"the model is to train on {device!r} but this machine has no CUDA device")
    if dev.index is not None and dev.index >= (count := torch.cuda.device_count()):
        raise ValueError(f"the model is to train on {device!r} but this machine has {count} CUDA device(s)")
    return dev


def model_key(cfg: TrainConfig, data: StoredDataset, val: StoredDataset | None) -> str:
    return model_key_for(cfg, data.meta["key"], val.meta["key"] if val else None)


def model_key_for(cfg: TrainConfig, data_key: str, val_key: str | None) -> str:
    """The model's folder name from the dataset keys alone: a plan knows it before collecting."""
    parts = {"train": config_dict(cfg), "data": data_key, "val": val_key}
    return config_hash(parts, salt=f"model-v{CODE_VERSIONS['model']}")


def model_dir(key: str) -> Path:
    return runs_dir() / "models" / key


def stored_model(key: str) -> TrainResult | None:
    """The model stored under ``key`` (its meta and its weights), or ``None`` when it is not all
    there or its meta cannot be read (training again replaces such a folder)."""
    path = model_dir(key)
    if not ((path / "meta.json").is_file() and (path / MODEL_FILE).is_file()):
        return None
    try:
        return TrainResult(path, json.loads((path / "meta.json").read_text()), reused=True)
    except json.JSONDecodeError:
        return None


def dataset_bev(data: StoredDataset) -> BevConfig:
    return BevConfig(**data.meta["config"]["bev"])


def _to(batch: dict[str, torch.Tensor], device: torch.device) -> dict[str, torch.Tensor]:
    out = {k: v.to(device, non_blocking=True) for k, v in batch.items()}
    for k in ("bev", "visibility"):
        out[k] = out[k].contiguous(memory_format=torch.channels_last)
    return out


def waypoint_losses(pred: torch.Tensor, batch: dict[str, torch.Tensor], watched: WatchedLoss) -> torch.Tensor:
    """``(B,)`` L1 [m] (mean over K waypoints and both coordinates) per sample. ``pred`` (B, 4, K, 2)."""
    target = batch["waypoints"][:, None]  # (B, 1, K, 2)
    per_head = (pred - target).abs().mean((-1, -2))  # (B, 4)
    chosen = per_head.gather(1, batch["command"][:, None])[:, 0]
    if watched == WatchedLoss.MIN_OVER_COMMANDS:
        chosen = torch.where(batch["source"] == LBW, per_head.min(1).values, chosen)
    return chosen


@torch.no_grad()
def predict(
    model: WaypointNet, dataset: BevDataset, device: torch.device, batch_size: int = 256
) -> np.ndarray:
    """``(len(dataset), K, 2)`` the commanded head's waypoints for every item, in order."""
    model.eval()
    out = []
    for batch in dataset.loader(batch_size, shuffle=False):
        b = _to(batch, device)
        out.append(select_command(model(b["bev"], b["visibility"], b["speed"]), b["command"]).cpu())
    return torch.cat(out).numpy() if out else np.zeros((0, model.config.waypoints, 2), np.float32)


def evaluate(model: WaypointNet, dataset: BevDataset, device: torch.device) -> dict[str, Any]:
    """L1 [m] and ADE / FDE [m] of the commanded head against the dataset's labels, overall and
    per command."""
    pred = predict(model, dataset, device)
    rows = dataset.rows
    target = dataset.waypoints[rows]
    command = dataset.data.samples.command[rows]
    err = np.abs(pred - target).mean((1, 2))
    dist = np.linalg.norm(pred - target, axis=-1)
    per_command = {
        str(c): round(float(err[command == c].mean()), 4) for c in range(4) if (command == c).any()
    }
    return {
        "l1": round(float(err.mean()), 4),
        "ade": round(float(dist.mean()), 4),
        "fde": round(float(dist[:, -1].mean()), 4),
        "samples": len(rows),
        "l1_per_command": per_command,
    }


def refurbished_labels(
    ego_model: WaypointNet, dataset: BevDataset, beta: float, device: torch.device
) -> tuple[np.ndarray, np.ndarray]:
    """Step 2: (LbW rows, new labels ``(n, K, 2)``) = beta * observed + (1 - beta) * ego model's
    prediction from each LbW sample's estimated state (unaugmented BEV, speed, inferred command)."""
    lbw_rows = np.nonzero(dataset.data.samples.source == LBW)[0]
    view = BevDataset(
        dataset.data, Source.LBW, augment=None, bev=dataset.renderer.config, scenes=dataset.scenes
    )
    pred = predict(ego_model, view, device)
    observed = dataset.waypoints[lbw_rows]
    return lbw_rows, refurbish(observed, pred, beta)


def train(
    cfg: TrainConfig,
    data: StoredDataset,
    *,
    val: StoredDataset | None = None,
    on_progress: Progress | None = None,
    on_curve: CurveReport | None = None,
) -> TrainResult:
    """Train (or reuse) the model of ``cfg`` on ``data`` and ``cfg.device``; ``val``'s ego
    samples give ``val_l1``. ``on_curve`` gets the training curve so far (:func:`_fit`) as it
    grows."""
    key = model_key(cfg, data, val)
    if (stored := stored_model(key)) is not None:
        return stored
    before = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    try:
        return _train(cfg, data, key, val, on_progress, on_curve)
    finally:
        torch.set_num_threads(before)


def _train(
    cfg: TrainConfig,
    data: StoredDataset,
    key: str,
    val: StoredDataset | None,
    on_progress: Progress | None,
    on_curve: CurveReport | None,
) -> TrainResult:
    path = model_dir(key)
    report = on_progress or (lambda f, m: None)
    dev = usable_device(cfg.device)
    t0 = time.perf_counter()
    bev = dataset_bev(data)
    dataset = BevDataset(
        data, cfg.variant.source, cfg.augment, cfg.wp_noise, cfg.seed, bev, keep_stopped=cfg.keep_stopped
    )
    if len(dataset) == 0:
        raise ValueError(f"dataset {data.path} has no {cfg.variant.source} samples to train on")
    refurbish_meta, progress = None, report
    if cfg.refurbish is not None:
        refurbish_meta = _refurbish(cfg, data, dataset, val, dev, lambda f, m: report(0.3 * f, m), on_curve)
        progress = lambda f, m: report(0.32 + 0.68 * f, m)  # noqa: E731
    val_set = BevDataset(val, Source.EGO, augment=None, bev=bev) if val is not None else None
    torch.manual_seed(cfg.seed)
    model = _initial_model(cfg, bev).to(dev)
    model = model.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    fit = _fit(model, dataset, cfg, dev, val_set, progress, on_curve)
    val_metrics = evaluate(model, val_set, dev) if val_set is not None else None
    n_ego = int((dataset.data.samples.source[dataset.all_rows] == EGO).sum())
    meta: dict[str, Any] = {
        "config": config_dict(cfg),
        "key": key,
        "code": code_version(),
        "dataset": {"key": data.meta["key"], "path": str(data.path), "config": data.meta["config"]},
        "val_dataset": {"key": val.meta["key"], "path": str(val.path)} if val else None,
        "model_config": config_dict(model.config),
        "parameters": parameter_count(model),
        "device": str(dev),
        "train_samples": len(dataset.all_rows),
        "train_samples_by_source": {"ego": n_ego, "lbw": len(dataset.all_rows) - n_ego},
        "samples_per_epoch": len(dataset),
        **fit,
        "wall_s": round(time.perf_counter() - t0, 2),
        "val": val_metrics,
        "refurbish": refurbish_meta,
    }
    _write_model(path, model, bev, meta)
    report(1.0, "done")
    return TrainResult(path, meta, reused=False)


def _initial_model(cfg: TrainConfig, bev: BevConfig) -> WaypointNet:
    """A fresh network, or the ``init`` model's weights when fine-tuning."""
    model = WaypointNet(cfg.model_config(bev))
    if cfg.init is None:
        return model
    path = model_dir(cfg.init) / MODEL_FILE
    if not path.is_file():
        raise ValueError(f"no model {cfg.init!r} to fine-tune from (expected {path})")
    start = load_checkpoint(path)
    if start.config != model.config or start.bev != bev:
        raise ValueError(f"model {cfg.init} has another network or BEV than {cfg.variant} on this data")
    return start.model


def ego_stage_init(cfg: TrainConfig) -> str | None:
    """Where the ego stage of ``cfg``'s refurbishment starts: nowhere when ``cfg`` trains from
    scratch; when it fine-tunes, the ego model that refurbished its ``init`` model (Table 3 on
    Town03: the Town01 refurbished model fine-tuned on Town03 data, its LbW labels refurbished by
    the Town01 ego model fine-tuned on the same data). A ``ValueError`` when the init model was
    not refurbished: it has no ego model to fine-tune."""
    if cfg.init is None:
        return None
    init = stored_model(cfg.init)
    if init is None:
        raise ValueError(f"no model {cfg.init!r} to fine-tune from (expected {model_dir(cfg.init)})")
    refurbished = init.meta.get("refurbish")
    if not refurbished or not refurbished.get("ego_model"):
        raise ValueError(
            f"refurbishing while fine-tuning needs an init model that was refurbished itself "
            f"(its ego model is fine-tuned to relabel the new data); model {cfg.init} was not"
        )
    return Path(refurbished["ego_model"]).name


def _refurbish(
    cfg: TrainConfig,
    data: StoredDataset,
    dataset: BevDataset,
    val: StoredDataset | None,
    dev: torch.device,
    report: Progress,
    on_curve: CurveReport | None = None,
) -> dict[str, Any]:
    """Steps 1 and 2 of refurbishment: train (or reuse) the ego model, relabel ``dataset``'s
    LbW samples with it (its curve is reported as the stage "ego model")."""
    assert cfg.refurbish is not None
    ego = train(
        cfg.ego_stage(ego_stage_init(cfg)),
        data,
        val=val,
        on_progress=lambda f, m: report(f, f"ego model: {m}"),
        on_curve=None if on_curve is None else lambda c: on_curve({**c, "stage": "ego model"}),
    )
    ego_model = load_checkpoint(ego.checkpoint).model.to(dev)
    report(1.0, "refurbishing LbW labels")
    rows, labels = refurbished_labels(ego_model, dataset, cfg.refurbish, dev)
    change = np.linalg.norm(labels - dataset.waypoints[rows], axis=-1).mean() if len(rows) else 0.0
    dataset.relabel(rows, labels)
    return {"beta": cfg.refurbish, "ego_model": str(ego.path), "mean_label_change_m": round(float(change), 4)}


def _fit(
    model: WaypointNet,
    dataset: BevDataset,
    cfg: TrainConfig,
    dev: torch.device,
    val_set: BevDataset | None,
    progress: Progress,
    on_curve: CurveReport | None = None,
) -> dict[str, Any]:
    """The training loop: Adam with cosine decay over the planned steps, one loader pass per
    epoch (augmentation and subsampling redrawn each). Returns the run's statistics."""
    epochs = cfg.epochs or max(1, math.ceil(cfg.sample_budget / len(dataset)))
    total_steps = epochs * math.ceil(len(dataset) / cfg.batch_size)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)

    def cosine(step: int) -> float:  # factor on lr: 1 -> lr_final over the planned steps
        done = min(step / total_steps, 1.0)
        return cfg.lr_final + (1 - cfg.lr_final) * 0.5 * (1 + math.cos(math.pi * done))

    sched = torch.optim.lr_scheduler.LambdaLR(opt, cosine)
    history: list[dict[str, Any]] = []  # per epoch
    curve: list[float] = []  # mean loss per CURVE_EVERY steps
    step, seen, t_train = 0, 0, 0.0
    for epoch in range(epochs):
        dataset.set_epoch(epoch)
        model.train()
        te = time.perf_counter()
        losses = []
        dropout = torch.Generator().manual_seed(cfg.seed * 1000 + epoch + 7)
        for batch in dataset.loader(cfg.batch_size, shuffle=True, seed=cfg.seed * 1000 + epoch):
            b = _to(batch, dev)
            loss = _batch_loss(model, b, cfg, dropout)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            losses.append(loss.item())
            step += 1
            seen += len(b["speed"])
            if step % CURVE_EVERY == 0:
                curve.append(round(float(np.mean(losses[-CURVE_EVERY:])), 4))
                if on_curve is not None:
                    on_curve(_curve_so_far(curve, history, epochs, total_steps))
            if step % 20 == 0:
                recent = float(np.mean(losses[-20:]))
                progress(step / total_steps, f"epoch {epoch + 1}/{epochs} step {step} loss {recent:.3f}")
        t_train += time.perf_counter() - te
        row: dict[str, Any] = {"epoch": epoch + 1, "train_l1": round(float(np.mean(losses)), 4)}
        if val_set is not None:
            row["val_l1"] = evaluate(model, val_set, dev)["l1"]
        history.append(row)
        if on_curve is not None:
            on_curve(_curve_so_far(curve, history, epochs, total_steps))
    return {
        "epochs": epochs,
        "steps": step,
        "samples_per_s": round(seen / max(t_train, 1e-9), 1),
        "history": history,
        "loss_curve": curve,
    }


def _curve_so_far(curve: list[float], history: list[dict], epochs: int, total_steps: int) -> dict[str, Any]:
    """What ``on_curve`` gets: copies, so the receiver may keep them while training goes on."""
    return {
        "stage": "model",
        "loss_curve": list(curve),
        "loss_curve_every": CURVE_EVERY,
        "history": [dict(row) for row in history],
        "epochs": epochs,
        "steps_total": total_steps,
    }


def _batch_loss(
    model: WaypointNet, b: dict[str, torch.Tensor], cfg: TrainConfig, dropout: torch.Generator
) -> torch.Tensor:
    """The mean waypoint L1 [m] of a batch, plus the speed head's L1 [m/s] x ``speed_loss``; with
    ``speed_dropout`` some samples' speed input reads 0."""
    speed = b["speed"]
    speed_in = speed
    if cfg.speed_dropout > 0:
        keep = torch.rand(len(speed), generator=dropout) >= cfg.speed_dropout
        speed_in = speed * keep.to(speed.device, speed.dtype)
    features = model.encode(b["bev"], b["visibility"])
    loss = waypoint_losses(model.decode(features, speed_in), b, cfg.watched_loss).mean()
    if cfg.speed_loss > 0:
        loss = loss + cfg.speed_loss * (model.predicted_speed(features) - speed).abs().mean()
    return loss


def perception_of(meta: dict[str, Any]) -> dict[str, Any]:
    """How the ego perceived in the training data (its drive's LiDAR and detection configs, as
    :class:`lbw.perception.ego.EgoPerception`): the learned agent perceives the same way."""
    drive = meta.get("dataset", {}).get("config", {}).get("drive", {})  # what it lacks: the defaults
    return EgoPerception.from_dict({k: drive[k] for k in ("lidar", "detection") if k in drive}).to_dict()


def _write_model(path: Path, model: WaypointNet, bev: BevConfig, meta: dict[str, Any]) -> None:
    tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    extra = {"key": meta["key"], "variant": meta["config"]["variant"], "perception": perception_of(meta)}
    save_checkpoint(tmp, model.cpu(), bev, extra)
    (tmp / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    if path.exists():
        shutil.rmtree(path)
    tmp.rename(path)
