"""Watched samples whose cause is hidden (lbw.data.hidden) on tiny constructed scenes.

The scene: a watched car W drives east at 6 m/s and brakes to a stop behind a standing lead L.
At frame 0 the ego stands right behind W, whose body hides L from the ego's LiDAR; at frame 1 the
ego stands in the next lane beside the gap between them and sees L. The LiDAR ranges and the
detections are cast here from the boxes, so the visibility polygon is the real thing.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from lbw.data.cause_metrics import hidden_cause_rows
from lbw.data.causes import Cause, CauseConfig, CauseMap
from lbw.data.corridor import future_path
from lbw.data.drive import DriveLog, DriveTruth
from lbw.data.hidden import in_visibility, label_brakes, label_causes
from lbw.data.samples import EGO, LBW, Samples
from lbw.geometry import box_corners, world_to_local
from lbw.perception.lidar import HitKind
from lbw.sim.lights import LightState
from lbw.sim.town import Movement, TownGrid
from lbw.sim.vehicles import VehicleParams

VP = VehicleParams()
HALF = VP.length / 2
RAYS, RANGE = 360, 40.0
CFG = CauseConfig()
W, L = np.array([10.0, 0.0, 0.0]), np.array([22.5, 0.0, 0.0])  # watched car, standing lead
EGO_BEHIND, EGO_BESIDE = np.array([0.0, 0.0, 0.0]), np.array([17.0, 3.5, 0.0])


def cast(origin: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ranges ``(R,)`` of rays from ``origin`` ``(3,)`` (ray r at yaw + 2 pi r / R) against
    vehicle boxes ``(B, 3)``, and the box each ray hit (-1 none)."""
    angle = origin[2] + np.arange(RAYS) * 2 * np.pi / RAYS
    u = np.stack([np.cos(angle), np.sin(angle)], -1)  # (R, 2)
    corners = box_corners(boxes, VP.length, VP.width)  # (B, 4, 2)
    a, b = corners, np.roll(corners, -1, axis=1)  # (B, 4, 2) edges
    e = b - a
    w = a - origin[:2]
    denom = u[:, None, None, 0] * e[None, ..., 1] - u[:, None, None, 1] * e[None, ..., 0]  # (R, B, 4)
    safe = np.where(np.abs(denom) > 1e-12, denom, np.nan)
    t = (w[None, ..., 0] * e[None, ..., 1] - w[None, ..., 1] * e[None, ..., 0]) / safe  # along the ray
    s = (w[None, ..., 0] * u[:, None, None, 1] - w[None, ..., 1] * u[:, None, None, 0]) / safe
    t = np.where((t > 0) & (s >= 0) & (s <= 1), t, np.inf).min(-1)  # (R, B)
    best = t.min(1)
    return np.minimum(best, RANGE), np.where(best <= RANGE, t.argmin(1), -1)


def scene(
    egos: list[np.ndarray], others: np.ndarray, lights: np.ndarray | None = None
) -> tuple[DriveLog, DriveTruth]:
    """A drive whose frame t has the ego at ``egos[t]`` among standing vehicles ``others``
    ``(N-1, 3)`` (true indices 1..); a vehicle hit by >= 3 rays is detected, without noise."""
    n_frames = len(egos)
    ranges, det_xy, det_yaw, det_truth, offset = [], [], [], [], [0]
    for ego in egos:
        r, hit = cast(ego, others)
        ranges.append(r)
        seen = [k for k in range(len(others)) if (hit == k).sum() >= 3]
        det_xy += [others[k, :2] for k in seen]
        det_yaw += [others[k, 2] for k in seen]
        det_truth += [k + 1 for k in seen]
        offset.append(offset[-1] + len(seen))
    d = len(det_truth)
    g = 0 if lights is None else lights.shape[1]
    log = DriveLog(
        np.array(egos, np.float64),
        np.zeros(n_frames),
        np.zeros(n_frames, np.int8),
        np.zeros(n_frames, np.int32),
        np.array(ranges, np.float16),
        np.full((n_frames, g), -1, np.int8) if lights is None else lights,
        np.array(offset, np.int64),
        np.array(det_xy, np.float64).reshape(d, 2),
        np.array(det_yaw, np.float64),
        np.full(d, int(HitKind.VEHICLE), np.int8),
        np.array(det_truth, np.int32),  # track id = true index
        np.array(det_truth, np.int32),
    )
    pose = np.stack([np.concatenate([e[None], others]) for e in egos]).astype(np.float32)
    truth = DriveTruth(
        pose,
        np.zeros(pose.shape[:2], np.float32),
        np.zeros(pose.shape[:2], np.int8),
        np.zeros(pose.shape[:2], bool),
        np.zeros((n_frames, 0, 2), np.float32),
        np.full((n_frames, g), int(LightState.GREEN), np.int8) if lights is None else lights,
    )
    return log, truth


