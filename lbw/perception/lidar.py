"""A 360-degree LiDAR-like ray caster from any vehicle, against buildings, light poles, vehicles
and pedestrians: the shapes of the world's collision space, at the agents' poses now.

:func:`scan` casts all rays in one compiled pass (:mod:`lbw.perception._ray_kernel`, Chipmunk's
own hit tests); :func:`scan_pymunk` asks pymunk once per ray (``segment_query_first`` in the
default bounding-box tree) and is the reference it is tested against (benchmarks/lidar_speed.py).

The scan's end points, in ray order, outline the visibility region: the polygon the rays sweep,
in world coordinates (docs/design.md section 2: the visibility map is always computed by ray casting from the
ego, in the world).
"""

from __future__ import annotations

import enum
import weakref
from dataclasses import dataclass

import numpy as np
import pymunk

from lbw.perception._ray_kernel import cast_scene, outline_normals
from lbw.sim.collision_space import POLE_RADIUS, CollisionSpace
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
        counts = self.hit_counts(kind)
        return {int(i): int(counts[i]) for i in np.nonzero(counts)[0]}

    def hit_counts(self, kind: HitKind) -> np.ndarray:
        """``(largest index hit + 1,)`` how many rays hit each object of ``kind``."""
        return np.bincount(self.index[self.kind == kind])


@dataclass(frozen=True)
class _Statics:
    """A collision space's buildings (convex pieces, padded) and light poles, as the kernel reads
    them."""

    verts: np.ndarray  # (M, V, 2) counter-clockwise
    normals: np.ndarray  # (M, V, 2) Chipmunk's plane normals
    counts: np.ndarray  # (M,)
    bounds: np.ndarray  # (M, 3) x, y, radius of a circle around each piece
    index: np.ndarray  # (M,) the static index of each piece
    poles: np.ndarray  # (C, 3) x, y, radius
    pole_index: np.ndarray  # (C,)


_STATICS: weakref.WeakKeyDictionary[CollisionSpace, _Statics] = weakref.WeakKeyDictionary()


def _counter_clockwise(piece: np.ndarray) -> np.ndarray:
    x, y = piece[:, 0], piece[:, 1]
    area = float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))
    return piece if area > 0 else piece[::-1]


def _statics(space: CollisionSpace) -> _Statics:
    if (found := _STATICS.get(space)) is not None:
        return found
    pieces = [_counter_clockwise(p) for p, _ in space.static_pieces]
    width = max((len(p) for p in pieces), default=3)
    verts = np.zeros((len(pieces), width, 2))
    bounds = np.zeros((len(pieces), 3))
    for m, p in enumerate(pieces):
        verts[m, : len(p)] = p
        centre = p.mean(0)
        bounds[m] = (*centre, np.linalg.norm(p - centre, axis=1).max())
    poles = np.array([(*xy, POLE_RADIUS) for xy, _ in space.poles]).reshape(-1, 3)
    counts = np.array([len(p) for p in pieces], np.int64)
    found = _Statics(
        verts,
        outline_normals(verts, counts),
        counts,
        bounds,
        np.array([k for _, k in space.static_pieces], np.int64),
        poles,
        np.array([k for _, k in space.poles], np.int64),
    )
    _STATICS[space] = found
    return found


def _rays(world: World, vehicle: int, cfg: LidarConfig) -> tuple[np.ndarray, np.ndarray]:
    """The scan's origin (the box centre) and its rays' world yaws, ray 0 along the heading."""
    origin = world.pose[vehicle, :2].copy()
    return origin, world.pose[vehicle, 2] + np.arange(cfg.rays) * (2 * np.pi / cfg.rays)


def scan(world: World, vehicle: int = 0, config: LidarConfig | None = None) -> LidarScan:
    """Cast the rays from the box centre of ``vehicle`` (its own box excluded), in one compiled
    pass over the shapes in range."""
    cfg = config or LidarConfig()
    origin, angles = _rays(world, vehicle, cfg)
    space = world.collisions
    statics = _statics(space)
    length, width = space.vehicle_size
    alpha, kind, index = cast_scene(
        origin,
        angles,
        cfg.max_range,
        statics.verts,
        statics.normals,
        statics.counts,
        statics.bounds,
        statics.index,
        statics.poles,
        statics.pole_index,
        world.pose,
        vehicle,
        length,
        width,
        world.peds.xy[: space.pedestrians],
        space.pedestrian_radius,
    )
    return LidarScan(origin, angles, alpha * cfg.max_range, kind, index, cfg.max_range)


def scan_pymunk(world: World, vehicle: int = 0, config: LidarConfig | None = None) -> LidarScan:
    """:func:`scan`, one pymunk ``segment_query_first`` per ray in the world's space: the
    reference (and the bodies' poses of the last sync)."""
    cfg = config or LidarConfig()
    origin, angles = _rays(world, vehicle, cfg)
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
