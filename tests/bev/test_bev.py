"""BEV rasteriser and its pixel frames: round trips, tiny scenes, and the LbW viewpoint identity
(j's BEV rendered from the scene equals the ego's scene moved into j's frame)."""

from __future__ import annotations

import numpy as np
import pytest

from lbw.bev.render import NUM_PLANES, VISIBILITY, BevConfig, BevRenderer, Channel, Scene
from lbw.geometry import (
    box_corners,
    local_to_pixel,
    pixel_to_local,
    pixel_to_raster_affine,
    pixel_to_world,
    relative_pose,
    world_to_local,
    world_to_pixel,
    world_to_pixel_affine,
)
from lbw.sim.town import load_town

CFG = BevConfig()
RNG = np.random.default_rng(3)


def _pose() -> np.ndarray:
    return np.array([RNG.uniform(-200, 200), RNG.uniform(-200, 200), RNG.uniform(-np.pi, np.pi)])


def test_pixel_round_trips_and_affines() -> None:
    for _ in range(20):
        pose = _pose()
        pts = RNG.uniform(-60, 60, (7, 2)) + pose[:2]
        px = world_to_pixel(pts, pose, CFG.resolution, CFG.viewer)
        np.testing.assert_allclose(pixel_to_world(px, pose, CFG.resolution, CFG.viewer), pts, atol=1e-9)
        a = world_to_pixel_affine(pose, CFG.resolution, CFG.viewer)
        np.testing.assert_allclose(pts @ a[:, :2].T + a[:, 2], px, atol=1e-9)
        origin = RNG.uniform(-50, 0, 2)
        m = pixel_to_raster_affine(pose, CFG.resolution, CFG.viewer, origin, 0.25)
        want = (pixel_to_world(px, pose, CFG.resolution, CFG.viewer) - origin) / 0.25 - 0.5
        np.testing.assert_allclose(px @ m[:, :2].T + m[:, 2], want, atol=1e-7)
    local = RNG.uniform(-20, 20, (5, 2))
    np.testing.assert_allclose(pixel_to_local(local_to_pixel(local, 0.4, (48, 76)), 0.4, (48, 76)), local)


def test_forward_is_up_and_left_is_left() -> None:
    v = CFG.viewer
    ahead, left = local_to_pixel(np.array([[10.0, 0.0], [0.0, 4.0]]), CFG.resolution, v)
    assert ahead[1] < v[1] - 20 and abs(ahead[0] - (v[0] - 0.5)) < 1e-9  # up, same column
    assert left[0] < v[0] - 5 and abs(left[1] - (v[1] - 0.5)) < 1e-9  # left, same row


@pytest.fixture(scope="module")
def renderer() -> BevRenderer:
    return BevRenderer(load_town("Town02"))


def _scene(pose: np.ndarray) -> Scene:
    """A car 10 m ahead, a car 6 m to the left facing the other way, a pedestrian 5 m ahead-right,
    and a visibility wedge of 90 degrees ahead."""
    cars = np.array([[10.0, 0.0, 0.0], [0.0, 6.0, np.pi]])
    world_cars = np.c_[
        pose[:2]
        + cars[:, :2] @ np.array([[np.cos(pose[2]), np.sin(pose[2])], [-np.sin(pose[2]), np.cos(pose[2])]]),
        pose[2] + cars[:, 2],
    ]
    ped = pose[:2] + np.array(
        [5.0 * np.cos(pose[2]) + 2 * np.sin(pose[2]), 5.0 * np.sin(pose[2]) - 2 * np.cos(pose[2])]
    )
    ang = pose[2] + np.linspace(-np.pi / 4, np.pi / 4, 30)
    wedge = np.vstack([pose[:2], pose[:2] + 30 * np.stack([np.cos(ang), np.sin(ang)], -1)])
    return Scene(box_corners(world_cars, 4.5, 2.0), ped[None], 0.3, np.zeros(0, np.int8), wedge)