def braking_future(pose: np.ndarray, v: float = 6.0, decel: float = 3.0, frames: int = 400) -> np.ndarray:
    """Positions ``(frames, 2)`` every 0.1 s of a car braking from ``v`` to a stop along its heading."""
    t = np.arange(1, frames + 1) * 0.1
    x = np.where(t < v / decel, v * t - decel * t * t / 2, v * v / (2 * decel))
    return pose[:2] + x[:, None] * np.array([np.cos(pose[2]), np.sin(pose[2])])


def watched(
    log: DriveLog, frames: list[int], pose: np.ndarray, track: int, v: float = 6.0
) -> tuple[Samples, np.ndarray]:
    """LbW samples of the car at ``pose`` (true index ``track``) at ``frames``, braking from
    ``v``, and where it drives next (``future_path``'s sampling of its braking future)."""
    n = len(frames)
    ahead = np.concatenate([pose[None, :2], braking_future(pose, v)])  # frames 0..400 after t
    wp = world_to_local(ahead[[5, 10, 15, 20, 25]], pose).astype(np.float32)
    exclude = []
    for f in frames:
        rows = np.arange(log.det_offset[f], log.det_offset[f + 1])
        own = rows[log.det_truth[rows] == track]
        exclude.append(int(own[0]) if len(own) else -1)
    samples = Samples(
        frame=np.array(frames, np.int32),
        source=np.full(n, LBW, np.int8),
        pose=np.repeat(pose[None], n, 0),
        exclude=np.array(exclude, np.int64),
        speed=np.full(n, v, np.float32),
        command=np.zeros(n, np.int8),
        waypoints=np.repeat(wp[None], n, 0),
        track=np.full(n, track, np.int32),
        true_index=np.full(n, track, np.int32),
        true_pose=np.repeat(pose[None], n, 0),
        true_speed=np.full(n, v, np.float32),
        true_command=np.zeros(n, np.int8),
        true_waypoints=np.repeat(wp[None], n, 0),
        truth_valid=np.ones(n, bool),
        brakes=np.zeros(n, bool),
        ahead_perceived=np.zeros(n, np.float16),
        cause=np.zeros(n, np.int8),
        hidden_cause=np.zeros(n, bool),
        true_cause=np.zeros(n, np.int8),
    )
    future = np.stack(
        [future_path(ahead, np.zeros(len(ahead), bool), f, np.array([f]), CFG)[0] for f in frames]
    )
    return samples, future


def cause_map(
    stop_lines: np.ndarray | None = None, movements: tuple[int, ...] = (), heading: float = 0.0
) -> CauseMap:
    grid = TownGrid(
        np.array([-50.0, -50.0]),
        0.25,
        np.ones((400, 400), bool),
        np.zeros((400, 400), np.float32),
        np.zeros((400, 400), bool),
    )
    lines = np.zeros((0, 2, 2)) if stop_lines is None else stop_lines
    return CauseMap.build(
        lines, np.full(len(lines), heading), np.array(movements, np.int8), np.zeros((0, 2, 2)), grid, 3.0, CFG
    )


def causes(
    samples: Samples, future: np.ndarray, log: DriveLog, truth: DriveTruth, town: CauseMap | None = None
):
    return label_causes(
        samples, future, future, log, truth, town or cause_map(), dt=0.5, half_length=HALF, cfg=CFG
    )


