"""Self-describing model checkpoints: format ``lbw-model`` version 1.

``model.pt`` holds the :class:`ModelConfig`, the BEV grid the model was trained on (a
:class:`lbw.bev.render.BevConfig`) and the weights, as plain dicts and tensors, so it loads with
``torch.load(weights_only=True)`` and rebuilds its network with nothing else. Writes go to a
temporary file that is renamed when complete.
"""

from __future__ import annotations

import os
import pickle
import zipfile
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import torch

from lbw.bev.render import BevConfig
from lbw.model.waypoint_net import Fusion, ModelConfig, WaypointNet

FORMAT = "lbw-model"
VERSION = 1
MODEL_FILE = "model.pt"


class CheckpointError(ValueError):
    """A checkpoint that cannot be read."""


@dataclass(frozen=True)
class Checkpoint:
    model: WaypointNet  # in eval mode, on the CPU
    config: ModelConfig
    bev: BevConfig
    extra: dict[str, Any]


def save_checkpoint(
    path: Path, model: WaypointNet, bev: BevConfig, extra: dict[str, Any] | None = None
) -> Path:
    """Write ``model`` to ``path`` (a file, or a folder that gets ``model.pt``); returns the file."""
    path = Path(path)
    file = path / MODEL_FILE if path.suffix != ".pt" else path
    file.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "model_config": {k: str(v) if isinstance(v, Fusion) else v for k, v in asdict(model.config).items()},
        "bev_config": asdict(bev),
        "state_dict": state,
        "extra": extra or {},
    }
    tmp = file.with_name(file.name + f".tmp-{os.getpid()}")
    torch.save(payload, tmp)
    tmp.replace(file)
    return file


def _dataclass_from(cls: type, values: Any, what: str, file: Path) -> Any:
    if not isinstance(values, dict):
        raise CheckpointError(f"{file}: {what} is missing")
    names = {f.name for f in fields(cls)}
    unknown = set(values) - names
    if unknown:
        raise CheckpointError(f"{file}: {what} has unknown fields {sorted(unknown)}")
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{file}: bad {what}: {exc}") from exc


def load_checkpoint(path: Path | str) -> Checkpoint:
    """Rebuild the model of ``path`` (a ``model.pt`` or a folder holding one)."""
    path = Path(path)
    file = path / MODEL_FILE if path.is_dir() else path
    if not file.is_file():
        raise CheckpointError(f"no model checkpoint at {file}")
    try:
        payload = torch.load(file, map_location="cpu", weights_only=True)
    except (RuntimeError, EOFError, pickle.UnpicklingError, zipfile.BadZipFile, OSError) as exc:
        raise CheckpointError(f"{file}: not a readable checkpoint ({exc})") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{file}: not an {FORMAT} checkpoint")
    if payload.get("version") != VERSION:
        raise CheckpointError(
            f"{file}: {FORMAT} version {payload.get('version')!r}, this code reads version {VERSION}"
        )
    raw = dict(payload.get("model_config") or {})
    if "fusion" in raw:
        try:
            raw["fusion"] = Fusion(raw["fusion"])
        except ValueError as exc:
            raise CheckpointError(f"{file}: {exc}") from exc
    config = _dataclass_from(ModelConfig, raw, "model_config", file)
    bev = _dataclass_from(BevConfig, payload.get("bev_config"), "bev_config", file)
    model = WaypointNet(config)
    try:
        model.load_state_dict(payload["state_dict"])
    except (KeyError, RuntimeError) as exc:
        raise CheckpointError(f"{file}: weights do not fit the model config ({exc})") from exc
    model.eval()
    return Checkpoint(model, config, bev, dict(payload.get("extra") or {}))
