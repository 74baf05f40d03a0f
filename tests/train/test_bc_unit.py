"""Behaviour cloning, fast: the config's rules, model keys and stored models, the losses, the
metrics, refurbished labels, the training loop's bookkeeping and ``train`` end to end, on tiny
hand-built datasets.

``BevDataset`` is replaced by :class:`FakeBevDataset`, which serves hand-built samples with a 16 x 16
BEV (no town, no rendering); the loop's arithmetic is checked with :class:`LineNet`, a "network"
of two numbers whose every output is one of them. Adam moves a parameter whose gradient keeps its
sign by exactly the learning rate each step, so the parameter after a run is the sum of the
learning rates the schedule gave, and each loss is known in advance. The slow tests in
tests/test_train.py train real networks on collected data.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from torch import nn

from lbw.artifacts import config_dict, config_hash
from lbw.bev.render import BevConfig
from lbw.data.store import StoredDataset
from lbw.data.torch_dataset import AugmentConfig, Source
from lbw.model.checkpoint import load_checkpoint, save_checkpoint
from lbw.model.waypoint_net import ModelConfig, WaypointNet, parameter_count
from lbw.perception.ego import EgoPerception
from lbw.train import bc
from lbw.train.bc import (
    TrainConfig,
    TrainResult,
    Variant,
    WatchedLoss,
    dataset_bev,
    evaluate,
    model_dir,
    model_key,
    model_key_for,
    refurbished_labels,
    resolve_device,
    stored_model,
    train,
    waypoint_losses,
)

BEV = {"size": 16, "resolution": 0.5, "behind": 2.0}
CPU = torch.device("cpu")


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """Tiny networks run fastest on one thread, and a process that never started torch's thread
    pool can be forked safely (mutmut forks one per mutant)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def make_data(source, *, command=None, waypoints=None, speed=None, key="train-key", path="/data/train", k=5):
    n = len(source)
    if waypoints is None:  # row r's label: k points (r, r)
        waypoints = np.repeat(np.arange(n, dtype=np.float32)[:, None, None], k, 1).repeat(2, 2)
    samples = SimpleNamespace(
        source=np.asarray(source, np.int8),
        command=np.zeros(n, np.int64) if command is None else np.asarray(command, np.int64),
        waypoints=np.asarray(waypoints, np.float32),
        speed=np.full(n, 3.0, np.float32) if speed is None else np.asarray(speed, np.float32),
    )
    meta = {"key": key, "config": {"bev": dict(BEV), "drive": {"town": "Town01"}}}
    return StoredDataset(Path(path), meta, None, samples)


