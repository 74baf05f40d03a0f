"""Training samples and their labels (lbw.data.samples) rule by rule, on drives built here: tracks
and poses written down frame by frame, a stub town (a grid, no lanes, no lights), no simulator.
Expected labels are worked out by hand from the motion (a car going north at 5 m/s is 1 m
further north every 0.2 s, which is straight ahead in its own frame)."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from types import SimpleNamespace

import numpy as np
import pytest

import lbw.data.samples as samples_module
from lbw.bev.render import BevConfig, BevRenderer
from lbw.data.causes import CauseConfig, CauseMap
from lbw.data.commands import JunctionMap
from lbw.data.drive import DriveLog, DriveTruth
from lbw.data.hidden import LabelCauses
from lbw.data.samples import (
    EGO,
    LBW,
    PerceivedScenes,
    SampleConfig,
    Samples,
    _track_samples,
    _unmarked,
    bev_iou,
    ego_samples,
    estimation_metrics,
    extract_samples,
    lbw_samples,
    mark_causes,
)
from lbw.data.tracks import TrackHistory
from lbw.perception.ego import EgoPerception
from lbw.perception.lidar import HitKind
from lbw.sim.town import Movement, TownGrid

VEHICLE, PEDESTRIAN = int(HitKind.VEHICLE), int(HitKind.PEDESTRIAN)
NORTH = math.pi / 2


# -- builders --------------------------------------------------------------------------------------
def grid() -> TownGrid:
    """200 m x 200 m from (-50, -50) at 0.5 m, all drivable."""
    shape = (400, 400)
    return TownGrid(
        np.array([-50.0, -50.0]),
        0.5,
        np.ones(shape, bool),
        np.zeros(shape, np.float32),
        np.zeros(shape, bool),
    )


def stub_town() -> SimpleNamespace:
    """What the sample extraction reads of a town: no junction lanes, no lights, no crossings."""
    return SimpleNamespace(
        grid=grid(), lanes=[], junctions=[], lane_width=3.5, light_groups=[], crossings=[], sidewalk_width=3.0
    )


def junction_map(x0: float, x1: float, y0: float, y1: float) -> JunctionMap:
    """A junction area that is exactly the rectangle [x0, x1) x [y0, y1) of the grid's cells."""
    jm = JunctionMap.__new__(JunctionMap)
    jm.grid = g = grid()
    jm.mask = np.zeros(g.drivable.shape, np.uint8)
    cols = slice(int((x0 - g.origin[0]) / g.resolution), int((x1 - g.origin[0]) / g.resolution))
    rows = slice(int((y0 - g.origin[1]) / g.resolution), int((y1 - g.origin[1]) / g.resolution))
    jm.mask[rows, cols] = 1
    return jm


def drive_log(
    frames: int,
    detections: Sequence[tuple[int, float, float, float, int, int, int]] = (),
    ego_pose: np.ndarray | None = None,
    segment: np.ndarray | None = None,
    ranges: np.ndarray | None = None,
    lights: int = 0,
) -> DriveLog:
    """A drive of ``frames`` frames; ``detections`` are ``(frame, x, y, yaw, kind, track, truth)``,
    stored frame by frame in the order given."""
    det = sorted(detections, key=lambda d: d[0])
    offset = np.searchsorted([d[0] for d in det], np.arange(frames + 1), side="left").astype(np.int64)
    rays = 8 if ranges is None else ranges.shape[1]
    return DriveLog(
        np.zeros((frames, 3)) if ego_pose is None else ego_pose,
        np.zeros(frames),
        np.zeros(frames, np.int8),
        np.zeros(frames, np.int32) if segment is None else segment,
        np.full((frames, rays), 30.0, np.float16) if ranges is None else ranges,
        np.arange(frames * lights, dtype=np.int8).reshape(frames, lights) % 3,
        offset,
        np.array([d[1:3] for d in det], np.float64).reshape(-1, 2),
        np.array([d[3] for d in det], np.float64),
        np.array([d[4] for d in det], np.int8),
        np.array([d[5] for d in det], np.int32),
        np.array([d[6] for d in det], np.int32),
    )


def drive_truth(
    pose: np.ndarray, speed: np.ndarray | None = None, command: np.ndarray | None = None
) -> DriveTruth:
    t, n = pose.shape[:2]
    return DriveTruth(
        pose.astype(np.float32),
        np.zeros((t, n), np.float32) if speed is None else speed.astype(np.float32),
        np.zeros((t, n), np.int8) if command is None else command,
        np.zeros((t, n), bool),
        np.zeros((t, 0, 2), np.float32),
        np.zeros((t, 0), np.int8),
    )


def track(
    tid: int, frames: np.ndarray, xy: np.ndarray, yaw: float, truth: np.ndarray | int = 1, row0: int = 1000
) -> TrackHistory:
    frames = np.asarray(frames)
    truth = np.full(len(frames), truth) if np.isscalar(truth) else np.asarray(truth)
    return TrackHistory(tid, frames, xy, np.full(len(frames), yaw), row0 + frames, truth)


def samples_of(**fields) -> Samples:
    """``n`` samples with every field zero (waypoints (n, 2, 2)), some set by ``fields``."""
    n = len(next(iter(fields.values())))
    base = dict(
        frame=np.zeros(n, np.int32),
        source=np.full(n, LBW, np.int8),
        pose=np.zeros((n, 3)),
        exclude=np.full(n, -1, np.int64),
        speed=np.zeros(n, np.float32),
        command=np.zeros(n, np.int8),
        waypoints=np.zeros((n, 2, 2), np.float32),
        track=np.zeros(n, np.int32),
        true_index=np.zeros(n, np.int32),
        true_pose=np.zeros((n, 3)),
        true_speed=np.zeros(n, np.float32),
        true_command=np.zeros(n, np.int8),
        true_waypoints=np.zeros((n, 2, 2), np.float32),
        truth_valid=np.ones(n, bool),
        **_unmarked(n),
    )
    base.update(fields)
    return Samples(**base)


