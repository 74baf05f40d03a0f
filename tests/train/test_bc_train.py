"""Behaviour cloning, fast: ``train`` end to end on tiny hand-built datasets (stored, reused,
refurbished after its ego model, on the device). The slow tests in tests/train/test_train.py
train real networks on collected data."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from bc_fakes import BEV, CPU, RowNet, Ticks, make_data

from lbw.artifacts import config_dict, config_hash
from lbw.bev.render import BevConfig
from lbw.data.torch_dataset import AugmentConfig, Source
from lbw.model.checkpoint import load_checkpoint
from lbw.model.waypoint_net import ModelConfig, WaypointNet, parameter_count
from lbw.perception.ego import EgoPerception
from lbw.train import bc
from lbw.train.bc import TrainConfig, Variant, model_dir, model_key, train

pytestmark = pytest.mark.usefixtures("one_thread")


# -- train ------------------------------------------------------------------------------------------


def _train_data():
    #   rows 2, 4 and 6 are LbW samples
    return make_data([0, 0, 1, 0, 1, 0, 1, 0], command=[0, 1, 2, 3, 0, 1, 2, 3], speed=np.arange(8.0))


def test_train_stores_a_model_and_its_meta_and_then_reuses_it(fake_data, monkeypatch, devices) -> None:
    data, val = _train_data(), make_data([0, 0, 1, 0, 0], key="val-key", path="/data/val")
    cfg = TrainConfig(
        variant=Variant.LBW,
        seed=5,
        epochs=2,
        sample_budget=1,
        batch_size=4,
        lr=3e-3,
        wp_noise=0.3,
        keep_stopped=0.6,
        augment=AugmentConfig(shift=0.5, rotation=2.0),
    )
    key = config_hash({"train": config_dict(cfg), "data": "train-key", "val": "val-key"}, salt="model-v1")
    folder = model_dir(key)
    folder.mkdir(parents=True)
    (folder / "meta.json").write_text("{}")  # a folder without weights: trained again, replaced
    (folder / "stale").write_text("x")
    monkeypatch.setattr(bc, "time", Ticks(0.125))
    progress: list[tuple] = []
    result = train(cfg, data, val=val, on_progress=lambda f, m: progress.append((f, m)))
    bev = BevConfig(**BEV)
    train_set, val_set = fake_data
    assert train_set.args == (data, Source.BOTH, cfg.augment, 0.3, 5, bev, 0.6, None)
    assert val_set.args == (val, Source.EGO, None, 0.0, 0, bev, 1.0, None)
    expected_model = ModelConfig(bev_size=16, bev_resolution=0.5, bev_behind=2.0)
    meta = result.meta
    assert result.path == folder and result.reused is False and progress == [(1.0, "done")]
    # 8 samples, 7 an epoch (keep_stopped left one out): 2 steps an epoch
    fit = {k: meta[k] for k in ("epochs", "steps", "samples_per_s")}
    assert fit == {"epochs": 2, "steps": 4, "samples_per_s": 56.0}  # 14 samples in 2 x 0.125 s
    assert [h["epoch"] for h in meta["history"]] == [1, 2] and all("val_l1" in h for h in meta["history"])
    assert meta["loss_curve"] == []  # fewer than 10 steps
    assert (
        set(meta["val"]) == {"l1", "ade", "fde", "samples", "l1_per_command"} and meta["val"]["samples"] == 4
    )
    assert meta["history"][-1]["val_l1"] == meta["val"]["l1"]  # the same model, the same metric
    rest = {
        k: v
        for k, v in meta.items()
        if k not in ("epochs", "steps", "samples_per_s", "history", "loss_curve", "val")
    }
    assert rest == {
        "config": config_dict(cfg),
        "key": key,
        "code": {"commit": "unit"},
        "dataset": {"key": "train-key", "path": "/data/train", "config": data.meta["config"]},
        "val_dataset": {"key": "val-key", "path": "/data/val"},
        "model_config": config_dict(expected_model),
        "parameters": parameter_count(WaypointNet(expected_model)),
        "device": "cpu",
        "train_samples": 8,
        "train_samples_by_source": {"ego": 5, "lbw": 3},
        "samples_per_epoch": 7,
        "wall_s": 0.62,  # six reads of the clock: 0.75 - 0.125
        "refurbish": None,
    }
    assert sorted(p.name for p in folder.iterdir()) == ["meta.json", "model.pt"]
    assert json.loads((folder / "meta.json").read_text()) == meta
    checkpoint = load_checkpoint(folder)
    assert checkpoint.config == expected_model and checkpoint.bev == bev
    assert checkpoint.extra == {"key": key, "variant": "lbw", "perception": EgoPerception().to_dict()}
    again = train(cfg, data, val=val)
    assert again.reused and again.meta == meta and len(fake_data) == 2  # nothing was built again
    assert devices == [CPU] * 7  # 2 x 2 batches to train on; a validation batch after each epoch and the last


def test_a_refurbished_model_trains_on_relabelled_samples_after_its_ego_model(fake_data, monkeypatch) -> None:
    data, val = _train_data(), make_data([0, 0], key="val-key", path="/data/val")
    cfg = TrainConfig(
        variant=Variant.LBW, refurbish=0.25, wp_noise=0.5, epochs=1, sample_budget=1, batch_size=4
    )
    fit = bc._fit

    def spy(model, dataset, c, dev, val_set, progress, on_curve=None):  # what the loop reports, at half way
        progress(0.5, f"{c.variant} halfway")
        return fit(model, dataset, c, dev, val_set, progress)

    monkeypatch.setattr(bc, "_fit", spy)
    monkeypatch.setattr(bc, "load_checkpoint", lambda p: SimpleNamespace(model=RowNet(5)))
    progress: list[tuple] = []
    result = train(cfg, data, val=val, on_progress=lambda f, m: progress.append((f, m)))
    ego = model_dir(model_key(cfg.ego_stage(), data, val))  # validated as the model is
    assert (ego / "model.pt").is_file() and json.loads((ego / "meta.json").read_text())["config"][
        "variant"
    ] == "ego"
    assert progress == [
        (0.15, "ego model: ego halfway"),  # the ego model's training: the first 30 %
        (0.3, "ego model: done"),
        (0.3, "refurbishing LbW labels"),
        (0.66, "lbw halfway"),  # the model's own: from 32 % on
        (1.0, "done"),
    ]
    train_set, ego_set = fake_data[0], fake_data[2]  # each with its validation set after it
    assert ego_set.args[1] == Source.EGO and ego_set.args[3] == 0.0 and train_set.args[1] == Source.BOTH
    # LbW rows 2, 4, 6 (commands 2, 0, 2): observed r + 0.5, predicted r + 10 c
    relabelled = {r: 0.25 * (r + 0.5) + 0.75 * (r + 10 * c) for r, c in [(2, 2), (4, 0), (6, 2)]}
    assert all(np.allclose(train_set.waypoints[r], v) for r, v in relabelled.items())
    assert np.array_equal(train_set.waypoints[[0, 1, 3, 5, 7]], data.samples.waypoints[[0, 1, 3, 5, 7]])
    change = np.mean([math.sqrt(2) * abs(v - (r + 0.5)) for r, v in relabelled.items()])
    assert result.meta["refurbish"] == {
        "beta": 0.25,
        "ego_model": str(ego),
        "mean_label_change_m": round(change, 4),
    }
    assert result.meta["val_dataset"] == {"key": "val-key", "path": "/data/val"}


def test_a_dataset_without_samples_of_the_variant_is_refused(fake_data) -> None:
    with pytest.raises(ValueError) as err:
        train(TrainConfig(variant=Variant.EGO), make_data([1, 1]))
    assert str(err.value) == "dataset /data/train has no ego samples to train on"


def test_the_network_trains_on_the_device_channels_last(fake_data, monkeypatch) -> None:
    """On the "meta" device (shapes without data): the loop is skipped, the network is given
    CPU memory back so it can be written."""
    seen: list = []

    def skip(model, dataset, cfg, dev, val_set, progress, on_curve=None):
        weight = model.bev_backbone[0][0].weight
        seen.append((weight.device, dev, weight.is_contiguous(memory_format=torch.channels_last), val_set))
        model.to_empty(device="cpu")
        return {"epochs": 1, "steps": 0, "samples_per_s": 0.0, "history": [], "loss_curve": []}

    monkeypatch.setattr(bc, "_fit", skip)
    result = train(TrainConfig(variant=Variant.EGO, device="meta"), _train_data())
    assert seen == [(torch.device("meta"), torch.device("meta"), True, None)]
    # without a validation set: no validation
    meta = result.meta
    assert (meta["device"], meta["val"], meta["val_dataset"]) == ("meta", None, None)
    assert result.checkpoint.is_file() and result.summary()["val_l1"] is None


def test_training_runs_on_its_configs_threads_which_key_the_model(fake_data, monkeypatch) -> None:
    """The weights depend on torch's thread count, so a model trained on 3 threads has its own
    key (and 1 thread, the default, keeps the keys made before the field existed); training
    sets the config's threads whatever its process had, and gives the process its own back."""
    seen: list[int] = []

    def skip(model, dataset, cfg, dev, val_set, progress, on_curve=None):
        seen.append(torch.get_num_threads())
        model.to_empty(device="cpu")
        return {"epochs": 1, "steps": 0, "samples_per_s": 0.0, "history": [], "loss_curve": []}

    monkeypatch.setattr(bc, "_fit", skip)
    data = _train_data()
    assert "threads" not in config_dict(TrainConfig(variant=Variant.EGO))
    one = train(TrainConfig(variant=Variant.EGO, device="meta"), data)
    three = train(TrainConfig(variant=Variant.EGO, threads=3, device="meta"), data)
    assert seen == [1, 3] and torch.get_num_threads() == 1
    assert one.path != three.path and three.meta["config"]["threads"] == 3
    assert one.path.name == model_key(TrainConfig(variant=Variant.EGO, device="meta"), data, None)