class FakeBevDataset:
    """Stands in for :class:`lbw.data.torch_dataset.BevDataset` (same arguments): items are
    hand-built; the BEV's first cell holds the sample's row, so a stand-in network can tell the
    samples apart. ``wp_noise`` shifts the LbW labels by that much (the real one draws noise);
    ``keep_stopped`` < 1 leaves the last row out (the real one draws which stopped samples)."""

    made: list[FakeBevDataset] = []

    def __init__(
        self,
        data,
        source=Source.BOTH,
        augment=None,
        wp_noise=0.0,
        seed=0,
        bev=None,
        keep_stopped=1.0,
        scenes=None,
    ):
        self.args = (data, source, augment, wp_noise, seed, bev, keep_stopped, scenes)
        self.data, self.source = data, Source(source)
        s = data.samples
        want = {Source.EGO: [0], Source.LBW: [1], Source.BOTH: [0, 1]}[self.source]
        self.all_rows = np.nonzero(np.isin(s.source, want))[0]
        self.rows = self.all_rows if keep_stopped == 1.0 else self.all_rows[:-1]
        self.waypoints = s.waypoints.copy()
        self.waypoints[s.source == 1] += wp_noise
        self.renderer = SimpleNamespace(config=bev)
        self.scenes = scenes if scenes is not None else object()
        self.size = bev.size if bev is not None else 16
        self.epochs: list[int] = []
        self.loaders: list[tuple] = []
        self.epoch_rows = None  # epoch -> rows, to make epochs of different sizes
        FakeBevDataset.made.append(self)

    def set_epoch(self, epoch: int) -> None:
        self.epochs.append(epoch)
        if self.epoch_rows is not None:
            self.rows = self.epoch_rows(epoch)

    def relabel(self, rows, waypoints) -> None:
        self.waypoints[rows] = waypoints

    def __len__(self) -> int:
        return len(self.rows)

    def batch(self, rows: np.ndarray) -> dict[str, torch.Tensor]:
        s, n = self.data.samples, len(rows)
        bev = torch.zeros(n, 7, self.size, self.size)
        bev[:, 0, 0, 0] = torch.from_numpy(rows.astype(np.float32))
        bev[:, 1:] = 0.1
        return {
            "bev": bev,
            "visibility": torch.zeros(n, 1, self.size, self.size),
            "speed": torch.from_numpy(s.speed[rows]),
            "command": torch.from_numpy(s.command[rows]),
            "waypoints": torch.from_numpy(self.waypoints[rows]),
            "source": torch.from_numpy(s.source[rows].astype(np.int64)),
            "index": torch.from_numpy(rows.copy()),
        }

    def loader(self, batch_size=64, shuffle=True, seed=0, workers=0):
        self.loaders.append((batch_size, shuffle, seed))
        order = self.rows
        if shuffle:
            order = order[torch.randperm(len(order), generator=torch.Generator().manual_seed(seed)).numpy()]
        for i in range(0, len(order), batch_size):
            yield self.batch(order[i : i + batch_size])


@pytest.fixture
def fake_data(monkeypatch, tmp_path):
    monkeypatch.setenv("LBW_RUNS_DIR", str(tmp_path / "runs"))
    FakeBevDataset.made = []
    monkeypatch.setattr(bc, "BevDataset", FakeBevDataset)
    monkeypatch.setattr(bc, "code_version", lambda: {"commit": "unit"})
    return FakeBevDataset.made


@pytest.fixture
def devices(monkeypatch) -> list:
    """The device every batch is moved to."""
    seen: list = []
    to = bc._to

    def spy(batch, device):
        seen.append(device)
        return to(batch, device)

    monkeypatch.setattr(bc, "_to", spy)
    return seen


class Ticks:
    """``time.perf_counter`` that moves on by ``dt`` each time it is read."""

    def __init__(self, dt: float) -> None:
        self.now, self.dt = 0.0, dt

    def perf_counter(self) -> float:
        self.now += self.dt
        return self.now


class LineNet(nn.Module):
    """Every waypoint of every head is ``p``; the speed head says ``q``."""

    def __init__(self, q: float = 0.0, k: int = 2) -> None:
        super().__init__()
        self.p = nn.Parameter(torch.tensor(0.0))
        self.q = nn.Parameter(torch.tensor(q))
        self.config = SimpleNamespace(waypoints=k)
        self.k = k
        self.speeds: list[torch.Tensor] = []  # the speed input of each decode
        self.inputs: list[tuple] = []  # (bev, visibility) of each encode

    def encode(self, bev, visibility):
        self.inputs.append((bev, visibility))
        return bev[:, :1, 0, 0]

    def decode(self, features, speed):
        self.speeds.append(speed.clone())
        return self.p.expand(len(features), 4, self.k, 2)

    def predicted_speed(self, features):
        return self.q.expand(len(features))

    def forward(self, bev, visibility, speed):
        return self.decode(self.encode(bev, visibility), speed)


class HeadNet(LineNet):
    """Head c says p + c everywhere."""

    def decode(self, features, speed):
        self.speeds.append(speed.clone())
        heads = torch.arange(4.0)[None, :, None, None]
        return (self.p + heads).expand(len(features), 4, self.k, 2)