class FakeCauses:
    """Stands in for lbw.data.hidden.label_causes: records its arguments, returns marked values."""

    def __init__(self) -> None:
        self.calls: list[tuple[tuple, dict]] = []

    def __call__(self, samples, future, true_future, log, truth, town, **kw) -> LabelCauses:
        self.calls.append(((samples, future, true_future, log, truth, town), kw))
        n = len(samples)
        return LabelCauses(
            np.arange(n) % 2 == 0,
            np.full(n, 0.25, np.float16),
            np.full(n, 3, np.int8),
            np.arange(n) % 3 == 0,
            np.full(n, 4, np.int8),
        )


@pytest.fixture
def fake_causes(monkeypatch) -> FakeCauses:
    fake = FakeCauses()
    monkeypatch.setattr(samples_module, "label_causes", fake)
    return fake


# -- config and containers -------------------------------------------------------------------------
def test_the_horizon_is_the_waypoints_times_their_spacing() -> None:
    assert SampleConfig().horizon == 25  # 5 waypoints 0.5 s apart
    assert SampleConfig(waypoints=3, waypoint_step=4).horizon == 12
    assert (EGO, LBW) == (0, 1)  # stored in datasets


def test_unmarked_cause_fields_are_empty_of_the_stored_types() -> None:
    u = _unmarked(3)
    assert set(u) == {"brakes", "ahead_perceived", "cause", "hidden_cause", "true_cause"}
    assert u["brakes"].dtype == bool and u["brakes"].tolist() == [False] * 3
    assert u["ahead_perceived"].dtype == np.float16 and np.isnan(u["ahead_perceived"]).all()
    assert u["ahead_perceived"].shape == (3,)
    assert u["cause"].dtype == np.int8 and u["cause"].tolist() == [0] * 3
    assert u["hidden_cause"].dtype == bool and u["hidden_cause"].tolist() == [False] * 3
    assert u["true_cause"].dtype == np.int8 and u["true_cause"].tolist() == [0] * 3


def test_samples_concatenate_field_by_field_in_order() -> None:
    a = samples_of(frame=np.array([1, 2], np.int32), speed=np.array([1.0, 2.0], np.float32))
    b = samples_of(frame=np.array([7], np.int32), speed=np.array([7.0], np.float32))
    ab = Samples.concat([a, b])
    assert len(ab) == 3 and len(a) == 2 and len(b) == 1
    assert ab.frame.tolist() == [1, 2, 7] and ab.speed.tolist() == [1.0, 2.0, 7.0]
    assert ab.waypoints.shape == (3, 2, 2) and ab.frame.dtype == np.int32


# -- what the ego perceived ------------------------------------------------------------------------
def perceived_log() -> DriveLog:
    """Two frames: frame 0 one car (row 0) and a walker (row 1); frame 1 cars A (row 2) and B
    (row 4) and a walker (row 3). Four LiDAR rays of 10, 20, 30 and 40 m."""
    det = [
        (0, 30.0, 0.0, 0.0, VEHICLE, 5, 1),
        (0, 1.5, 2.5, 0.0, PEDESTRIAN, -1, 0),
        (1, 10.0, 5.0, 0.0, VEHICLE, 5, 1),
        (1, 3.0, -4.0, 0.0, PEDESTRIAN, -1, 0),
        (1, -6.0, 0.0, NORTH, VEHICLE, 6, 2),
    ]
    ego = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, NORTH]])
    ranges = np.array([[10.0, 20.0, 30.0, 40.0]] * 2, np.float16)
    return drive_log(2, det, ego_pose=ego, ranges=ranges, lights=3)


def test_a_scene_holds_the_frames_detections_but_the_viewers_own() -> None:
    log = perceived_log()
    scenes = PerceivedScenes(log)  # the default car: 4.5 m x 2 m
    s = scenes.scene(1, exclude=4)
    car_a = [[12.25, 6.0], [7.75, 6.0], [7.75, 4.0], [12.25, 4.0]]  # front-left, rear-left, ...
    assert np.allclose(s.boxes, [car_a])
    assert s.circles.tolist() == [[3.0, -4.0]] and s.circles.dtype == np.float64
    assert s.circle_radius == 0.3  # a walker's body
    assert s.lights.tolist() == log.lights[1].tolist() and len(s.lights) == 3
    # the visibility polygon: the rays' ends from the ego at (1, 2) heading north
    assert np.allclose(s.visibility, [[1.0, 12.0], [-19.0, 2.0], [1.0, -28.0], [41.0, 2.0]])
    # no exclusion: both cars (B heads north: 4.5 m along y)
    both = scenes.scene(1)
    assert both.boxes.shape == (2, 4, 2)
    assert np.allclose(both.boxes[1], [[-7.0, 2.25], [-7.0, -2.25], [-5.0, -2.25], [-5.0, 2.25]])
    # the ego's own box, drawn for a watched car
    drawn = scenes.scene(1, exclude=4, draw_ego=True)
    assert np.allclose(drawn.boxes, [car_a, [[0.0, 4.25], [0.0, -0.25], [2.0, -0.25], [2.0, 4.25]]])
    # frame 0: the other frame's rows
    first = scenes.scene(0, exclude=0)
    assert first.boxes.shape == (0, 4, 2) and first.circles.tolist() == [[1.5, 2.5]]
    assert np.allclose(first.visibility, [[10.0, 0.0], [0.0, 20.0], [-30.0, 0.0], [0.0, -40.0]], atol=1e-9)


def test_scenes_use_the_given_vehicle_size_and_walker_radius() -> None:
    log = perceived_log()
    scenes = PerceivedScenes(log, EgoPerception(box_length=4.0, box_width=1.0, pedestrian_radius=0.0))
    s = scenes.scene(1, exclude=4, draw_ego=True)
    assert np.allclose(
        s.boxes,
        [
            [[12.0, 5.5], [8.0, 5.5], [8.0, 4.5], [12.0, 4.5]],
            [[0.5, 4.0], [0.5, 0.0], [1.5, 0.0], [1.5, 4.0]],
        ],
    )
    assert s.circle_radius == 0.0  # zero is a radius, not "use the default"
    assert PerceivedScenes(log, EgoPerception(pedestrian_radius=0.7)).scene(0).circle_radius == 0.7