def test_the_device_keys_the_model_and_one_this_machine_lacks_is_refused(fake_data, monkeypatch) -> None:
    """A model trained on a GPU differs from the CPU one, so the device is in its key (and the
    default, CPU, keeps the keys made before the field existed); "auto" never reaches a config,
    and a CUDA config on a machine without CUDA is refused before anything is written."""
    data = _train_data()
    cpu = TrainConfig(variant=Variant.EGO)
    assert "device" not in config_dict(cpu)
    devices = ("cpu", "cuda", "cuda:1")
    keys = {d: model_key(TrainConfig(variant=Variant.EGO, device=d), data, None) for d in devices}
    assert len(set(keys.values())) == 3 and keys["cpu"] == model_key(cpu, data, None)
    for bad, said in (("auto", "resolved before training"), ("gpu", "unknown device 'gpu'")):
        with pytest.raises(ValueError, match=said):
            TrainConfig(device=bad)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ValueError, match="this machine has no CUDA device"):
        train(TrainConfig(variant=Variant.EGO, device="cuda"), data)
    assert not bc.model_dir(keys["cuda"]).exists()


def test_the_widths_key_the_model_and_build_the_network_and_bad_ones_are_refused() -> None:
    """A narrower network is another model: its widths are in the key (the defaults keep the
    keys made before the fields existed), reach the network, and can be set by an ablation."""
    from lbw.ablation import AblationSpec
    from lbw.pipeline import expand
    from lbw.steps import TrainStep

    data = _train_data()
    default = TrainConfig(variant=Variant.LBW_LATE)
    assert "widths" not in config_dict(default) and "visibility_widths" not in config_dict(default)
    as_lists = TrainConfig(
        variant=Variant.LBW_LATE, widths=[16, 24, 48, 96], visibility_widths=[8, 12, 24, 48]
    )
    assert model_key(as_lists, data, None) == model_key(default, data, None)  # a JSON list is the tuple
    narrow = TrainConfig(variant=Variant.LBW_LATE, widths=[8, 12, 24, 48])
    narrow_vis = TrainConfig(variant=Variant.LBW_LATE, visibility_widths=(4, 6, 12, 24))
    keys = {model_key(c, data, None) for c in (default, narrow, narrow_vis)}
    assert len(keys) == 3 and narrow.widths == (8, 12, 24, 48)
    for other in (Variant.EGO, Variant.LBW, Variant.LBW_EARLY):  # no visibility backbone: one model
        plain = TrainConfig(variant=other)
        assert model_key(replace(plain, visibility_widths=(4, 6, 12, 24)), data, None) == model_key(
            plain, data, None
        )
    assert narrow_vis.ego_stage().visibility_widths == ModelConfig.visibility_widths
    config = narrow_vis.model_config(BevConfig())
    assert config.widths == ModelConfig.widths and config.visibility_widths == (4, 6, 12, 24)
    small = parameter_count(WaypointNet(narrow.model_config(BevConfig())))
    assert small < parameter_count(WaypointNet(default.model_config(BevConfig()))) / 2
    for bad in ([8, 12, 24], [8, 12, 0, 48], [8, 12, 24.0, 48], [True, 12, 24, 48], "8,12,24,48", 8):
        with pytest.raises(ValueError, match="widths must be 4 channel counts"):
            TrainConfig(widths=bad)  # type: ignore[arg-type]
    spec = AblationSpec(
        variants=["lbw-late"], budgets=[10], suites=["dev-nc-regular"], train={"widths": [8, 12, 24, 48]}
    )
    trains = [s for s in expand(spec) if isinstance(s.config, TrainStep)]
    assert trains and all(s.config.train_config().widths == (8, 12, 24, 48) for s in trains)
    with pytest.raises(ValueError, match="widths"):
        AblationSpec(variants=["lbw-late"], budgets=[10], train={"widths": [8, 12]})