class RowNet(nn.Module):
    """Head c of the sample in row r says r + 10 c everywhere (the row is in its BEV)."""

    def __init__(self, k: int) -> None:
        super().__init__()
        self.config = SimpleNamespace(waypoints=k)
        self.moved: list = []  # the devices it was moved to

    def to(self, *args, **kwargs):
        self.moved.append(args[0] if args else kwargs.get("device"))
        return super().to(*args, **kwargs)

    def forward(self, bev, visibility, speed):
        row = bev[:, 0, 0, 0]
        heads = 10.0 * torch.arange(4.0)
        return (row[:, None] + heads)[:, :, None, None].expand(-1, 4, self.config.waypoints, 2)


class ConstNet(nn.Module):
    """Head c says c everywhere, whatever the sample."""

    def __init__(self, k: int) -> None:
        super().__init__()
        self.config = SimpleNamespace(waypoints=k)

    def forward(self, bev, visibility, speed):
        return torch.arange(4.0)[None, :, None, None].expand(len(bev), 4, self.config.waypoints, 2)


# -- the config ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kw, message",
    [
        (
            dict(refurbish=0.5, init="abc"),
            "refurbishment trains from scratch; it cannot start from an init model",
        ),
        (dict(refurbish=-0.01), "refurbish beta must be in [0, 1], got -0.01"),
        (dict(refurbish=1.01), "refurbish beta must be in [0, 1], got 1.01"),
        (
            dict(variant=Variant.EGO, refurbish=0.5),
            "refurbishment relabels LbW samples; the ego variant has none",
        ),
        (dict(wp_noise=-0.1), "wp_noise must be >= 0 m, got -0.1"),
        (dict(keep_stopped=0.0), "keep_stopped must be in (0, 1], got 0.0"),
        (dict(keep_stopped=1.5), "keep_stopped must be in (0, 1], got 1.5"),
        (dict(epochs=0), "epochs must be >= 1, got 0"),
        (dict(speed_input=True, speed_loss=-1.0), "speed_loss must be >= 0, got -1.0"),
        (dict(speed_input=True, speed_loss=math.inf), "speed_loss must be >= 0, got inf"),
        (dict(speed_input=True, speed_loss=math.nan), "speed_loss must be >= 0, got nan"),
        (dict(speed_input=True, speed_dropout=1.0), "speed_dropout must be in [0, 1), got 1.0"),
        (dict(speed_input=True, speed_dropout=-0.1), "speed_dropout must be in [0, 1), got -0.1"),
        (dict(speed_loss=0.5), "speed_loss and speed_dropout act on the speed input: set speed_input too"),
        (dict(speed_dropout=0.5), "speed_loss and speed_dropout act on the speed input: set speed_input too"),
    ],
)
def test_a_config_that_breaks_a_rule_says_which(kw, message) -> None:
    with pytest.raises(ValueError) as err:
        TrainConfig(**kw)
    assert str(err.value) == message


@pytest.mark.parametrize(
    "kw",
    [
        {},
        dict(init="abc"),
        dict(refurbish=0.0),
        dict(refurbish=0.5),
        dict(refurbish=1.0),
        dict(variant=Variant.EGO),
        dict(wp_noise=0.0),
        dict(wp_noise=0.5),
        dict(keep_stopped=1.0),
        dict(keep_stopped=0.5),
        dict(epochs=1),
        dict(speed_input=True, speed_loss=0.0),
        dict(speed_input=True, speed_loss=0.5, speed_dropout=0.99),
        dict(speed_input=True, speed_dropout=0.5),
    ],
)
def test_configs_within_the_rules_are_accepted(kw) -> None:
    assert TrainConfig(**kw) == TrainConfig(**kw)


def test_the_model_config_follows_the_variant_and_the_speed_options() -> None:
    bev = BevConfig(**BEV)
    grid = dict(bev_size=16, bev_resolution=0.5, bev_behind=2.0)
    assert TrainConfig(variant=Variant.EGO).model_config(bev) == ModelConfig(**grid)
    assert TrainConfig(variant=Variant.LBW_EARLY).model_config(bev) == ModelConfig(fusion="early", **grid)
    assert TrainConfig(variant=Variant.LBW_LATE, speed_input=True, speed_loss=0.5).model_config(
        bev
    ) == ModelConfig(fusion="late", speed_input=True, speed_head=True, **grid)
    assert TrainConfig(speed_input=True).model_config(bev) == ModelConfig(speed_input=True, **grid)


