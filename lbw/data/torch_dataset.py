"""A torch ``Dataset`` over a stored collection: ego samples, LbW samples or both, BEVs rendered
on the fly from the perception records, with LBC's augmentation.

Augmentation moves the viewer, not the picture: a lateral shift of up to ``shift`` metres and a
rotation of up to ``rotation`` degrees (uniform), the BEV is rendered from the moved pose (so no
borders appear) and the waypoints are re-expressed in the moved frame. Each item's draw depends
on (seed, epoch, index) only, so runs are reproducible with any number of loader workers.
``wp_noise`` adds fixed Gaussian noise [m] to the LbW labels (the refurbishment study).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
import torch
from torch.utils.data import Dataset

from lbw.bev.render import NUM_CHANNELS, NUM_PLANES, BevConfig, BevRenderer, Scene
from lbw.data.samples import EGO, LBW
from lbw.data.store import StoredDataset
from lbw.geometry import box_corners, compose, world_to_local
from lbw.perception.lidar import HitKind
from lbw.sim.pedestrians import PedestrianConfig
from lbw.sim.town import load_town
from lbw.sim.vehicles import VehicleParams


class Source(enum.StrEnum):
    EGO = "ego"
    LBW = "lbw"
    BOTH = "both"


@dataclass(frozen=True)
class AugmentConfig:
    shift: float = 1.0  # [m] largest lateral shift
    rotation: float = 5.0  # [deg] largest rotation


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
    ):
        self.data = data
        self.source = Source(source)
        self.augment = augment
        self.seed = seed
        self.epoch = 0
        log, s = data.log, data.samples
        self.renderer = BevRenderer(load_town(data.meta["config"]["drive"]["town"]), bev)
        vp = VehicleParams()
        self.pedestrian_radius = PedestrianConfig().radius
        want = {Source.EGO: [EGO], Source.LBW: [LBW], Source.BOTH: [EGO, LBW]}[self.source]
        self.rows = np.nonzero(np.isin(s.source, want))[0]
        # everything a render needs, precomputed once per dataset
        self._is_vehicle = log.det_kind == HitKind.VEHICLE
        self._corners = box_corners(np.c_[log.det_xy, log.det_yaw], vp.length, vp.width)  # (D, 4, 2)
        self._ego_corners = box_corners(log.ego_pose, vp.length, vp.width)  # (T, 4, 2)
        r = log.lidar_ranges.shape[1]
        yaw = log.ego_pose[:, 2:3] + np.arange(r) * (2 * np.pi / r)  # (T, R)
        rng = log.lidar_ranges.astype(np.float64)
        self._vis = log.ego_pose[:, None, :2] + rng[..., None] * np.stack([np.cos(yaw), np.sin(yaw)], -1)
        self.waypoints = s.waypoints.copy()
        if wp_noise > 0:
            noise = (
                np.random.default_rng([seed, 7]).normal(0.0, wp_noise, s.waypoints.shape).astype(np.float32)
            )
            self.waypoints[s.source == LBW] += noise[s.source == LBW]

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.rows)

    def scene(self, row: int) -> Scene:
        log, s = self.data.log, self.data.samples
        f = int(s.frame[row])
        lo, hi = int(log.det_offset[f]), int(log.det_offset[f + 1])
        det = np.arange(lo, hi)
        det = det[det != s.exclude[row]]
        veh = det[self._is_vehicle[det]]
        boxes = self._corners[veh]
        if s.source[row] == LBW:  # the watched car sees the ego
            boxes = np.concatenate([boxes, self._ego_corners[f : f + 1]])
        peds = log.det_xy[det[~self._is_vehicle[det]]].astype(np.float64)
        return Scene(boxes, peds, self.pedestrian_radius, log.lights[f], self._vis[f])

    def render(self, row: int, pose: np.ndarray | None = None) -> np.ndarray:
        """``(8, H, W)`` uint8 planes of sample ``row`` from its pose (or ``pose``)."""
        return self.renderer.render(self.data.samples.pose[row] if pose is None else pose, self.scene(row))

    def viewpoint(self, row: int) -> tuple[np.ndarray, np.ndarray]:
        """The (augmented) viewer pose ``(3,)`` and waypoints ``(K, 2)`` of sample ``row`` this
        epoch."""
        pose, wp = self.data.samples.pose[row], self.waypoints[row]
        if self.augment is None:
            return pose, wp
        g = np.random.default_rng([self.seed, self.epoch, row])
        shift = g.uniform(-self.augment.shift, self.augment.shift)
        turn = np.radians(g.uniform(-self.augment.rotation, self.augment.rotation))
        delta = np.array([0.0, shift, turn])  # in the viewer's frame: sideways, then rotated
        return compose(pose, delta), world_to_local(wp, delta).astype(np.float32)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        row = int(self.rows[i])
        s = self.data.samples
        pose, wp = self.viewpoint(row)
        planes = self.render(row, pose)
        x = torch.from_numpy(planes.astype(np.float32))
        return {
            "bev": x[:NUM_CHANNELS],
            "visibility": x[NUM_CHANNELS:NUM_PLANES],
            "speed": torch.tensor(float(s.speed[row])),
            "command": torch.tensor(int(s.command[row])),
            "waypoints": torch.from_numpy(np.ascontiguousarray(wp, dtype=np.float32)),
            "source": torch.tensor(int(s.source[row])),
            "index": torch.tensor(row),
        }
