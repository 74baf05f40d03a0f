"""Hand-placed Town02 worlds and a brute-force ray caster, shared by the world tests (tests/sim/)
and the LiDAR and perception tests (tests/perception/)."""

from __future__ import annotations

import numpy as np
from shapely.geometry import Point, Polygon

from lbw.geometry import box_corners
from lbw.sim.world import World
from lbw.sim.world_types import WorldConfig


def _world(town: str = "Town02", vehicles: int = 2, peds: int = 0, seed: int = 0, **kw) -> World:
    return World(
        WorldConfig(town=town, traffic="empty", seed=seed, num_vehicles=vehicles, num_pedestrians=peds), **kw
    )


RAY = 40.0


def _ray_segments(origin: np.ndarray, dirs: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance along each ray (R,) to the nearest of segments a-b (S, 2); inf if none within RAY."""
    e = b - a  # (S, 2)
    w = a - origin  # (S, 2)
    den = dirs[:, None, 0] * e[None, :, 1] - dirs[:, None, 1] * e[None, :, 0]  # cross(d, e)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[None, :, 0] * e[None, :, 1] - w[None, :, 1] * e[None, :, 0]) / den
        u = (w[None, :, 0] * dirs[:, None, 1] - w[None, :, 1] * dirs[:, None, 0]) / den
    ok = (np.abs(den) > 1e-12) & (t >= 0) & (t <= RAY) & (u >= 0) & (u <= 1)
    return np.where(ok, t, np.inf).min(1)


def _ray_circles(origin: np.ndarray, dirs: np.ndarray, centres: np.ndarray, radius: float) -> np.ndarray:
    m = origin - centres  # (C, 2)
    bq = dirs @ m.T  # (R, C)
    c = (m * m).sum(1) - radius**2
    disc = bq**2 - c[None, :]
    with np.errstate(invalid="ignore"):
        t = -bq - np.sqrt(disc)
    ok = (disc >= 0) & (t >= 0) & (t <= RAY)
    return np.where(ok, t, np.inf).min(1)


def _brute_force(w: World, origin: np.ndarray, dirs: np.ndarray, skip_vehicle: int) -> np.ndarray:
    segs_a, segs_b = [], []
    for poly in w.town.buildings:
        segs_a.append(poly)
        segs_b.append(np.roll(poly, -1, axis=0))
    vp = w.config.vehicle
    for j in range(w.n):
        if j != skip_vehicle:
            c = box_corners(w.pose[j], vp.length, vp.width)
            segs_a.append(c)
            segs_b.append(np.roll(c, -1, axis=0))
    best = _ray_segments(origin, dirs, np.vstack(segs_a), np.vstack(segs_b))
    poles = np.array([g.position for g in w.town.light_groups])
    return np.minimum(best, _ray_circles(origin, dirs, poles, 0.3))


def _ray_world(lane_id: int | None = None, s: float | None = None) -> World:
    """Three vehicles in Town02: 0 casts rays, 1 is 10 m ahead of it, 2 is beside it at an angle."""
    w = _world(vehicles=3)
    town = w.town
    if lane_id is None:
        # a spot whose surroundings hold only convex buildings (pymunk polygons are convex)
        polys = [Polygon(b) for b in town.buildings]
        concave = [p for p in polys if p.convex_hull.area - p.area > 1e-6]
        best = None
        for lane in town.road_lanes():
            if lane.length < 40:
                continue
            at = lane.length / 2 - 5
            pt = Point(*lane.position(at))
            if any(p.distance(pt) < RAY + 5 for p in concave):
                continue
            near = sum(p.distance(pt) < RAY for p in polys)
            if best is None or near > best[0]:
                best = (near, lane.id, at)
        assert best is not None and best[0] >= 4
        _, lane_id, s = best
    lane = town.lanes[lane_id]
    yaw = float(lane.heading_at(s))
    w.pose[0] = (*lane.position(s), yaw)
    w.pose[1] = (*lane.position(s + 10.0), float(lane.heading_at(s + 10.0)))
    w.pose[2] = (*lane.position(s + 3.0, 6.5), yaw + 0.5)
    w.speed[:] = 0.0
    w.step()  # syncs the space (and lets the expert nudge them by at most a centimetre)
    return w