def test_the_ego_stage_keeps_everything_but_what_makes_it_lbw() -> None:
    cfg = TrainConfig(
        variant=Variant.LBW_LATE,
        seed=7,
        epochs=3,
        batch_size=16,
        lr=0.01,
        refurbish=0.5,
        wp_noise=0.3,
        watched_loss=WatchedLoss.MIN_OVER_COMMANDS,
        keep_stopped=0.4,
    )
    assert cfg.ego_stage() == TrainConfig(
        variant=Variant.EGO, seed=7, epochs=3, batch_size=16, lr=0.01, keep_stopped=0.4
    )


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
        "config": {"variant": "lbw"},
        "train_samples": 10,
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


def test_devices(monkeypatch) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == torch.device("cpu")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert resolve_device("auto") == torch.device("cuda")
    assert resolve_device("meta") == torch.device("meta") and resolve_device("cpu") == CPU


# -- losses and metrics ---------------------------------------------------------------------------


def test_batches_move_to_the_device_with_the_bev_channels_last() -> None:
    batch = FakeBevDataset(make_data([0, 1]), bev=BevConfig(**BEV)).batch(np.array([0, 1]))
    moved = bc._to(batch, CPU)
    assert set(moved) == set(batch)
    assert moved["bev"].is_contiguous(memory_format=torch.channels_last)
    assert not batch["bev"].is_contiguous(memory_format=torch.channels_last)
    assert all(torch.equal(moved[k], batch[k]) for k in batch)
    meta = bc._to(batch, torch.device("meta"))
    assert {v.device.type for v in meta.values()} == {"meta"}


def _head_batch():
    # targets: (1, 1) and (1, 3) for both samples; head h says h everywhere, so its L1 is
    # (|h-1| + |h-1| + |h-1| + |h-3|) / 4: 1.5, 0.5, 1.0, 1.5 for heads 0..3
    return {
        "waypoints": torch.tensor([[[1.0, 1.0], [1.0, 3.0]]] * 2),
        "command": torch.tensor([2, 3]),
        "source": torch.tensor([0, 1]),  # an ego sample, an LbW sample
    }


def test_waypoint_losses_of_the_commanded_head_or_the_best_one() -> None:
    pred = torch.arange(4.0)[None, :, None, None].expand(2, 4, 2, 2)
    batch = _head_batch()
    assert torch.allclose(waypoint_losses(pred, batch, WatchedLoss.INFERRED), torch.tensor([1.0, 1.5]))
    # LAV's loss for the watched sample only: its best head (1)
    assert torch.allclose(
        waypoint_losses(pred, batch, WatchedLoss.MIN_OVER_COMMANDS), torch.tensor([1.0, 0.5])
    )


def test_the_batch_loss_adds_the_speed_head(monkeypatch) -> None:
    batch = {
        **_head_batch(),
        "bev": torch.ones(2, 7, 2, 2),
        "visibility": torch.zeros(2, 1, 2, 2),
        "speed": torch.tensor([4.0, 6.0]),
    }
    net = HeadNet(q=1.0)
    g = torch.Generator().manual_seed(0)
    assert bc._batch_loss(net, batch, TrainConfig(), g).item() == pytest.approx(1.25)
    lav = TrainConfig(watched_loss=WatchedLoss.MIN_OVER_COMMANDS)
    assert bc._batch_loss(net, batch, lav, g).item() == pytest.approx(0.75)
    assert net.inputs[0][0] is batch["bev"] and net.inputs[0][1] is batch["visibility"]
    assert torch.equal(net.speeds[0], batch["speed"])  # no dropout: the speed as it is
    # + 0.5 x the speed head's L1: (|1 - 4| + |1 - 6|) / 2 = 4
    speed = TrainConfig(speed_input=True, speed_loss=0.5)
    assert bc._batch_loss(net, batch, speed, g).item() == pytest.approx(1.25 + 2.0)