def test_a_samples_scene_leaves_its_viewer_out_and_draws_the_ego_for_watched_cars() -> None:
    scenes = PerceivedScenes(perceived_log())
    rows = samples_of(
        frame=np.array([1, 1, 0], np.int32),
        exclude=np.array([4, 2, -1], np.int64),
        source=np.array([LBW, EGO, EGO], np.int8),
    )
    watched = scenes.sample(rows, 0)
    assert watched.boxes.shape == (2, 4, 2) and np.allclose(watched.boxes[0, 0], [12.25, 6.0])
    assert np.allclose(watched.boxes[1, 0], [0.0, 4.25])  # the ego's box
    own = scenes.sample(rows, 1)
    assert own.boxes.shape == (1, 4, 2) and np.allclose(own.boxes[0, 0], [-7.0, 2.25])  # B only
    first = scenes.sample(rows, 2)
    assert first.boxes.shape == (1, 4, 2) and np.allclose(first.boxes[0, 0], [32.25, 1.0])


# -- ego samples -----------------------------------------------------------------------------------
def ego_drive() -> tuple[DriveLog, DriveTruth]:
    """34 frames, two segments (the ego is moved at frame 20). Frames 0-19 the ego heads north and
    slides east 1 m a frame from (0, 0); frames 20-33 it heads west and drives west 0.5 m a frame
    from (100, 50). Speed 0.1 x frame, command frame % 4."""
    f = np.arange(34)
    pose = np.where(
        (f < 20)[:, None],
        np.stack([f * 1.0, 0.0 * f, np.full(34, NORTH)], -1),
        np.stack([100.0 - 0.5 * (f - 20), np.full(34, 50.0), np.full(34, math.pi)], -1),
    )
    log = drive_log(34, ego_pose=pose, segment=(f >= 20).astype(np.int32))
    log = DriveLog(**{**log.__dict__, "ego_speed": 0.1 * f, "ego_command": (f % 4).astype(np.int8)})
    return log, drive_truth(pose[:, None])


