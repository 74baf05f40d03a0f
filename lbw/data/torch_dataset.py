"""A torch ``Dataset`` over a stored collection: ego samples, LbW samples or both, BEVs rendered
on the fly from the perception records, with LBC's augmentation.

Augmentation moves the viewer, not the picture: a lateral shift of up to ``shift`` metres and a
rotation of up to ``rotation`` degrees (uniform), the BEV is rendered from the moved pose (so no
borders appear) and the waypoints are re-expressed in the moved frame. The draws of an epoch are
made for all samples at once from (seed, epoch), so runs are reproducible with any number of
loader workers; call :meth:`BevDataset.set_epoch` at each epoch.
``wp_noise`` adds fixed Gaussian noise [m] to the LbW labels (the refurbishment study).

``keep_stopped`` < 1 thins out samples of a vehicle that stands and keeps standing (slower than
``STOPPED_SPEED`` now and within ``STOPPED_TRAVEL`` of its place at the horizon): in dense traffic
they are almost half of all samples, and a model trained on them learns that a car at rest stays
at rest (behaviour cloning's inertia problem) and never drives off. A fresh subset is drawn each
epoch, so over a run every sample is seen.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from lbw.bev.render import NUM_CHANNELS, NUM_PLANES, BevConfig, BevRenderer
from lbw.data.samples import EGO, LBW, PerceivedScenes
from lbw.data.store import StoredDataset
from lbw.geometry import compose, world_to_local
from lbw.sim.town import load_town


class Source(enum.StrEnum):
    EGO = "ego"
    LBW = "lbw"
    BOTH = "both"


@dataclass(frozen=True)
class AugmentConfig:
    shift: float = 1.0  # [m] largest lateral shift
    rotation: float = 5.0  # [deg] largest rotation


STOPPED_SPEED = 0.5  # [m/s]
STOPPED_TRAVEL = 1.0  # [m] from the viewer to its last waypoint


def stopped_samples(speed: np.ndarray, waypoints: np.ndarray) -> np.ndarray:
    """``(S,)`` bool: standing now and still standing at the end of the horizon."""
    return (speed < STOPPED_SPEED) & (np.linalg.norm(waypoints[:, -1], axis=-1) < STOPPED_TRAVEL)


class BevDataset(Dataset):
    """Items are dicts: ``bev`` (7, H, W) float32, ``visibility`` (1, H, W) float32, ``speed`` ()
    float32 [m/s], ``command`` () int64, ``waypoints`` (K, 2) float32 [m], ``source`` () int64
    (0 ego, 1 LbW), ``index`` () int64 row in the stored samples."""

    def __init__(
        self,
        data: StoredDataset,
        source: Source | str = Source.BOTH,
        augment: AugmentConfig | None = None,
        wp_noise: float = 0.0,
        seed: int = 0,
        bev: BevConfig | None = None,
        keep_stopped: float = 1.0,
        scenes: PerceivedScenes | None = None,
    ):
        self.data = data
        self.source = Source(source)
        self.augment = augment
        self.seed = seed
        s = data.samples
        self.renderer = BevRenderer(load_town(data.meta["config"]["drive"]["town"]), bev)
        self.scenes = scenes or PerceivedScenes(data.log)  # share one when viewing the same data twice
        want = {Source.EGO: [EGO], Source.LBW: [LBW], Source.BOTH: [EGO, LBW]}[self.source]
        self.all_rows = np.nonzero(np.isin(s.source, want))[0]
        self.rows = self.all_rows
        self.keep_stopped = keep_stopped
        self.waypoints = s.waypoints.copy()
        if wp_noise > 0:
            noise = (
                np.random.default_rng([seed, 7]).normal(0.0, wp_noise, s.waypoints.shape).astype(np.float32)
            )
            self.waypoints[s.source == LBW] += noise[s.source == LBW]
        self.set_epoch(0)

    def set_epoch(self, epoch: int) -> None:
        """Draw this epoch's augmentation for every sample at once (one generator per (seed,
        epoch), so the draws do not depend on loader workers or item order); thin out the
        stopped samples when ``keep_stopped`` < 1."""
        self.epoch = epoch
        s = self.data.samples
        pose, wp = s.pose, self.waypoints
        if self.keep_stopped < 1.0:
            rows = self.all_rows
            stopped = stopped_samples(s.speed[rows], wp[rows])
            keep = np.random.default_rng([self.seed, epoch, 13]).random(len(rows)) < self.keep_stopped
            self.rows = rows[~stopped | keep]
        if self.augment is None:
            self._pose, self._wp = pose, wp
            return
        g = np.random.default_rng([self.seed, epoch, 11])
        n = len(s)
        shift = g.uniform(-self.augment.shift, self.augment.shift, n)  # [m] to the viewer's left
        turn = np.radians(g.uniform(-self.augment.rotation, self.augment.rotation, n))
        delta = np.stack([np.zeros(n), shift, turn], -1)  # the move, in each viewer's frame
        self._pose = compose(pose, delta)
        self._wp = world_to_local(wp, delta).astype(np.float32)  # labels in the moved frame

    def relabel(self, rows: np.ndarray, waypoints: np.ndarray) -> None:
        """Replace the labels ``(n, K, 2)`` [m] of stored sample ``rows`` (refurbishment), before
        augmentation; this epoch's draws are kept."""
        self.waypoints[rows] = waypoints
        self.set_epoch(self.epoch)

    def __len__(self) -> int:
        return len(self.rows)

    def render(self, row: int, pose: np.ndarray | None = None) -> np.ndarray:
        """``(8, H, W)`` uint8 planes of sample ``row`` from its pose (or ``pose``)."""
        pose = self.data.samples.pose[row] if pose is None else pose
        return self.renderer.render(pose, self.scenes.sample(self.data.samples, row))

    def viewpoint(self, row: int) -> tuple[np.ndarray, np.ndarray]:
        """The (augmented) viewer pose ``(3,)`` and waypoints ``(K, 2)`` of sample ``row`` this
        epoch."""
        return self._pose[row], self._wp[row]

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return {key: value[0] for key, value in self.__getitems__([i]).items()}

    def __getitems__(self, indices: list[int]) -> dict[str, torch.Tensor]:
        """A whole batch at once (the DataLoader's batched fetch; pair it with
        :func:`keep_batch` as ``collate_fn``): the same keys as an item, with a leading batch
        dimension. Rendering into one buffer and converting once is what makes this fast."""
        rows = self.rows[np.asarray(indices, dtype=np.int64)]
        size = self.renderer.config.size
        planes = np.empty((len(rows), NUM_PLANES, size, size), np.uint8)
        for k, row in enumerate(rows.tolist()):
            self.renderer.render(self._pose[row], self.scenes.sample(self.data.samples, row), planes[k])
        x = torch.from_numpy(planes).float()
        s = self.data.samples
        return {
            "bev": x[:, :NUM_CHANNELS],
            "visibility": x[:, NUM_CHANNELS:NUM_PLANES],
            "speed": torch.from_numpy(s.speed[rows].astype(np.float32)),
            "command": torch.from_numpy(s.command[rows].astype(np.int64)),
            "waypoints": torch.from_numpy(np.ascontiguousarray(self._wp[rows], dtype=np.float32)),
            "source": torch.from_numpy(s.source[rows].astype(np.int64)),
            "index": torch.from_numpy(rows.copy()),
        }

    def loader(
        self, batch_size: int = 64, shuffle: bool = True, seed: int = 0, workers: int = 0
    ) -> DataLoader:
        """A DataLoader that fetches whole batches through :meth:`__getitems__`."""
        g = torch.Generator().manual_seed(seed)
        return DataLoader(
            self,
            batch_size=batch_size,
            shuffle=shuffle,
            generator=g,
            num_workers=workers,
            collate_fn=keep_batch,
        )


def keep_batch(batch: Any) -> Any:
    """``collate_fn`` for batches that :meth:`BevDataset.__getitems__` already assembled."""
    return batch