def test_the_batch_loss_stays_on_the_batchs_device() -> None:
    meta = torch.device("meta")
    batch = {
        **_head_batch(),
        "bev": torch.ones(2, 7, 2, 2),
        "visibility": torch.zeros(2, 1, 2, 2),
        "speed": torch.tensor([4.0, 6.0]),
    }
    batch = {k: v.to(meta) for k, v in batch.items()}
    cfg = TrainConfig(speed_input=True, speed_loss=0.5, speed_dropout=0.5)  # the dropout mask moves too
    loss = bc._batch_loss(LineNet().to(meta), batch, cfg, torch.Generator().manual_seed(0))
    assert loss.device == meta and loss.shape == ()


def test_evaluation_metrics_overall_and_per_command(devices) -> None:
    # head c says c everywhere; rows 0, 1, 3, 4 are ego samples, row 2 an LbW one (not evaluated)
    targets = [
        [[0, 0], [0, 0], [3, 4.1]],  # command 0: |err| 7.1 / 6; distances 0, 0, 5.0804
        [[1, 1], [1, 1], [1, 1]],  # command 1: exact
        [[9, 9], [9, 9], [9, 9]],  # the LbW sample
        [[1, 2], [1, 1], [2, 1]],  # command 1: 2 / 6; distances 1, 0, 1
        [[2, 2], [2, 5], [2, 2]],  # command 2: 3 / 6; distances 0, 3, 0
    ]
    data = make_data([0, 0, 1, 0, 0], command=[0, 1, 3, 1, 2], waypoints=targets, k=3)
    metrics = evaluate(ConstNet(3), FakeBevDataset(data, Source.EGO, bev=BevConfig(**BEV)), CPU)
    d0 = math.hypot(3, 4.1)
    assert metrics == {
        "l1": round((7.1 / 6 + 0 + 2 / 6 + 3 / 6) / 4, 4),  # 0.5042
        "ade": round((d0 + 2 + 3) / 12, 4),  # 0.84
        "fde": round((d0 + 1) / 4, 4),  # 1.5201
        "samples": 4,
        "l1_per_command": {"0": 1.1833, "1": 0.1667, "2": 0.5},
    }
    assert devices == [CPU]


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
    meta = bc._refurbish(cfg, data, dataset, val, "cpu", lambda f, m: seen.append((f, m)))
    assert trained == [(cfg.ego_stage(), data, {"val": val, "device": "cpu"})]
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


# -- the training loop ----------------------------------------------------------------------------


def _fit(net, dataset, cfg, val=None, monkeypatch=None, dt=0.03):
    progress: list[tuple] = []
    seeds: list[int] = []
    batch_loss = bc._batch_loss

    def spy(model, b, c, dropout):
        seeds.append(dropout.initial_seed())
        return batch_loss(model, b, c, dropout)

    monkeypatch.setattr(bc, "_batch_loss", spy)
    monkeypatch.setattr(bc, "time", Ticks(dt))
    stats = bc._fit(net, dataset, cfg, CPU, val, lambda f, m: progress.append((f, m)))
    return stats, progress, seeds


