"""LiDAR ray casting: agrees with brute force, skips the sensor's own box, and is occluded by
buildings."""

from __future__ import annotations

import numpy as np
from shapely.geometry import LineString, Polygon
from worlds import RAY, _brute_force, _ray_world, _world

from lbw.perception.lidar import HitKind, LidarConfig, scan
from lbw.sim.world import World


def test_scan_matches_brute_force() -> None:
    w = _ray_world()
    s = scan(w, 0, LidarConfig(rays=360, max_range=RAY))
    dirs = np.stack([np.cos(s.angles), np.sin(s.angles)], -1)
    want = np.minimum(_brute_force(w, s.origin, dirs, 0), RAY)
    np.testing.assert_allclose(s.ranges, want, atol=1e-6)
    hits = s.hits_per_object(HitKind.VEHICLE)
    assert hits.get(1, 0) >= 5 and hits.get(2, 0) >= 5 and 0 not in hits  # never its own box
    assert (s.kind == HitKind.STATIC).sum() >= 20
    # the visibility polygon: end points at the ranges, counter-clockwise from the heading
    np.testing.assert_allclose(np.linalg.norm(s.end_points - s.origin, axis=1), s.ranges)
    assert np.isclose(s.angles[0], w.pose[0, 2])


def hidden_pair_world() -> World:
    """Two cars in Town02, 15-35 m apart with a building between them (synced, speeds 0)."""
    w = _world(vehicles=2)
    town = w.town
    buildings = [Polygon(b) for b in town.buildings]
    lanes = [lane for lane in town.road_lanes() if lane.length > 30]
    placed = None
    for a in lanes:
        pa = a.position(a.length / 2)
        for b in lanes:
            for sb in np.linspace(5, b.length - 5, 8):
                pb = b.position(sb)
                d = float(np.linalg.norm(pb - pa))
                if not 15 < d < 35:
                    continue
                ray = LineString([pa, pb])
                if any(ray.intersects(poly) for poly in buildings):
                    placed = (a, pa, b, sb, pb)
                    break
            if placed:
                break
        if placed:
            break
    assert placed is not None
    a, pa, b, sb, pb = placed
    w.pose[0] = (*pa, float(a.heading_at(a.length / 2)))
    w.pose[1] = (*pb, float(b.heading_at(sb)))
    w.speed[:] = 0.0
    w.step()  # syncs the space (background vehicles: the expert moves them a few centimetres)
    return w


def test_car_behind_a_building_is_not_hit() -> None:
    w = hidden_pair_world()
    s = scan(w, 0, LidarConfig(rays=720, max_range=40.0))
    assert 1 not in s.hits_per_object(HitKind.VEHICLE)
    # occlusion is symmetric: the hidden car does not see the first one either
    s_back = scan(w, 1, LidarConfig(rays=720, max_range=40.0))
    assert 0 not in s_back.hits_per_object(HitKind.VEHICLE)


def test_the_compiled_scan_hits_what_pymunk_hits() -> None:
    """Both casters on many scenes (every town, dense traffic and crowds, the ego and random
    vehicles): the same ranges within 1e-6 m, the same object except at exact ties (two touching
    buildings)."""
    from lbw.perception.lidar import scan_pymunk
    from lbw.sim.world_types import WorldConfig

    rays = 0
    for town, seed in (("Town01", 0), ("Town02", 1), ("Town03", 2)):
        w = World(WorldConfig(town=town, traffic="dense", seed=seed))
        rng = np.random.default_rng(seed)
        for t in range(40):
            w.step()
            for v in (0, int(rng.integers(w.n))):
                fast, slow = scan(w, v), scan_pymunk(w, v)
                np.testing.assert_allclose(fast.ranges, slow.ranges, atol=1e-6, rtol=0)
                tie = np.abs(fast.ranges - slow.ranges) <= 1e-9
                other = (fast.kind != slow.kind) | (fast.index != slow.index)
                assert not (other & ~tie).any()
                assert set(fast.kind[other]) <= {HitKind.STATIC}, (town, t, v)  # ties: touching buildings
                rays += len(fast.ranges)
    assert rays == 3 * 40 * 2 * 360


def test_a_scan_from_inside_a_shape_hits_it_at_once() -> None:
    """As pymunk: a vehicle over the sensor's origin (a crash) blinds every ray at range 0."""
    from lbw.perception.lidar import scan_pymunk

    w = _ray_world()
    w.pose[1] = w.pose[0] + np.array([0.5, 0.2, 0.3])
    w.step()
    w.pose[1] = w.pose[0] + np.array([0.5, 0.2, 0.3])
    w.collisions.moved(1, w.pose, w.peds.xy)
    fast, slow = scan(w, 0), scan_pymunk(w, 0)
    np.testing.assert_allclose(fast.ranges, slow.ranges, atol=1e-6)
    assert fast.hits_per_object(HitKind.VEHICLE) == {1: 360} and not fast.ranges.any()
