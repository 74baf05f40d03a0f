"""Detections and perceived lights: what is hidden stays unknown; noise and dropout as configured."""

from __future__ import annotations

import numpy as np
from test_lidar import hidden_pair_world
from worlds import _ray_world

from lbw.bev.render import VISIBILITY, BevRenderer, Scene
from lbw.geometry import local_to_pixel, world_to_local
from lbw.perception.detection import DetectionConfig, detect, line_of_sight, perceive_lights
from lbw.perception.lidar import HitKind, LidarConfig, scan
from lbw.sim.town import TownGrid


def test_car_behind_a_building_is_neither_visible_nor_detected() -> None:
    w = hidden_pair_world()
    lidar = scan(w, 0, LidarConfig(rays=720))
    det = detect(w, lidar, np.random.default_rng(0), DetectionConfig(dropout=0.0))
    assert 1 not in det.truth[det.kind == HitKind.VEHICLE]
    r = BevRenderer(w.town)
    empty = Scene(np.zeros((0, 4, 2)), np.zeros((0, 2)), 0.3, np.zeros(0, np.int8), lidar.end_points)
    # the hidden car's cells, seen from the ego (if in the grid) and from the hidden car itself
    for viewer in (w.pose[0], w.pose[1]):
        vis = r.render(viewer, empty)[VISIBILITY]
        local = world_to_local(w.pose[1:2, :2], viewer)[0]
        col, row = (
            int(np.floor(c + 0.5)) for c in local_to_pixel(local, r.config.resolution, r.config.viewer)
        )
        if 0 <= row < vis.shape[0] and 0 <= col < vis.shape[1]:
            assert vis[row, col] == 0
            break
    else:
        raise AssertionError("the hidden car is in neither grid")


def test_visible_cars_are_detected_with_the_configured_noise() -> None:
    w = _ray_world()
    lidar = scan(w, 0)
    errors = []
    for seed in range(200):
        det = detect(w, lidar, np.random.default_rng(seed), DetectionConfig(dropout=0.0))
        veh = det.kind == HitKind.VEHICLE
        assert {1, 2} <= set(det.truth[veh].tolist())
        errors.append(det.xy[veh] - w.pose[det.truth[veh], :2])
    err = np.concatenate(errors)
    assert abs(err.std() - DetectionConfig().position_noise) < 0.02 and abs(err.mean()) < 0.02
    # dropout: about the configured share of detectable cars goes missing
    cfg = DetectionConfig(dropout=0.3)
    kept = [
        (detect(w, lidar, np.random.default_rng(s), cfg).kind == HitKind.VEHICLE).sum() for s in range(300)
    ]
    assert 0.6 < np.mean(kept) / 2 < 0.8


def test_lights_need_range_and_line_of_sight() -> None:
    building = np.zeros((40, 40), bool)
    building[10:30, 18:22] = True  # a wall at x in [4.5, 5.5) m with 0.25 m cells
    grid = TownGrid(
        np.zeros(2), 0.25, np.zeros_like(building), np.zeros(building.shape, np.float32), building
    )
    a = np.array([1.0, 5.0])
    targets = np.array([[9.0, 5.0], [3.0, 1.0], [9.0, 9.5]])
    assert line_of_sight(grid, a, targets, 0.1).tolist() == [False, True, False]
    w = _ray_world()
    seen = perceive_lights(w, 0)
    assert seen.shape == (len(w.town.light_groups),)
    far = np.linalg.norm(np.array([g.position for g in w.town.light_groups]) - w.pose[0, :2], axis=1) > 40
    assert (seen[far] == -1).all()
    assert set(np.unique(seen[seen >= 0]).tolist()) <= {0, 1, 2}