def test_the_loss_curve_and_the_progress_average_the_last_steps(monkeypatch) -> None:
    # 80 samples in batches of 2: one epoch of 40 steps at a constant 0.01237. Every label is 10,
    # so the loss before step j is 10 - 0.01237 (j - 1)
    lr = 0.01237
    data = make_data([0] * 80, waypoints=np.full((80, 2, 2), 10.0), k=2)
    dataset = FakeBevDataset(data, Source.EGO, bev=BevConfig(**BEV))
    cfg = TrainConfig(variant=Variant.EGO, epochs=1, sample_budget=160, batch_size=2, lr=lr, lr_final=1.0)
    net = LineNet()
    stats, progress, _ = _fit(net, dataset, cfg, None, monkeypatch)
    assert stats["epochs"] == 1 and stats["steps"] == 40
    assert net.p.item() == pytest.approx(40 * lr, abs=1e-5)
    # every 10 steps the mean of the last 10 losses: 10 - lr x 4.5, 14.5, 24.5, 34.5
    assert stats["loss_curve"] == [9.9443, 9.8206, 9.6969, 9.5732]
    # every 20 steps the fraction done and the mean of the last 20: 10 - lr x 9.5, 29.5
    assert progress == [(0.5, "epoch 1/1 step 20 loss 9.882"), (1.0, "epoch 1/1 step 40 loss 9.635")]
    assert stats["history"] == [{"epoch": 1, "train_l1": 9.7588}]  # 10 - lr x 19.5
    assert stats["samples_per_s"] == 2666.7  # 80 samples in 0.03 s


def test_each_epoch_redraws_its_samples_and_is_validated(monkeypatch, devices) -> None:
    # 8 samples of batch 2 for ceil(75 / 8) = 10 epochs of 4 steps at a constant 0.01237
    lr = 0.01237
    data = make_data([0] * 8, waypoints=np.full((8, 2, 2), 10.0), k=2)
    dataset = FakeBevDataset(data, Source.EGO, bev=BevConfig(**BEV))
    val = FakeBevDataset(
        make_data([0] * 3, waypoints=np.full((3, 2, 2), 10.0), k=2), Source.EGO, bev=BevConfig(**BEV)
    )
    cfg = TrainConfig(variant=Variant.EGO, seed=3, sample_budget=75, batch_size=2, lr=lr, lr_final=1.0)
    net = LineNet()
    stats, progress, seeds = _fit(net, dataset, cfg, val, monkeypatch)
    assert stats["epochs"] == 10 and stats["steps"] == 40
    # each epoch: its mean loss, then the validation L1 after it (10 - p)
    assert stats["history"] == [
        {
            "epoch": e + 1,
            "train_l1": round(10 - lr * (4 * e + 1.5), 4),
            "val_l1": round(10 - lr * 4 * (e + 1), 4),
        }
        for e in range(10)
    ]
    assert stats["history"][0] == {"epoch": 1, "train_l1": 9.9814, "val_l1": 9.9505}
    # the recent losses are the epoch's: steps 17-20 and 37-40
    assert progress == [(0.5, "epoch 5/10 step 20 loss 9.784"), (1.0, "epoch 10/10 step 40 loss 9.536")]
    assert stats["samples_per_s"] == 266.7  # 80 samples in 10 epochs of 0.03 s
    assert dataset.epochs == list(range(10))
    assert dataset.loaders == [(2, True, 3000 + e) for e in range(10)]  # shuffled by (seed, epoch)
    assert seeds == [3007 + e for e in range(10) for _ in range(4)]  # dropout draws: a seed of their own
    assert all(bool((s == 3.0).all()) for s in net.speeds)  # no dropout: the speed as it is
    assert devices == [CPU] * 50  # 40 batches to train on, 10 to validate


def test_the_learning_rate_decays_to_its_floor_and_stays_there(monkeypatch) -> None:
    # epoch 0 has 2 samples, epoch 1 six: 2 steps planned, 4 taken. Cosine from 1 to 0.1 over the
    # plan: factors 1, 0.55, 0.1, then 0.1 past it
    data = make_data([0] * 6, waypoints=np.full((6, 2, 2), 10.0), k=2)
    dataset = FakeBevDataset(data, Source.EGO, bev=BevConfig(**BEV))
    dataset.epoch_rows = lambda e: np.arange(2) if e == 0 else np.arange(6)
    dataset.rows = np.arange(2)
    net = LineNet()
    cfg = TrainConfig(variant=Variant.EGO, epochs=2, sample_budget=2, batch_size=2, lr=0.1, lr_final=0.1)
    stats, _, _ = _fit(net, dataset, cfg, None, monkeypatch)
    assert stats["steps"] == 4 and net.p.item() == pytest.approx(0.1 + 0.055 + 0.01 + 0.01, abs=1e-6)
    assert stats["history"] == [{"epoch": 1, "train_l1": 10.0}, {"epoch": 2, "train_l1": 9.86}]