def test_a_lead_hidden_behind_the_watched_car_is_a_hidden_cause_and_a_seen_one_is_not() -> None:
    log, truth = scene([EGO_BEHIND, EGO_BESIDE, EGO_BEHIND], np.array([W, L]))
    assert set(log.det_truth[: log.det_offset[1]]) == {1}  # behind W: only W is detected
    assert set(log.det_truth[log.det_offset[1] : log.det_offset[2]]) == {1, 2}  # beside: both
    samples, future = watched(log, [0, 1, 2], W, track=1)
    c = causes(samples, future, log, truth)
    assert c.brakes.all()
    assert list(c.hidden_cause) == [True, False, True]  # the frame's own perception decides
    assert list(c.cause) == [Cause.NONE, Cause.VEHICLE, Cause.NONE]
    assert (c.true_cause == Cause.VEHICLE).all()  # the lead was there all along
    assert c.ahead_perceived[0] < 0.5 < c.ahead_perceived[1]  # W's body hides the region ahead
    # what the masks give a trainer
    rows = hidden_cause_rows(Samples(**{**samples.__dict__, **c.__dict__}))
    assert list(rows.hidden_cause) == [True, False, True] and rows.true_cause_hidden.sum() == 2
    assert list(rows.perceived_cause) == [False, True, False] and not rows.no_true_cause.any()


def test_the_region_is_ahead_of_the_watched_car_not_behind_it() -> None:
    """Behind W the ego's own box is a perceived vehicle: a corridor pointing backwards would
    call the frame-0 sample explained (and perceived: the ego sees the road between them)."""
    log, truth = scene([EGO_BEHIND], np.array([W]))  # no lead at all
    samples, future = watched(log, [0], W, track=1)
    c = causes(samples, future, log, truth)
    assert c.hidden_cause[0] and c.cause[0] == Cause.NONE and c.true_cause[0] == Cause.NONE
    # the ego itself in front of the watched car explains its braking
    flipped = np.array([W[0], W[1], np.pi])
    samples, future = watched(log, [0], flipped, track=1)
    c = causes(samples, future, log, truth)
    assert c.cause[0] == Cause.VEHICLE and not c.hidden_cause[0] and c.ahead_perceived[0] > 0.9


def test_a_label_that_keeps_its_speed_does_not_brake() -> None:
    k = np.arange(1, 6)[:, None] * np.array([3.0, 0.0])  # 6 m/s for 2.5 s
    stop = np.repeat(np.array([[1.0, 0.0]]), 5, 0)  # standing after 1 m
    wp = np.stack([k, stop, k * 0.7])  # (3, 5, 2): cruising, stopping, slowing 6 -> 4.2 m/s
    assert list(label_brakes(np.array([6.0, 6.0, 6.0]), wp, 0.5, CFG)) == [False, True, True]
    assert list(label_brakes(np.array([0.0, 5.0, 5.0]), wp[[1, 0, 2]], 0.5, CFG)) == [True, False, False]


def test_a_red_light_counts_only_when_the_ego_saw_it() -> None:
    """No lead: W brakes for a red signal 8 m ahead. The ego sees it at frame 0, not at frame 1
    (state -1); the truth knows it was red both times."""
    stop = np.array([[[20.0, -1.75], [20.0, 1.75]]])  # across W's lane, 7.75 m beyond its front
    red = int(LightState.RED)
    lights = np.array([[red], [-1]], np.int8)
    log, truth = scene([EGO_BEHIND, EGO_BEHIND], np.array([W]), lights)
    truth = DriveTruth(
        *(getattr(truth, f) for f in ("pose", "speed", "command", "jumped", "ped_xy")),
        np.full((2, 1), red, np.int8),
    )
    samples, future = watched(log, [0, 1], W, track=1)
    c = causes(samples, future, log, truth, cause_map(stop, (int(Movement.STRAIGHT),)))
    assert list(c.cause) == [Cause.LIGHT, Cause.NONE] and list(c.hidden_cause) == [False, True]
    assert (c.true_cause == Cause.LIGHT).all()
    # a signal of another movement does not stop a car turning left at that line
    turning = Samples(**{**samples.__dict__, "command": np.full(2, int(Movement.LEFT), np.int8)})
    c = causes(turning, future, log, truth, cause_map(stop, (int(Movement.STRAIGHT),)))
    assert (c.cause == Cause.NONE).all()
    # nor does a stop line behind the car, or one for the opposite direction
    straight = (int(Movement.STRAIGHT),)
    c = causes(samples, future, log, truth, cause_map(stop - np.array([15.0, 0.0]), straight))
    assert (c.cause == Cause.NONE).all() and (c.true_cause == Cause.NONE).all()
    c = causes(samples, future, log, truth, cause_map(stop, straight, heading=np.pi))
    assert (c.cause == Cause.NONE).all() and (c.true_cause == Cause.NONE).all()


