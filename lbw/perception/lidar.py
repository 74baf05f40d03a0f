"""A 360-degree LiDAR-like ray caster from any vehicle, against buildings, light poles, vehicles
and pedestrians (the world's pymunk space, default bounding-box tree: exact for the kinematic
shapes; ``use_spatial_hash`` was measured to miss them).

The scan's end points, in ray order, outline the visibility region: the polygon the rays sweep,
in world coordinates (DESIGN.md: the visibility map is always computed by ray casting from the
ego, in the world).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
import pymunk

from lbw.sim.world import World

SENSOR_CATEGORY = 0b001  # queries see what a vehicle collides with


class HitKind(enum.IntEnum):
    NONE = 0
    STATIC = 1
    VEHICLE = 2
    PEDESTRIAN = 3


@dataclass(frozen=True)
class LidarConfig:
    rays: int = 360  # evenly spaced over 360 deg, ray 0 along the vehicle's heading
    max_range: float = 40.0  # [m]


@dataclass(frozen=True)
class LidarScan:
    """One scan. Arrays are ``(R,)`` over rays; angles are world yaws [rad]."""

    origin: np.ndarray  # (2,) [m]
    angles: np.ndarray  # (R,) [rad]
    ranges: np.ndarray  # (R,) [m], max_range where nothing was hit
    kind: np.ndarray  # (R,) HitKind
    index: np.ndarray  # (R,) vehicle / pedestrian / static index of the hit, -1 if none
    max_range: float

    @property
    def end_points(self) -> np.ndarray:
        """``(R, 2)`` hit points (or range ends): the visibility polygon, counter-clockwise."""
        return self.origin + self.ranges[:, None] * np.stack([np.cos(self.angles), np.sin(self.angles)], -1)

    def hits_per_object(self, kind: HitKind) -> dict[int, int]:
        """How many rays hit each object of ``kind``."""
        sel = self.index[self.kind == kind]
        ids, counts = np.unique(sel, return_counts=True)
        return {int(i): int(c) for i, c in zip(ids, counts, strict=True)}


def scan(world: World, vehicle: int = 0, config: LidarConfig | None = None) -> LidarScan:
    """Cast the rays from the box centre of ``vehicle`` (its own box excluded)."""
    cfg = config or LidarConfig()
    origin = world.pose[vehicle, :2].copy()
    angles = world.pose[vehicle, 2] + np.arange(cfg.rays) * (2 * np.pi / cfg.rays)
    ends = origin + cfg.max_range * np.stack([np.cos(angles), np.sin(angles)], -1)
    query = pymunk.ShapeFilter(
        group=vehicle + 1, categories=SENSOR_CATEGORY, mask=pymunk.ShapeFilter.ALL_MASKS()
    )
    ranges = np.full(cfg.rays, cfg.max_range)
    kind = np.zeros(cfg.rays, np.int64)
    index = np.full(cfg.rays, -1, np.int64)
    start = (float(origin[0]), float(origin[1]))
    kinds = {"static": HitKind.STATIC, "vehicle": HitKind.VEHICLE, "pedestrian": HitKind.PEDESTRIAN}
    for r, end in enumerate(ends.tolist()):
        hit = world.space.segment_query_first(start, (end[0], end[1]), 0.0, query)
        if hit is None or hit.shape is None:
            continue
        ranges[r] = hit.alpha * cfg.max_range
        what, idx = world.identify(hit.shape)
        kind[r] = kinds[what]
        index[r] = idx
    return LidarScan(origin, angles, ranges, kind, index, cfg.max_range)
