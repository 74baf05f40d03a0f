"""Behaviour cloning, fast: the training loop's bookkeeping (the loss curve and the progress, the
epochs, the learning-rate schedule, the speed head and its dropout) with :class:`bc_fakes.LineNet`,
whose parameter after a run is the sum of the learning rates the schedule gave."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from bc_fakes import BEV, CPU, FakeBevDataset, LineNet, _fit, make_data

from lbw.bev.render import BevConfig
from lbw.data.torch_dataset import Source
from lbw.train.bc import TrainConfig, Variant

pytestmark = pytest.mark.usefixtures("one_thread")


# -- the training loop ----------------------------------------------------------------------------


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


def test_the_curve_is_reported_at_each_point_and_each_epoch_as_copies(monkeypatch) -> None:
    """What a job's live curve gets: a report per loss point (10 steps) and per epoch row, each
    a copy of the curve so far, the last one the run's own curve and history."""
    data = make_data([0] * 40, waypoints=np.full((40, 2, 2), 10.0), k=2)
    dataset = FakeBevDataset(data, Source.EGO, bev=BevConfig(**BEV))
    cfg = TrainConfig(variant=Variant.EGO, epochs=2, batch_size=2, lr=0.01, lr_final=1.0)
    reports: list[dict] = []
    stats, _, _ = _fit(LineNet(), dataset, cfg, None, monkeypatch, on_curve=reports.append)
    shape = [(len(r["loss_curve"]), len(r["history"])) for r in reports]
    assert shape == [(1, 0), (2, 0), (2, 1), (3, 1), (4, 1), (4, 2)]  # 20 steps an epoch
    assert reports[-1] == {
        "stage": "model",
        "loss_curve": stats["loss_curve"],
        "loss_curve_every": 10,
        "history": stats["history"],
        "epochs": 2,
        "steps_total": 40,
    }
    assert reports[0]["loss_curve"] == stats["loss_curve"][:1]  # a copy: later points did not reach it
    assert (
        reports[2]["history"] == stats["history"][:1] and reports[2]["history"][0] is not stats["history"][0]
    )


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