def test_the_corridor_follows_the_coming_turn_even_after_a_wait() -> None:
    """A car that waits 3 s, then turns left on a 6 m radius: a vehicle on its coming path (not
    straight ahead) is in its region, one straight ahead (off the turn) is not."""
    pose = np.array([0.0, 0.0, 0.0])
    t = np.arange(1, 401) * 0.1
    go = np.clip(t - 3.0, 0.0, None) * 3.0  # [m] driven
    angle = np.clip(go / 6.0, 0.0, np.pi / 2)
    x = np.where(go < 6 * np.pi / 2, 6 * np.sin(angle), 6.0)
    y = np.where(go < 6 * np.pi / 2, 6 * (1 - np.cos(angle)), 6.0 + go - 6 * np.pi / 2)
    ahead = np.concatenate([[[0.0, 0.0]], np.stack([x, y], -1)])
    future = future_path(ahead, np.zeros(len(ahead), bool), 0, np.array([0]), CFG)
    on_turn = [6 * np.sin(1.33), 6 * (1 - np.cos(1.33)), 1.33]
    for other, want in ((on_turn, Cause.VEHICLE), ([10.0, 0.0, 0.0], Cause.NONE)):
        log, truth = scene([np.array([-30.0, 0.0, 0.0])], np.array([pose, other]))
        samples, _ = watched(log, [0], pose, track=1, v=2.0)
        c = causes(samples, future, log, truth)
        assert c.true_cause[0] == want and c.cause[0] == want, other


def test_in_visibility_agrees_with_a_polygon_test() -> None:
    log, _ = scene([EGO_BEHIND, EGO_BESIDE], np.array([W, L]))
    rng = np.random.default_rng(0)
    points = rng.uniform(-45, 45, (2, 4000, 2)) + np.array([10.0, 0.0])
    inside = in_visibility(points, np.array([0, 1]), log)
    for f in (0, 1):
        polygon = shapely.Polygon(log.visibility_polygons(f))
        want = shapely.contains_xy(polygon, points[f, :, 0], points[f, :, 1])
        boundary = shapely.distance(polygon.exterior, shapely.points(points[f])) < 1e-6
        assert (inside[f] == want)[~boundary].all()
    assert 0.1 < inside.mean() < 0.9


@pytest.mark.parametrize("source", [EGO, LBW])
def test_hidden_cause_rows_select_one_source(source: int) -> None:
    log, truth = scene([EGO_BEHIND, EGO_BESIDE], np.array([W, L]))
    samples, future = watched(log, [0, 1], W, track=1)
    c = causes(samples, future, log, truth)
    marked = Samples(**{**samples.__dict__, **c.__dict__, "source": np.array([EGO, LBW], np.int8)})
    rows = hidden_cause_rows(marked, source)
    assert list(rows.rows) == [source == EGO, source == LBW]
    assert list(rows.hidden_cause) == [source == EGO, False]
    assert hidden_cause_rows(marked, None).braking.all()


def test_a_drive_without_any_detection_has_no_detected_pedestrians() -> None:
    from types import SimpleNamespace

    from lbw.data.hidden import _detected_pedestrians, _detection_rows

    log = SimpleNamespace(
        det_xy=np.zeros((0, 2), np.float32), det_yaw=np.zeros(0, np.float32), det_kind=np.zeros(0, np.int8)
    )
    det_xy, _, det_kind = _detection_rows(log)
    xy, is_ped = _detected_pedestrians(det_xy, det_kind, np.full((3, 1), -1), np.array([0, 2]))
    assert xy.shape == (2, 1, 2) and not is_ped.any()