def test_ego_labels_are_its_future_positions_in_its_frame_at_each_frame(fake_causes) -> None:
    log, truth = ego_drive()
    cfg = SampleConfig(waypoints=3, waypoint_step=2)  # 0.2 s apart, horizon 6 frames
    s = ego_samples(log, truth, stub_town(), cfg)
    # labels need 6 frames ahead in the same segment: 0-13 and 20-27
    expected = list(range(14)) + list(range(20, 28))
    assert s.frame.tolist() == expected and s.frame.dtype == np.int32
    # heading north, moving east: the future is to the right, 2 m per waypoint
    assert np.allclose(s.waypoints[s.frame == 3], [[[0.0, -2.0], [0.0, -4.0], [0.0, -6.0]]], atol=1e-6)
    # heading west, moving west: straight ahead, 1 m per waypoint
    assert np.allclose(s.waypoints[s.frame == 25], [[[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]], atol=1e-6)
    assert s.waypoints.dtype == np.float32 and s.waypoints.shape == (22, 3, 2)
    assert np.array_equal(s.true_waypoints, s.waypoints)
    assert np.array_equal(s.pose, log.ego_pose[expected]) and np.array_equal(s.true_pose, s.pose)
    assert np.allclose(s.speed, 0.1 * np.array(expected)) and s.speed.dtype == np.float32
    assert np.array_equal(s.true_speed, s.speed) and s.true_speed.dtype == np.float32
    assert s.command.tolist() == [f % 4 for f in expected] and s.true_command.tolist() == s.command.tolist()
    assert (s.source == EGO).all() and s.source.dtype == np.int8
    assert (s.exclude == -1).all() and s.exclude.dtype == np.int64  # the ego is no detection
    assert (s.track == -1).all() and s.track.dtype == np.int32
    assert (s.true_index == 0).all() and s.true_index.dtype == np.int32
    assert s.truth_valid.all() and s.truth_valid.dtype == bool


def test_ego_samples_are_marked_with_their_causes_along_the_egos_own_path(fake_causes) -> None:
    log, truth = ego_drive()
    cfg = SampleConfig(waypoints=3, waypoint_step=2, causes=CauseConfig(path_step=3, path_horizon=9))
    town = stub_town()
    s = ego_samples(log, truth, town, cfg)
    ((args, kw),) = fake_causes.calls
    marked, future, true_future, log_arg, truth_arg, cause_map = args
    assert log_arg is log and truth_arg is truth and isinstance(cause_map, CauseMap)
    assert cause_map.grid is town.grid and len(cause_map.stop_a) == 0
    assert kw == {"dt": pytest.approx(0.2), "half_length": 2.25, "cfg": cfg.causes}
    assert marked.frame.tolist() == s.frame.tolist() and np.isnan(marked.ahead_perceived).all()
    # the path: every 3 frames, 3 times; it stops where the segment ends (frame 19)
    at = {int(f): i for i, f in enumerate(s.frame)}
    assert np.allclose(future[at[0]], [[3.0, 0.0], [6.0, 0.0], [9.0, 0.0]])
    assert np.allclose(future[at[13]], [[16.0, 0.0], [19.0, 0.0], [19.0, 0.0]])
    assert np.allclose(future[at[20]], [[98.5, 50.0], [97.0, 50.0], [95.5, 50.0]])
    assert np.allclose(future[at[27]], [[95.0, 50.0], [93.5, 50.0], [93.5, 50.0]])  # the drive ends at 33
    assert np.array_equal(true_future, future)
    # what label_causes said is what the samples say
    n = len(s)
    assert s.brakes.tolist() == (np.arange(n) % 2 == 0).tolist()
    assert s.hidden_cause.tolist() == (np.arange(n) % 3 == 0).tolist()
    assert (s.cause == 3).all() and (s.true_cause == 4).all() and (s.ahead_perceived == 0.25).all()


def test_mark_causes_hands_the_waypoint_interval_and_the_front_bumper(fake_causes) -> None:
    log, truth = ego_drive()
    s = samples_of(frame=np.array([0, 1], np.int32))
    future = np.zeros((2, 4, 2))
    true_future = np.ones((2, 4, 2))
    marked = mark_causes(s, future, true_future, log, truth, stub_town(), SampleConfig())
    ((args, kw),) = fake_causes.calls
    assert args[0] is s and args[1] is future and args[2] is true_future
    assert kw["dt"] == pytest.approx(0.5) and kw["half_length"] == 2.25 and kw["cfg"] == CauseConfig()
    assert marked.brakes.tolist() == [True, False] and marked.frame.tolist() == [0, 1]


def test_an_ego_label_brakes_when_its_last_half_second_is_slow() -> None:
    """The real cause labelling, waypoints 0.5 s apart: the ego drives east at 5 m/s (0.5 m a
    frame) and stands from frame 40 on. A label brakes when its last half second (frames t + 20 to
    t + 25) is 1.5 m/s slower than now: up to t = 15 it is 2.5 m (5 m/s), at 16 2 m (4 m/s), at 17
    1.5 m (3 m/s, 2 m/s slower), from 20 on nothing."""
    f = np.arange(60)
    pose = np.stack([0.5 * np.minimum(f, 40), 0.0 * f, 0.0 * f], -1)
    far = [(0, -40.0, -40.0, 0.0, VEHICLE, -1, 0)]  # (label_causes needs a detection somewhere)
    log = drive_log(60, far, ego_pose=pose)
    log = DriveLog(**{**log.__dict__, "ego_speed": np.where(f < 40, 5.0, 0.0)})
    s = ego_samples(log, drive_truth(pose[:, None]), stub_town(), SampleConfig())
    assert s.frame.tolist() == list(range(35))
    assert s.brakes.tolist() == [t >= 17 for t in range(35)]
    assert s.hidden_cause.tolist() == (s.brakes & (s.cause == 0)).tolist()


# -- LbW samples of one track ----------------------------------------------------------------------
NORTH_TRACK = np.arange(10, 30)  # frames; unobserved at 15


def north_track() -> tuple[TrackHistory, DriveLog, DriveTruth]:
    """A watched car heading north at 5 m/s (0.5 m a frame) from (2, 3), tracked at frames 10-29
    but not at 15; 18 of its observations are truth vehicle 2, one (frame 12) vehicle 1. The truth: vehicle 2
    is 0.2 m east of the track, heading 0.1 rad left of north, at 4.8 m/s, command RIGHT; it was
    respawned into frame 20."""
    frames = NORTH_TRACK[NORTH_TRACK != 15]
    xy = np.stack([np.full(len(frames), 2.0), 3.0 + 0.5 * (frames - 10)], -1)
    truth_ids = np.where(frames == 12, 1, 2)
    tr = track(7, frames, xy, NORTH, truth_ids)
    log = drive_log(40)
    f = np.arange(40)
    pose = np.zeros((40, 6, 3))
    pose[:, 2] = np.stack([np.full(40, 2.2), 3.0 + 0.5 * (f - 10), np.full(40, NORTH + 0.1)], -1)
    pose[:, 5] = [50.0, 50.0, 0.0]
    speed = np.zeros((40, 6))
    speed[:, 2] = 4.8
    command = np.zeros((40, 6), np.int8)
    command[:, 2] = int(Movement.RIGHT)
    truth = drive_truth(pose, speed, command)
    truth.jumped[20, 2] = True
    return tr, log, truth


NO_JUNCTIONS = junction_map(0.0, 0.0, 0.0, 0.0)
SHORT = SampleConfig(waypoints=3, waypoint_step=2)  # labels 0.2 s apart, horizon 6 frames


def test_watched_labels_are_the_tracks_smoothed_future_in_its_smoothed_frame() -> None:
    tr, log, truth = north_track()
    drops: Counter = Counter()
    s, _, _ = _track_samples(tr, log, truth, NO_JUNCTIONS, SHORT, drops)
    # every frame of the span whose 6 frames ahead are tracked: 10-23 (15 too, unobserved)
    assert s.frame.tolist() == list(range(10, 24)) and s.frame.dtype == np.int32
    assert drops == Counter(future_not_tracked=6)
    # straight ahead, 1 m per waypoint (0.2 s at 5 m/s)
    assert np.allclose(s.waypoints, [[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]], atol=1e-5)
    assert s.waypoints.dtype == np.float32 and s.waypoints.shape == (14, 3, 2)
    assert np.allclose(s.pose[:, 0], 2.0) and np.allclose(s.pose[:, 1], 3.0 + 0.5 * np.arange(14))
    assert np.allclose(s.pose[:, 2], NORTH)
    assert np.allclose(s.speed, 5.0, atol=1e-4) and s.speed.dtype == np.float32
    assert (s.source == LBW).all() and s.source.dtype == np.int8
    assert (s.track == 7).all() and s.track.dtype == np.int32
    assert (s.command == Movement.FOLLOW).all() and s.command.dtype == np.int8  # no junction near
    # the viewer's own detection row where it was observed (row 1000 + frame here), else none
    assert s.exclude.tolist() == [1000 + f if f != 15 else -1 for f in range(10, 24)]
    assert s.exclude.dtype == np.int64


def test_watched_truth_is_the_vehicle_behind_most_observations_in_its_own_frame() -> None:
    tr, log, truth = north_track()
    s, _, _ = _track_samples(tr, log, truth, NO_JUNCTIONS, SHORT, Counter())
    assert (s.true_index == 2).all() and s.true_index.dtype == np.int32
    assert np.allclose(s.true_pose[:, 0], 2.2) and np.allclose(s.true_pose[:, 2], NORTH + 0.1)
    assert s.true_pose.dtype == np.float64
    # 1 m north per waypoint, seen from a heading 0.1 rad left of north: ahead and to the right
    d = np.array([1.0, 2.0, 3.0])[:, None]
    assert np.allclose(s.true_waypoints, d * [math.cos(0.1), -math.sin(0.1)], atol=1e-5)
    assert s.true_waypoints.dtype == np.float32
    assert np.allclose(s.true_speed, 4.8) and (s.true_command == Movement.RIGHT).all()
    # respawned into frame 20: no sample whose next 6 frames hold frame 20 is valid
    assert s.truth_valid.tolist() == [f < 14 or f >= 20 for f in range(10, 24)]
    # a tie between two vehicles: the lower index
    tie = track(7, tr.frames[1:], tr.xy[1:], NORTH, np.r_[np.full(9, 5), np.full(9, 2)])
    s2, _, _ = _track_samples(tie, log, truth, NO_JUNCTIONS, SHORT, Counter())
    assert (s2.true_index == 2).all()


def test_watched_poses_are_smoothed_over_the_configured_window() -> None:
    """A car going east on y = 0 whose detection at frame 20 is 1 m off to the left. Smoothing
    over 1 frame either side (tricube weights 1 at 0, (1 - (1/2)^3)^3 = (7/8)^3 at +-1; a
    symmetric window's linear fit at its centre is the weighted mean): y = 1 / (1 + 2 (7/8)^3)
    at frame 20 and (7/8)^3 / (1 + 2 (7/8)^3) at 19 and 21."""
    frames = np.arange(10, 40)
    xy = np.stack([0.5 * frames, np.where(frames == 20, 1.0, 0.0)], -1)
    log, truth = drive_log(50), drive_truth(np.zeros((50, 2, 3)))
    cfg = SampleConfig(waypoints=2, waypoint_step=2, smoothing_window=1)
    s, _, _ = _track_samples(track(1, frames, xy, 0.0), log, truth, NO_JUNCTIONS, cfg, Counter())
    w = (7 / 8) ** 3
    y = dict(zip(s.frame.tolist(), s.pose[:, 1].tolist(), strict=True))
    assert y[20] == pytest.approx(1 / (1 + 2 * w)) and y[19] == pytest.approx(w / (1 + 2 * w))
    assert y[21] == pytest.approx(w / (1 + 2 * w)) and y[18] == pytest.approx(0.0, abs=1e-12)


def test_a_track_with_a_detection_row_per_observation_missing_is_refused() -> None:
    tr, log, truth = north_track()
    broken = TrackHistory(tr.id, tr.frames, tr.xy, tr.yaw, tr.detection[:-1], tr.truth)
    with pytest.raises(ValueError):
        _track_samples(broken, log, truth, NO_JUNCTIONS, SHORT, Counter())


def test_watched_paths_follow_the_track_and_the_truth_to_their_breaks() -> None:
    tr, log, truth = north_track()
    cfg = SampleConfig(waypoints=3, waypoint_step=2, causes=CauseConfig(path_step=2, path_horizon=8))
    s, path, true_path = _track_samples(tr, log, truth, NO_JUNCTIONS, cfg, Counter())
    assert path.shape == (14, 4, 2) and true_path.shape == (14, 4, 2)
    # the track's smoothed positions 2, 4, 6, 8 frames on; past its end (29) the last one
    assert np.allclose(path[0], [[2.0, 4.0], [2.0, 5.0], [2.0, 6.0], [2.0, 7.0]], atol=1e-6)
    assert np.allclose(path[13], [[2.0, 10.5], [2.0, 11.5], [2.0, 12.5], [2.0, 12.5]], atol=1e-6)
    # the truth's positions, up to the respawn into frame 20
    assert np.allclose(true_path[0], [[2.2, 4.0], [2.2, 5.0], [2.2, 6.0], [2.2, 7.0]], atol=1e-6)
    assert np.allclose(true_path[4], [[2.2, 6.0], [2.2, 7.0], [2.2, 7.0], [2.2, 7.0]], atol=1e-6)
    assert np.allclose(true_path[10], [[2.2, 9.0], [2.2, 10.0], [2.2, 11.0], [2.2, 12.0]], atol=1e-6)


def gappy_track() -> tuple[TrackHistory, DriveLog, DriveTruth]:
    """A car going east 0.5 m a frame, tracked at frames 0-9, 13-19 and 22-49 (gaps of 3 and 2
    frames); the ego is moved at frame 40 (a new segment)."""
    frames = np.r_[0:10, 13:20, 22:50]
    xy = np.stack([0.5 * frames, np.zeros(len(frames))], -1)
    f = np.arange(60)
    log = drive_log(60, segment=(f >= 40).astype(np.int32))
    pose = np.zeros((60, 2, 3))
    pose[:, 1, 0] = 0.5 * f
    return track(3, frames, xy, 0.0), log, drive_truth(pose)


def test_watched_candidates_are_dropped_for_an_untracked_future_a_respawn_or_a_long_gap() -> None:
    tr, log, truth = gappy_track()
    cfg = SampleConfig(waypoints=2, waypoint_step=2, max_gap=2)  # horizon 4 frames
    drops: Counter = Counter()
    s, path, _ = _track_samples(tr, log, truth, NO_JUNCTIONS, cfg, drops)
    # 46-49: the track ends at 49; 36-39: the ego respawns at 40; 8-10: the 3-frame gap 10-12 lies
    # within the next 4 frames (a gap of 2, 20-21, is allowed, and so is part of the long one)
    assert drops == Counter(future_not_tracked=4, ego_respawned=4, track_gap=3)
    assert s.frame.tolist() == list(range(0, 8)) + list(range(11, 36)) + list(range(40, 46))
    assert np.allclose(s.waypoints, [[1.0, 0.0], [2.0, 0.0]], atol=1e-5)
    assert s.exclude[s.frame == 11].tolist() == [-1] and s.exclude[s.frame == 13].tolist() == [1013]


def test_the_tracked_path_breaks_at_a_gap_longer_than_allowed() -> None:
    """The gappy track 100 frames later (its span starts at 100): the 3 unobserved frames 110-112
    (over max_gap 2) break its path, the 2 frames 120-121 do not. Positions every 2 frames."""
    tr, _, _ = gappy_track()
    tr = track(3, tr.frames + 100, tr.xy + [50.0, 0.0], 0.0)  # x = 0.5 x frame still
    log, truth = drive_log(160), drive_truth(np.zeros((160, 2, 3)))
    causes = CauseConfig(path_step=2, path_horizon=8)
    s, path, _ = _track_samples(
        tr, log, truth, NO_JUNCTIONS, SampleConfig(2, 2, max_gap=2, causes=causes), Counter()
    )
    at = {int(f): i for i, f in enumerate(s.frame)}
    assert np.allclose(path[at[104], :, 0], [53.0, 54.0, 54.0, 54.0], atol=1e-6)  # 106, 108, then 110
    assert np.allclose(path[at[105], :, 0], [53.5, 54.5, 54.5, 54.5], atol=1e-6)  # 107, 109, then 111
    assert np.allclose(path[at[111], :, 0], [55.5] * 4, atol=1e-6)  # in the gap: every frame of it breaks
    assert np.allclose(path[at[112], :, 0], [57.0, 58.0, 59.0, 60.0], atol=1e-6)  # its last frame: on
    assert np.allclose(path[at[113], :, 0], [57.5, 58.5, 59.5, 60.5], atol=1e-6)  # across 120-121
    # 3 frames allowed: no break
    s, path, _ = _track_samples(
        tr, log, truth, NO_JUNCTIONS, SampleConfig(2, 2, max_gap=3, causes=causes), Counter()
    )
    assert np.allclose(path[list(s.frame).index(104), :, 0], [53.0, 54.0, 55.0, 56.0], atol=1e-6)


# a junction area x in [40, 50), |y| < 2; a car going east at 8 m/s from x = 33.3 (frame 10)
JUNCTION = junction_map(40.0, 50.0, -2.0, 2.0)


def crossing_track() -> tuple[TrackHistory, DriveLog, DriveTruth]:
    """Tracked at frames 10-31: outside the junction at 10-18, inside at 19-30, out at 31."""
    frames = np.arange(10, 32)
    xy = np.stack([33.3 + 0.8 * (frames - 10), np.zeros(len(frames))], -1)
    f = np.arange(40)
    pose = np.zeros((40, 2, 3))
    pose[:, 1, 0] = 33.3 + 0.8 * (f - 10)
    return track(4, frames, xy, 0.0), drive_log(40), drive_truth(pose)


def test_watched_commands_come_from_the_tracks_path_through_the_junction() -> None:
    tr, log, truth = crossing_track()
    cfg = SampleConfig(waypoints=2, waypoint_step=2)  # horizon 4 frames: candidates 10-27
    drops: Counter = Counter()
    s, _, _ = _track_samples(tr, log, truth, JUNCTION, cfg, drops)
    # 6.7 m from it, in it and through it: straight (the track shows the exit at its last frame)
    assert s.frame.tolist() == list(range(10, 28)) and (s.command == Movement.STRAIGHT).all()
    assert (s.true_command == 0).all()  # the truth's own (FOLLOW here), not the inferred one
    assert drops == Counter(future_not_tracked=4)


def test_a_command_the_tracks_window_does_not_show_drops_the_candidate() -> None:
    """With 10 frames of the track either side, the exit (frame 31) is seen from frame 21 on; of
    those, entering at 19, 21-27 also see where the car came in: only they keep a command."""
    tr, log, truth = crossing_track()
    cfg = SampleConfig(waypoints=2, waypoint_step=2, command_horizon=10)
    drops: Counter = Counter()
    s, _, _ = _track_samples(tr, log, truth, JUNCTION, cfg, drops)
    assert s.frame.tolist() == list(range(21, 28)) and (s.command == Movement.STRAIGHT).all()
    assert drops == Counter(future_not_tracked=4, command_unknown=11)
    # 3 frames either side: no candidate shows both ends, none is kept
    drops = Counter()
    assert _track_samples(tr, log, truth, JUNCTION, SampleConfig(2, 2, command_horizon=3), drops) is None
    assert drops == Counter(future_not_tracked=4, command_unknown=18)


# -- LbW samples of a drive ------------------------------------------------------------------------
def watched_drive() -> tuple[DriveLog, DriveTruth]:
    """30 frames. Track 9: a car (truth 1, really 0.3 m further north) going east 0.5 m a frame,
    seen at every frame. Track 4:
    seen at frames 20-24 only (5 hits, truth 2, standing). Track 6: 3 hits at 10, 12 and 15 (truth
    3). Untracked vehicle detections and a tracked walker do not make tracks."""
    det = [(f, 0.5 * f, 10.0, 0.0, VEHICLE, 9, 1) for f in range(30)]
    det += [(f, 20.0, -10.0, NORTH, VEHICLE, 4, 2) for f in range(20, 25)]
    det += [(f, -20.0, 0.0, 0.0, VEHICLE, 6, 3) for f in (10, 12, 15)]
    det += [(f, 5.0, 5.0, 0.0, VEHICLE, -1, 3) for f in range(30)]
    det += [(f, 1.0, 1.0, 0.0, PEDESTRIAN, 11, 0) for f in range(30)]
    f = np.arange(30)
    pose = np.zeros((30, 4, 3))
    pose[:, 1] = np.stack([0.5 * f, np.full(30, 10.3), np.zeros(30)], -1)  # 0.3 m left of its track
    pose[:, 2] = [20.0, -10.0, NORTH]
    pose[:, 3] = [-20.0, 0.0, 0.0]
    return drive_log(30, det), drive_truth(pose)


CFG = SampleConfig(waypoints=2, waypoint_step=2)  # horizon 4 frames


def test_lbw_samples_watch_every_track_with_enough_hits(fake_causes) -> None:
    log, truth = watched_drive()
    s, drops = lbw_samples(log, truth, stub_town(), CFG)
    # track 4 (5 hits: enough) gives frame 20; track 9 frames 0-25; track 6 is too short
    assert s.track.tolist() == [4] + [9] * 26
    assert s.frame.tolist() == [20] + list(range(26))
    assert drops == Counter(future_not_tracked=4 + 4, short_track=6)  # 10-15: 6 frames of track 6
    assert np.allclose(s.waypoints[0], 0.0, atol=1e-6)  # standing
    assert np.allclose(s.waypoints[1:], [[1.0, 0.0], [2.0, 0.0]], atol=1e-5)
    assert s.true_index.tolist() == [2] + [1] * 26
    # the causes are marked once, for all tracks together, along their tracked and true paths
    ((args, kw),) = fake_causes.calls
    marked, future, true_future = args[:3]
    assert args[3] is log and args[4] is truth
    assert marked.track.tolist() == s.track.tolist() and future.shape == true_future.shape == (27, 80, 2)
    assert np.allclose(future[0], [20.0, -10.0]) and np.allclose(future[1, 0], [2.5, 10.0])
    assert np.allclose(true_future[0], [20.0, -10.0]) and np.allclose(true_future[1, 1], [5.0, 10.3])
    assert kw["dt"] == pytest.approx(0.2) and kw["half_length"] == 2.25
    assert s.brakes.tolist() == (np.arange(27) % 2 == 0).tolist() and (s.true_cause == 4).all()


def test_lbw_samples_need_min_track_hits(fake_causes) -> None:
    log, truth = watched_drive()
    s, drops = lbw_samples(
        log, truth, stub_town(), SampleConfig(waypoints=2, waypoint_step=2, min_track_hits=6)
    )
    assert s.track.tolist() == [9] * 26
    assert drops == Counter(future_not_tracked=4, short_track=6 + 5)


def test_a_drive_without_watched_samples_has_only_ego_samples(fake_causes) -> None:
    log, truth = watched_drive()
    none, drops = lbw_samples(
        log, truth, stub_town(), SampleConfig(waypoints=2, waypoint_step=2, min_track_hits=50)
    )
    assert none is None and drops == Counter(short_track=30 + 5 + 6)
    assert not fake_causes.calls
    s, drops = extract_samples(
        log, truth, stub_town(), SampleConfig(waypoints=2, waypoint_step=2, min_track_hits=50)
    )
    assert (s.source == EGO).all() and s.frame.tolist() == list(range(26))
    assert drops == Counter(short_track=41)


def test_extract_samples_puts_the_ego_first_then_the_watched(fake_causes) -> None:
    log, truth = watched_drive()
    s, drops = extract_samples(log, truth, stub_town(), CFG)
    assert s.source.tolist() == [EGO] * 26 + [LBW] * 27
    assert s.frame.tolist() == list(range(26)) + [20] + list(range(26))
    assert drops == Counter(future_not_tracked=8, short_track=6)
    assert len(fake_causes.calls) == 2  # the ego's, then the watched cars'
    for args, _ in fake_causes.calls:
        assert args[3] is log and args[4] is truth


# -- estimates against the truth -------------------------------------------------------------------
def test_estimation_metrics_compare_valid_watched_samples_with_the_truth() -> None:
    true_wp = np.tile(np.array([[2.0, 0.0], [4.0, 0.5], [6.0, 1.5]], np.float32), (5, 1, 1))
    off = np.zeros((5, 3, 2), np.float32)
    off[0] = [[3.0, 4.0], [0.0, 1.0], [0.0, 0.0]]  # errors 5, 1, 0
    off[1] = [[0.0, 0.0], [0.0, 3.0], [0.0, -4.0]]  # 0, 3, 4
    off[2] = [[1.0, 0.0], [2.0, 0.0], [-8.0, 0.0]]  # 1, 2, 8
    off[3] = off[4] = 50.0  # not counted
    wp = true_wp + off
    s = samples_of(
        source=np.array([LBW, LBW, LBW, LBW, EGO], np.int8),
        truth_valid=np.array([True, True, True, False, True]),
        command=np.array([1, 2, 3, 0, 0], np.int8),
        true_command=np.array([1, 2, 0, 1, 1], np.int8),
        speed=np.array([5.0, 6.0, 7.0, 0.0, 0.0], np.float32),
        true_speed=np.array([5.5, 5.0, 7.0, 9.0, 9.0], np.float32),
        waypoints=wp,
        true_waypoints=true_wp,
        pose=np.array([[3.0, 4.0, 3.1], [0.0, 0.0, 0.2], [1.0, 1.0, 0.0], [9, 9, 0], [9, 9, 0]]),
        true_pose=np.array([[0.0, 0.0, -3.1], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0, 0, 0], [0, 0, 0]]),
    )
    m = estimation_metrics(s)
    assert set(m) == {
        "command_accuracy",
        "speed_mae",
        "waypoint_ade",
        "waypoint_fde",
        "pose_error",
        "heading_error_deg",
    }
    assert m["command_accuracy"] == pytest.approx(2 / 3)
    assert m["speed_mae"] == pytest.approx((0.5 + 1.0 + 0.0) / 3)
    assert m["waypoint_ade"] == pytest.approx((5 + 1 + 0 + 0 + 3 + 4 + 1 + 2 + 8) / 9)
    assert m["waypoint_fde"] == pytest.approx((0 + 4 + 8) / 3)  # the last waypoint
    assert m["pose_error"] == pytest.approx((5 + 1 + 0) / 3)
    # 3.1 and -3.1 rad are 0.083 rad apart across +-pi, not 6.2
    gap = 2 * math.pi - 6.2
    assert m["heading_error_deg"] == pytest.approx(math.degrees(gap + 0.2 + 0.0) / 3, rel=1e-6)
    assert all(isinstance(v, float) for v in m.values())


