"""Behaviour cloning, fast: refurbished labels, blended from the observed ones and the stored ego
model's, on hand-built datasets."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from bc_fakes import BEV, CPU, FakeBevDataset, RowNet, make_data

from lbw.bev.render import BevConfig
from lbw.data.torch_dataset import Source
from lbw.train import bc
from lbw.train.bc import TrainConfig, model_dir, model_key, refurbished_labels

pytestmark = pytest.mark.usefixtures("one_thread")


# -- refurbishment -----------------------------------------------------------------------------------


def _refurbish_data():
    #   rows 1, 3 and 4 are LbW samples, with commands 2, 3 and 0
    return make_data([0, 1, 0, 1, 1, 0], command=[0, 2, 1, 3, 0, 1], k=3)


def test_refurbished_labels_blend_the_observed_ones_with_the_ego_models(devices) -> None:
    data = _refurbish_data()
    dataset = FakeBevDataset(data, Source.BOTH, wp_noise=0.5, bev=BevConfig(**BEV))
    FakeBevDataset.made = []
    rows, labels = _with_fake_dataset(lambda: refurbished_labels(RowNet(3), dataset, 0.25, CPU))
    assert rows.tolist() == [1, 3, 4]
    # observed (noisy): 1.5, 3.5, 4.5; the ego model's commanded head: 1 + 20, 3 + 30, 4 + 0
    expected = np.array([0.25 * 1.5 + 0.75 * 21, 0.25 * 3.5 + 0.75 * 33, 0.25 * 4.5 + 0.75 * 4])
    assert labels.dtype == np.float32 and labels.shape == (3, 3, 2)
    assert np.allclose(labels, expected[:, None, None])
    # the ego model sees the LbW samples as they were perceived: no augmentation, the same grid
    (view,) = FakeBevDataset.made
    assert view.args[0] is data and view.args[1] == Source.LBW and view.args[2] is None
    assert view.args[5] is dataset.renderer.config and view.args[7] is dataset.scenes
    assert devices == [CPU]


def _with_fake_dataset(fn):
    mp = pytest.MonkeyPatch()
    mp.setattr(bc, "BevDataset", FakeBevDataset)
    try:
        return fn()
    finally:
        mp.undo()


def _store_ego_model(cfg: TrainConfig, data, val=None) -> Path:
    """Pretend the ego stage of ``cfg`` was trained already: its folder has meta and weights."""
    folder = model_dir(model_key(cfg.ego_stage(), data, val))
    folder.mkdir(parents=True)
    (folder / "meta.json").write_text("{}")
    (folder / "model.pt").write_bytes(b"weights")
    return folder


def test_refurbishing_relabels_the_lbw_samples_with_the_stored_ego_model(
    fake_data, monkeypatch, devices
) -> None:
    cfg = TrainConfig(refurbish=0.25, wp_noise=0.5, epochs=1, sample_budget=1)
    data, val = _refurbish_data(), make_data([0], key="val-key", k=3)
    folder = _store_ego_model(cfg, data, val)  # the ego model of the same data and validation
    ego = RowNet(3)
    loaded: list[Path] = []
    monkeypatch.setattr(bc, "load_checkpoint", lambda p: loaded.append(p) or SimpleNamespace(model=ego))
    trained: list[tuple] = []
    real_train = bc.train

    def train_spy(c, d, **kw):
        trained.append((c, d, {k: v for k, v in kw.items() if k != "on_progress"}))
        return real_train(c, d, **kw)

    monkeypatch.setattr(bc, "train", train_spy)
    dataset = FakeBevDataset(data, Source.BOTH, wp_noise=0.5, bev=BevConfig(**BEV))
    seen: list = []
    meta = bc._refurbish(cfg, data, dataset, val, CPU, lambda f, m: seen.append((f, m)))
    assert trained == [(cfg.ego_stage(), data, {"val": val, "on_curve": None})]
    assert loaded == [folder / "model.pt"] and ego.moved == [CPU] and devices == [CPU]
    # each label moves 0.75 x (prediction - observation) in x and in y: 14.625, 22.125, 0.375 m
    assert meta == {
        "beta": 0.25,
        "ego_model": str(folder),
        "mean_label_change_m": round(math.sqrt(2) * 12.375, 4),
    }
    assert np.allclose(dataset.waypoints[[1, 3, 4], 0, 0], [16.125, 25.625, 4.125])
    assert np.array_equal(
        dataset.waypoints[[0, 2, 5]], data.samples.waypoints[[0, 2, 5]]
    )  # ego labels as they were
    assert seen == [(1.0, "refurbishing LbW labels")]


def test_refurbishing_a_dataset_without_lbw_samples_changes_nothing(fake_data, monkeypatch) -> None:
    cfg = TrainConfig(refurbish=0.5, epochs=1, sample_budget=1)
    data = make_data([0, 0], k=3)
    _store_ego_model(cfg, data)
    monkeypatch.setattr(bc, "load_checkpoint", lambda p: SimpleNamespace(model=RowNet(3)))
    meta = bc._refurbish(
        cfg, data, FakeBevDataset(data, bev=BevConfig(**BEV)), None, "cpu", lambda f, m: None
    )
    assert meta["mean_label_change_m"] == 0.0