def test_one_epoch_is_enough_for_a_small_budget(monkeypatch) -> None:
    dataset = FakeBevDataset(
        make_data([0] * 4, waypoints=np.full((4, 2, 2), 10.0), k=2), Source.EGO, bev=BevConfig(**BEV)
    )
    stats, _, _ = _fit(
        LineNet(), dataset, TrainConfig(variant=Variant.EGO, sample_budget=2, batch_size=4), None, monkeypatch
    )
    assert stats["epochs"] == 1 and stats["steps"] == 1


def test_the_speed_head_and_dropout(monkeypatch) -> None:
    # 16 samples at 5 m/s, labels 10, batches of 8: two steps. Loss = |p - 10| + 0.5 |q - 5|
    n = 16
    data = make_data([0] * n, waypoints=np.full((n, 2, 2), 10.0), speed=np.full(n, 5.0), k=2)
    cfg = TrainConfig(
        variant=Variant.EGO,
        epochs=1,
        sample_budget=16,
        batch_size=8,
        lr=0.1,
        lr_final=1.0,
        speed_input=True,
        speed_loss=0.5,
        speed_dropout=0.5,
    )
    masks = []
    for global_seed in (1, 2):  # the global generator plays no part
        torch.manual_seed(global_seed)
        net = LineNet(q=1.0)
        dataset = FakeBevDataset(data, Source.EGO, bev=BevConfig(**BEV))
        stats, _, _ = _fit(net, dataset, cfg, None, monkeypatch)
        # step 1: 10 + 0.5 x 4; step 2: 9.9 + 0.5 x 3.9 (p and q both moved by 0.1)
        assert stats["history"] == [{"epoch": 1, "train_l1": round((12.0 + 11.85) / 2, 4)}]
        speeds = torch.cat(net.speeds)
        assert set(speeds.tolist()) == {0.0, 5.0}  # some samples do not see their speed
        masks.append(speeds)
    assert torch.equal(masks[0], masks[1])


def test_a_draw_equal_to_the_dropout_keeps_the_speed(monkeypatch) -> None:
    # the first draw of epoch 0 (generator seed 0 x 1000 + 0 + 7) as the dropout: kept, P(keep) = 1 - p
    p = torch.rand(1, generator=torch.Generator().manual_seed(7)).item()
    cfg = TrainConfig(
        variant=Variant.EGO, epochs=1, sample_budget=1, batch_size=1, speed_input=True, speed_dropout=p
    )
    dataset = FakeBevDataset(make_data([0], waypoints=np.full((1, 2, 2), 10.0), speed=[5.0], k=2), Source.EGO)
    net = LineNet()
    _fit(net, dataset, cfg, None, monkeypatch)
    assert net.speeds[0].tolist() == [5.0]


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

    def spy(model, dataset, c, dev, val_set, progress):  # what the loop reports, at half way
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

    def skip(model, dataset, cfg, dev, val_set, progress):
        weight = model.bev_backbone[0][0].weight
        seen.append((weight.device, dev, weight.is_contiguous(memory_format=torch.channels_last), val_set))
        model.to_empty(device="cpu")
        return {"epochs": 1, "steps": 0, "samples_per_s": 0.0, "history": [], "loss_curve": []}

    monkeypatch.setattr(bc, "_fit", skip)
    result = train(TrainConfig(variant=Variant.EGO), _train_data(), device="meta")
    assert seen == [(torch.device("meta"), torch.device("meta"), True, None)]
    # without a validation set: no validation
    meta = result.meta
    assert (meta["device"], meta["val"], meta["val_dataset"]) == ("meta", None, None)
    assert result.checkpoint.is_file() and result.summary()["val_l1"] is None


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