def test_estimation_metrics_without_valid_watched_samples_are_nan() -> None:
    s = samples_of(
        source=np.array([EGO, LBW], np.int8),
        truth_valid=np.array([True, False]),
        speed=np.array([1.0, 2.0], np.float32),
    )
    m = estimation_metrics(s)
    assert set(m) == {
        "command_accuracy",
        "speed_mae",
        "waypoint_ade",
        "waypoint_fde",
        "pose_error",
        "heading_error_deg",
    }
    assert all(math.isnan(v) for v in m.values())


# -- BEV IoU ---------------------------------------------------------------------------------------
def renderer() -> BevRenderer:
    """A 40 m x 40 m grid at 1 m, the viewer 10 m above its bottom (no map: bev_iou draws no map)."""
    r = BevRenderer.__new__(BevRenderer)
    r.config = BevConfig(size=40, resolution=1.0, behind=10.0)
    return r


def iou_drive() -> tuple[DriveLog, DriveTruth]:
    """The ego at the origin sees a diamond of radius 25 m (4 rays). Truth: 0 the ego, 1 the watched
    car W at (7, 0), 2 X at (15, 0), 3 Y at (20, 12), 4 Z1 at (28, 12), 5 Z2 at (20, -14), all
    heading east, 4 m x 2 m. Detected at frame 0: W (row 0), X, a ghost G at (15, 6) that is no car,
    and Y; Z1 and Z2 are not. X, G and the ego lie in the diamond, Y, Z1 and Z2 outside it. Frame
    1: the same truth, only W detected."""
    vehicles = np.array([[0, 0], [7, 0], [15, 0], [20, 12], [28, 12], [20, -14]], float)
    det = [(0, 7.0, 0.0, 0.0, VEHICLE, 1, 1), (0, 15.0, 0.0, 0.0, VEHICLE, 2, 2)]
    det += [(0, 15.0, 6.0, 0.0, VEHICLE, 3, 2), (0, 20.0, 12.0, 0.0, VEHICLE, 4, 3)]
    det += [(1, 7.0, 0.0, 0.0, VEHICLE, 1, 1)]
    log = drive_log(2, det, ranges=np.full((2, 4), 25.0, np.float16))
    pose = np.zeros((2, 6, 3))
    pose[:, :, :2] = vehicles
    return log, drive_truth(pose)


