"""The stand-ins of the fast behaviour-cloning tests (tests/train/test_bc_*.py).

``BevDataset`` is replaced by :class:`FakeBevDataset`, which serves hand-built samples with a 16 x 16
BEV (no town, no rendering); the loop's arithmetic is checked with :class:`LineNet`, a "network"
of two numbers whose every output is one of them. Adam moves a parameter whose gradient keeps its
sign by exactly the learning rate each step, so the parameter after a run is the sum of the
learning rates the schedule gave, and each loss is known in advance.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch
from torch import nn

from lbw.data.store import StoredDataset
from lbw.data.torch_dataset import Source
from lbw.train import bc

BEV = {"size": 16, "resolution": 0.5, "behind": 2.0}
CPU = torch.device("cpu")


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


def _fit(net, dataset, cfg, val=None, monkeypatch=None, dt=0.03, on_curve=None):
    progress: list[tuple] = []
    seeds: list[int] = []
    batch_loss = bc._batch_loss

    def spy(model, b, c, dropout):
        seeds.append(dropout.initial_seed())
        return batch_loss(model, b, c, dropout)

    monkeypatch.setattr(bc, "_batch_loss", spy)
    monkeypatch.setattr(bc, "time", Ticks(dt))
    stats = bc._fit(net, dataset, cfg, CPU, val, lambda f, m: progress.append((f, m)), on_curve)
    return stats, progress, seeds
