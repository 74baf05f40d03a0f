"""What the ego can know of dynamic objects and lights: noisy detections from a LiDAR scan, and
the traffic-light states it can see.

A vehicle (pedestrian) is detected when at least ``min_hits_vehicle`` (``min_hits_pedestrian``)
rays hit it; each detection then drops out with probability ``dropout`` and otherwise reports its
true centre and heading plus Gaussian noise. Sizes are the class sizes (every vehicle shares one
``VehicleParams``). A light is perceived when its head is within ``light_range`` of the sensor and
no building cuts the line of sight.

Defaults are modest, in the range of a LiDAR detector's box errors at 10-40 m: 0.15 m position
noise, 2 degrees heading noise, 5 % dropout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lbw.perception.lidar import HitKind, LidarScan
from lbw.sim.town import TownGrid
from lbw.sim.world import World


@dataclass(frozen=True)
class DetectionConfig:
    min_hits_vehicle: int = 3  # [rays]
    min_hits_pedestrian: int = 1  # [rays]
    position_noise: float = 0.15  # [m] std per axis
    heading_noise: float = float(np.radians(2.0))  # [rad] std
    dropout: float = 0.05  # probability a detectable object is missed in a frame
    light_range: float = 40.0  # [m]
    los_step: float = 0.25  # [m] sampling step of the line-of-sight test


@dataclass(frozen=True)
class Detections:
    """Detected objects at one frame; arrays ``(D, ...)``.

    ``truth`` is the index of the object in the world (vehicle or pedestrian index, by ``kind``):
    it is for evaluation only; nothing downstream of perception may use it to decide anything.
    """

    xy: np.ndarray  # (D, 2) world [m]
    yaw: np.ndarray  # (D,) [rad]; pedestrians: 0
    kind: np.ndarray  # (D,) HitKind.VEHICLE or HitKind.PEDESTRIAN
    hits: np.ndarray  # (D,) rays that hit the object
    truth: np.ndarray  # (D,) true index, for evaluation only

    def __len__(self) -> int:
        return len(self.kind)

    @staticmethod
    def empty() -> Detections:
        return Detections(
            np.zeros((0, 2)), np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64)
        )

    def select(self, mask: np.ndarray) -> Detections:
        return Detections(self.xy[mask], self.yaw[mask], self.kind[mask], self.hits[mask], self.truth[mask])


def detect(
    world: World, lidar: LidarScan, rng: np.random.Generator, config: DetectionConfig | None = None
) -> Detections:
    """Noisy detections of the vehicles and pedestrians that ``lidar`` hit enough."""
    cfg = config or DetectionConfig()
    parts = []
    for kind, min_hits, true_xy, true_yaw in (
        (HitKind.VEHICLE, cfg.min_hits_vehicle, world.pose[:, :2], world.pose[:, 2]),
        (HitKind.PEDESTRIAN, cfg.min_hits_pedestrian, world.peds.xy, np.zeros(world.peds.count)),
    ):
        counts = lidar.hit_counts(kind)
        idx = np.nonzero(counts >= max(min_hits, 1))[0].astype(np.int64)
        hits = counts[idx].astype(np.int64)
        # draw noise for every candidate, then drop: the stream of random numbers does not depend
        # on which objects drop out
        noise_xy = rng.normal(0.0, cfg.position_noise, (len(idx), 2))
        noise_yaw = (
            rng.normal(0.0, cfg.heading_noise, len(idx)) if kind == HitKind.VEHICLE else np.zeros(len(idx))
        )
        keep = rng.random(len(idx)) >= cfg.dropout
        found = Detections(
            true_xy[idx] + noise_xy,
            true_yaw[idx] + noise_yaw,
            np.full(len(idx), int(kind), np.int64),
            hits,
            idx,
        )
        parts.append(found.select(keep))
    return Detections(
        *(np.concatenate([getattr(p, f) for p in parts]) for f in ("xy", "yaw", "kind", "hits", "truth"))
    )


def line_of_sight(grid: TownGrid, a: np.ndarray, targets: np.ndarray, step: float) -> np.ndarray:
    """``(T,)`` whether the segments from ``a`` ``(2,)`` to each target ``(T, 2)`` avoid every
    building cell of the town's raster, sampled every ``step`` metres or less."""
    d = targets - a
    length = np.linalg.norm(d, axis=1)
    n = int(np.ceil(length.max() / step)) + 1 if len(targets) else 1
    f = np.linspace(0.0, 1.0, n)
    rows, cols = grid.cells(a + f[None, :, None] * d[:, None, :])  # (T, n) each
    return ~grid.building[rows, cols].any(axis=1)


def perceive_lights(world: World, vehicle: int = 0, config: DetectionConfig | None = None) -> np.ndarray:
    """``(G,)`` int8: each light group's state as seen from ``vehicle``, -1 where it is out of
    range or hidden behind a building."""
    cfg = config or DetectionConfig()
    town = world.town
    out = np.full(len(town.light_groups), -1, np.int8)
    if not town.light_groups:
        return out
    heads = town.light_positions
    origin = world.pose[vehicle, :2]
    near = np.linalg.norm(heads - origin, axis=1) <= cfg.light_range
    if near.any():
        seen = line_of_sight(town.grid, origin, heads[near], cfg.los_step)
        idx = np.nonzero(near)[0][seen]
        out[idx] = np.asarray(world.light_states)[idx]
    return out
