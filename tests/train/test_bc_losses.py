"""Behaviour cloning, fast: batches on the device, the waypoint and speed losses, the evaluation
metrics (:class:`bc_fakes.LineNet` and friends give outputs known in advance)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from bc_fakes import BEV, CPU, ConstNet, FakeBevDataset, HeadNet, LineNet, make_data

from lbw.bev.render import BevConfig
from lbw.data.torch_dataset import Source
from lbw.train import bc
from lbw.train.bc import TrainConfig, WatchedLoss, evaluate, waypoint_losses

pytestmark = pytest.mark.usefixtures("one_thread")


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