def test_bev_iou_compares_the_estimated_and_the_true_bev_inside_and_outside_the_egos_view() -> None:
    """Visible: estimated {ego, X, G}, true {ego, X}: IoU 2/3. Not visible: estimated {Y}, true
    {Y, Z1, Z2}: 1/3. Same-sized boxes on whole cells, none overlapping: ratios of box counts."""
    log, truth = iou_drive()
    scenes = PerceivedScenes(log, EgoPerception(box_length=4.0, box_width=2.0))
    w = np.array([7.0, 0.0, 0.0])
    s = samples_of(
        frame=np.array([0], np.int32),
        exclude=np.array([0], np.int64),
        true_index=np.array([1], np.int32),
        pose=w[None],
        true_pose=w[None],
    )
    iou = bev_iou(s, scenes, truth, renderer())
    assert iou["bev_iou_samples"] == 1
    assert iou["bev_iou_visible"] == pytest.approx(2 / 3)
    assert iou["bev_iou_occluded"] == pytest.approx(1 / 3)
    assert isinstance(iou["bev_iou_samples"], int) and isinstance(iou["bev_iou_visible"], float)


def test_bev_iou_pools_the_valid_watched_samples() -> None:
    """Frame 0 as above; at frame 1 only W is detected: estimated {ego} against true {ego, X}
    visible, nothing against {Y, Z1, Z2} not. Pooled: visible (2 + 1) / (3 + 2) boxes, not visible
    (1 + 0) / (3 + 3). An invalid watched sample and an ego sample do not count."""
    log, truth = iou_drive()
    scenes = PerceivedScenes(log, EgoPerception(box_length=4.0, box_width=2.0))
    w = np.array([7.0, 0.0, 0.0])
    s = samples_of(
        frame=np.array([0, 1, 1, 1], np.int32),
        source=np.array([LBW, LBW, LBW, EGO], np.int8),
        truth_valid=np.array([True, True, False, True]),
        exclude=np.array([0, 4, 4, -1], np.int64),
        true_index=np.array([1, 1, 1, 0], np.int32),
        pose=np.stack([w, w, w, np.zeros(3)]),
        true_pose=np.stack([w, w, w, np.zeros(3)]),
    )
    iou = bev_iou(s, scenes, truth, renderer())
    assert iou["bev_iou_samples"] == 2
    assert iou["bev_iou_visible"] == pytest.approx(3 / 5)
    assert iou["bev_iou_occluded"] == pytest.approx(1 / 6)