def test_tiny_scene_lands_on_the_expected_cells(renderer: BevRenderer) -> None:
    pose = np.array([50.0, 60.0, 0.7])
    out = renderer.render(pose, _scene(pose))
    assert out.shape == (NUM_PLANES, CFG.size, CFG.size) and out.dtype == np.uint8
    veh = out[Channel.VEHICLE]
    col, row = (int(round(c)) for c in local_to_pixel(np.array([10.0, 0.0]), CFG.resolution, CFG.viewer))
    assert veh[row, col - 2 : col + 3].all() and veh[row, col - 4] == veh[row, col + 4] == 0  # 2 m = 5 cells
    area = veh.sum() * CFG.resolution**2
    # two cars of 9 m^2 each; OpenCV fills every cell its outline touches (up to half a cell more)
    assert 18.0 <= area <= 18.0 + 2 * 13.0 * CFG.resolution / 2 + 1.0
    assert 5 <= out[Channel.PEDESTRIAN].sum() <= 13  # a disc of 1.5 cells radius
    vis = out[VISIBILITY]
    assert vis[row, col] == 1  # ahead, inside the wedge
    c2, r2 = (int(round(c)) for c in local_to_pixel(np.array([-5.0, 0.0]), CFG.resolution, CFG.viewer))
    assert vis[r2, c2] == 0  # behind, outside it
    # the viewer's own cell holds nothing: its box is not drawn
    assert veh[int(CFG.viewer[1]), int(CFG.viewer[0])] == 0


def _moved(scene: Scene, frame: np.ndarray) -> Scene:
    """The scene expressed in ``frame``'s coordinates (so that ``frame`` becomes the origin)."""
    return Scene(
        world_to_local(scene.boxes, frame),
        world_to_local(scene.circles, frame),
        scene.circle_radius,
        scene.lights,
        world_to_local(scene.visibility, frame),
    )


def test_watched_view_equals_the_ego_scene_moved_into_its_frame(renderer: BevRenderer) -> None:
    ego = np.array([60.0, 40.0, 0.3])
    scene = _scene(ego)
    j = np.array([72.0, 45.0, 2.1])  # a watched car's tracked pose
    direct = renderer.render(j, scene)
    via = renderer.render(np.zeros(3), _moved(scene, j))
    for plane in (Channel.VEHICLE, Channel.PEDESTRIAN, VISIBILITY):
        assert direct[plane].sum() > 0
        assert (direct[plane] != via[plane]).mean() < 0.002, plane
    # and poses compose: the ego seen from j, then j from the world, is the ego
    rel = relative_pose(j, ego)
    back = pixel_to_world(local_to_pixel(rel[:2], CFG.resolution, CFG.viewer), j, CFG.resolution, CFG.viewer)
    np.testing.assert_allclose(back[0], ego[:2], atol=1e-9)


def test_map_and_lights_follow_the_viewer(renderer: BevRenderer) -> None:
    town = renderer.town
    lane = max(town.road_lanes(), key=lambda lane: lane.length)
    s = lane.length / 2
    pose = np.array([*lane.position(s), float(lane.heading_at(s))])
    empty = Scene(np.zeros((0, 4, 2)), np.zeros((0, 2)), 0.3, np.full(len(town.light_groups), -1, np.int8))
    out = renderer.render(pose, empty)
    v = CFG.viewer
    assert out[Channel.ROAD, int(v[1]) - 10 : int(v[1]), int(v[0])].all()  # the lane ahead is road
    assert out[Channel.VEHICLE].sum() == 0 and out[VISIBILITY].sum() == 0
    # a light group seen as red draws in the red channel only when perceived
    g = town.light_groups[0]
    at = np.array([*g.stop_line.mean(0), g.heading])
    seen = np.full(len(town.light_groups), -1, np.int8)
    assert renderer.render(at, Scene(empty.boxes, empty.circles, 0.3, seen))[Channel.RED].sum() == 0
    seen[g.id] = 2
    lit = renderer.render(at, Scene(empty.boxes, empty.circles, 0.3, seen))
    assert lit[Channel.RED].sum() > 0 and lit[Channel.GREEN].sum() == 0


def test_figures_and_recordings_paint_the_bev_in_one_palette() -> None:
    from lbw.bev import palette
    from lbw.bev.render import VISIBILITY, Channel
    from lbw.figures_bev import bev_image
    from lbw.record import streams

    planes = np.zeros((8, 2, 3), np.uint8)
    planes[Channel.ROAD] = 1
    planes[Channel.VEHICLE, 0, 0] = 1  # drawn over the road
    planes[VISIBILITY] = 1
    planes[VISIBILITY, 1, 2] = 0  # not perceived: dimmed in the figure
    bgr = bev_image(planes, scale=1)
    assert streams.BEV_COLORS is palette.BEV_COLORS
    assert tuple(bgr[0, 0][::-1]) == palette.BEV_COLORS[Channel.VEHICLE]
    assert tuple(bgr[0, 1][::-1]) == palette.BEV_COLORS[Channel.ROAD]
    assert tuple(bgr[1, 2][::-1]) == tuple(int(c * 0.45) for c in palette.BEV_COLORS[Channel.ROAD])
    ids = streams.composite_bev(planes)
    assert ids[0, 0] == Channel.VEHICLE + 1 and ids[0, 1] == Channel.ROAD + 1
