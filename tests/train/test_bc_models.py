"""Behaviour cloning, fast: model keys and folders, stored models and their summary, the device,
fine-tuning from a stored network and writing a model whole."""

from __future__ import annotations

import os
from dataclasses import replace

import pytest
import torch
from bc_fakes import BEV, make_data

from lbw.artifacts import config_dict, config_hash
from lbw.bev.render import BevConfig
from lbw.model.checkpoint import load_checkpoint, save_checkpoint
from lbw.model.waypoint_net import ModelConfig, WaypointNet
from lbw.perception.ego import EgoPerception
from lbw.train import bc
from lbw.train.bc import (
    TrainConfig,
    TrainResult,
    Variant,
    dataset_bev,
    model_dir,
    model_key,
    model_key_for,
    resolve_device,
    stored_model,
)

pytestmark = pytest.mark.usefixtures("one_thread")


# -- keys, folders, stored models -----------------------------------------------------------------


def test_the_model_key_names_config_data_and_validation() -> None:
    cfg = TrainConfig(seed=3)
    assert model_key_for(cfg, "dk", "vk") == config_hash(
        {"train": config_dict(cfg), "data": "dk", "val": "vk"}, salt="model-v1"
    )
    assert model_key(cfg, make_data([0], key="dk"), make_data([0], key="vk")) == model_key_for(
        cfg, "dk", "vk"
    )
    assert model_key(cfg, make_data([0], key="dk"), None) == config_hash(
        {"train": config_dict(cfg), "data": "dk", "val": None}, salt="model-v1"
    )


def test_a_model_lives_in_its_folder(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("LBW_RUNS_DIR", str(tmp_path))
    assert model_dir("abc") == tmp_path / "models" / "abc"
    assert dataset_bev(make_data([0])) == BevConfig(size=16, resolution=0.5, behind=2.0)


def test_a_stored_model_needs_its_meta_and_its_weights(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("LBW_RUNS_DIR", str(tmp_path))
    folder = tmp_path / "models" / "k"
    assert stored_model("k") is None
    folder.mkdir(parents=True)
    (folder / "meta.json").write_text('{"key": "k"}')
    assert stored_model("k") is None  # no weights
    (folder / "model.pt").write_bytes(b"weights")
    stored = stored_model("k")
    assert stored == TrainResult(folder, {"key": "k"}, reused=True) and stored.reused is True
    (folder / "meta.json").write_text("{")
    assert stored_model("k") is None  # unreadable meta
    (folder / "meta.json").unlink()
    assert stored_model("k") is None  # weights alone


def test_the_summary_of_a_trained_model(tmp_path) -> None:
    meta = {
        "config": {"variant": "lbw", "sample_budget": 15},
        "train_samples": 10,
        "samples_per_epoch": 8,
        "epochs": 2,
        "samples_per_s": 5.5,
        "wall_s": 1.25,
        "val": {"l1": 0.75},
        "code": {"commit": "abc"},
    }
    assert TrainResult(tmp_path, meta, reused=False).summary() == {
        "model": str(tmp_path / "model.pt"),
        "variant": "lbw",
        "train_samples": 10,
        "samples_requested": 15,  # the budget, rounded up to 2 whole epochs of 8
        "samples_trained": 16,
        "epochs": 2,
        "samples_per_s": 5.5,
        "wall_s": 1.25,
        "val_l1": 0.75,
        "code": {"commit": "abc"},
        "reused": False,
    }
    no_val = {k: v for k, v in meta.items() if k != "code"} | {"val": None}
    summary = TrainResult(tmp_path, no_val, reused=True).summary()
    assert summary["val_l1"] is None and summary["code"] is None and summary["reused"] is True
    epochs_given = meta | {"config": {"variant": "lbw", "epochs": 2}}
    assert TrainResult(tmp_path, epochs_given, reused=False).summary()["samples_requested"] is None


def test_devices(monkeypatch) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == "cpu"
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert resolve_device("auto") == "cuda"
    assert resolve_device("meta") == "meta" and resolve_device("cuda:1") == "cuda:1"


# -- fine-tuning and writing models ---------------------------------------------------------------


def test_fine_tuning_starts_from_the_stored_network(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("LBW_RUNS_DIR", str(tmp_path))
    bev = BevConfig(**BEV)
    cfg = TrainConfig(variant=Variant.LBW_LATE, init="base")
    fresh = bc._initial_model(replace(cfg, init=None), bev)
    assert fresh.config == ModelConfig(fusion="late", bev_size=16, bev_resolution=0.5, bev_behind=2.0)
    with pytest.raises(ValueError) as err:
        bc._initial_model(cfg, bev)
    assert (
        str(err.value)
        == f"no model 'base' to fine-tune from (expected {tmp_path / 'models' / 'base' / 'model.pt'})"
    )
    torch.manual_seed(11)
    base = WaypointNet(fresh.config)
    save_checkpoint(tmp_path / "models" / "base", base, bev)
    start = bc._initial_model(cfg, bev)
    assert all(
        torch.equal(a, b)
        for a, b in zip(start.state_dict().values(), base.state_dict().values(), strict=True)
    )
    # another network on the same grid; the same network on a grid drawn otherwise
    for other, grid in [(replace(cfg, variant=Variant.LBW), bev), (cfg, replace(bev, light_length=2.0))]:
        with pytest.raises(ValueError, match="has another network or BEV"):
            bc._initial_model(other, grid)


def test_a_model_is_written_whole(tmp_path) -> None:
    path = tmp_path / "models" / "k"
    path.mkdir(parents=True)
    (path / "old").write_text("x")
    leftover = path.with_name(f"k.tmp-{os.getpid()}")  # of a write this process did not finish
    leftover.mkdir()
    (leftover / "half").write_text("x")
    model = WaypointNet(ModelConfig(bev_size=16))
    meta = {"key": "k", "config": {"variant": "ego"}, "x": [1]}
    bc._write_model(path, model, BevConfig(**BEV), meta)
    assert sorted(p.name for p in path.iterdir()) == ["meta.json", "model.pt"]
    assert sorted(p.name for p in path.parent.iterdir()) == ["k"]  # no temporary folder left
    assert (
        path / "meta.json"
    ).read_text() == '{\n  "key": "k",\n  "config": {\n    "variant": "ego"\n  },\n  "x": [\n    1\n  ]\n}\n'
    checkpoint = load_checkpoint(path)
    assert checkpoint.extra == {"key": "k", "variant": "ego", "perception": EgoPerception().to_dict()}
    assert checkpoint.bev == BevConfig(**BEV)


def test_a_model_records_how_its_training_data_was_perceived() -> None:
    drive = {"lidar": {"rays": 90, "max_range": 30.0}, "detection": {"dropout": 0.5}, "town": "Town01"}
    got = EgoPerception.from_dict(bc.perception_of({"dataset": {"config": {"drive": drive}}}))
    assert (got.lidar.rays, got.lidar.max_range, got.detection.dropout) == (90, 30.0, 0.5)
    assert got.detection.position_noise == EgoPerception().detection.position_noise  # the rest: defaults
    assert bc.perception_of({"config": {}}) == EgoPerception().to_dict()  # a record without a drive