def test_bev_iou_of_a_single_cell_is_one() -> None:
    """Cars of 0.5 m x 0.5 m inside cells: the ego (visible) and one car Q beyond the diamond, both
    estimated where they are. Each region's union is one cell, and its IoU 1."""
    det = [(0, 7.5, 0.5, 0.0, VEHICLE, 1, 1), (0, 25.5, 10.5, 0.0, VEHICLE, 2, 2)]
    log = drive_log(1, det, ranges=np.full((1, 4), 25.0, np.float16))
    pose = np.array([[[0.0, 0.0, 0.0], [7.5, 0.5, 0.0], [25.5, 10.5, 0.0]]])
    scenes = PerceivedScenes(log, EgoPerception(box_length=0.5, box_width=0.5))
    w = np.array([[7.5, 0.5, 0.0]])
    s = samples_of(
        frame=np.array([0], np.int32),
        exclude=np.array([0], np.int64),
        true_index=np.array([1], np.int32),
        pose=w,
        true_pose=w,
    )
    iou = bev_iou(s, scenes, drive_truth(pose), renderer())
    assert iou == {"bev_iou_visible": 1.0, "bev_iou_occluded": 1.0, "bev_iou_samples": 1}


def test_bev_iou_draws_the_estimate_from_the_estimated_pose_and_the_truth_from_the_true_one() -> None:
    """The watched car was tracked 2 m west of where it was (the truth moves along): the estimated
    BEV from (5, 0) holds the detections 2 m further ahead than the true one from (7, 0) holds the
    truth, so the visible boxes overlap by half their 4 m: X 2 of 6 m, the ego as well; G none."""
    log, truth = iou_drive()
    scenes = PerceivedScenes(log, EgoPerception(box_length=4.0, box_width=2.0))
    s = samples_of(
        frame=np.array([0], np.int32),
        exclude=np.array([0], np.int64),
        true_index=np.array([1], np.int32),
        pose=np.array([[5.0, 0.0, 0.0]]),
        true_pose=np.array([[7.0, 0.0, 0.0]]),
    )
    iou = bev_iou(s, scenes, truth, renderer())
    assert iou["bev_iou_samples"] == 1
    # visible: est {ego, X, G} 2 m ahead of true {ego, X}. OpenCV fills every cell a box's edge
    # runs along: a 4 m x 2 m box on cell lines covers 5 x 3 cells, two of them shifted by 2 cells
    # share 3 x 3. Intersection 2 x 9, union 3 x 15 + 2 x 15 - 18.
    assert iou["bev_iou_visible"] == pytest.approx(18 / 57)


def test_bev_iou_of_no_samples_is_nan() -> None:
    log, truth = iou_drive()
    s = samples_of(frame=np.array([0], np.int32), source=np.array([EGO], np.int8))
    iou = bev_iou(s, PerceivedScenes(log), truth, renderer())
    assert iou["bev_iou_samples"] == 0
    assert math.isnan(iou["bev_iou_visible"]) and math.isnan(iou["bev_iou_occluded"])
