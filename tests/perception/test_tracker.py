"""Multi-object tracker: velocity estimate, id keeping through occlusion, deletion, order
independence, kind separation, empty frames, heading filters."""

from __future__ import annotations

import numpy as np
import pytest

from lbw.perception.detection import Detections
from lbw.perception.lidar import HitKind
from lbw.perception.tracker import Tracker, TrackerConfig, Tracks

DT = 0.1
VEH, PED = int(HitKind.VEHICLE), int(HitKind.PEDESTRIAN)


def dets(
    xy: list | np.ndarray, kind: list[int], truth: list[int], yaw: list[float] | None = None
) -> Detections:
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    n = len(xy)
    yaw_arr = np.zeros(n) if yaw is None else np.asarray(yaw, np.float64)
    return Detections(
        xy, yaw_arr, np.asarray(kind, np.int64), np.full(n, 5, np.int64), np.asarray(truth, np.int64)
    )


def id_of(tracks: Tracks, frame: Detections, truth: int) -> int | None:
    """Id of the track matched this frame to the detection of object ``truth`` (test side only)."""
    for tid, d in zip(tracks.id, tracks.detection, strict=True):
        if d >= 0 and frame.truth[d] == truth:
            return int(tid)
    return None


def two_cars(k: int, rng: np.random.Generator) -> np.ndarray:
    """(2, 2) noisy positions at frame k: car 0 east at 8 m/s, car 1 north at 6 m/s, 3 m apart at t=5 s."""
    t = k * DT
    true = np.array([[-40.0 + 8.0 * t, 0.0], [3.0, -30.0 + 6.0 * t]])
    return true + rng.normal(0.0, 0.15, (2, 2))


def test_straight_car_speed_and_heading() -> None:
    rng = np.random.default_rng(0)
    tracker = Tracker()
    for k in range(20):
        xy = np.array([[5.0 + 8.0 * DT * k, 2.0]]) + rng.normal(0.0, 0.15, (1, 2))
        tracks = tracker.update(dets(xy, [VEH], [0], [rng.normal(0.0, 0.035)]))
    assert len(tracks) == 1
    assert abs(tracks.speed[0] - 8.0) < 0.5
    assert abs(tracks.velocity[0, 1]) < 0.5
    assert abs(tracks.yaw[0]) < 0.05
    assert tracks.confirmed[0] and tracks.hits[0] == 20 and tracks.age[0] == 19 and tracks.gap[0] == 0


def test_accelerating_car_keeps_its_id_beyond_gate_per_frame() -> None:
    """From rest to 35 m/s at 5 m/s^2: at the end it moves 3.5 m a frame, more than the 3 m gate, so
    gating must use the predicted positions."""
    rng = np.random.default_rng(4)
    tracker = Tracker()
    for k in range(80):
        t = k * DT
        x = 2.5 * t**2 if t <= 7.0 else 122.5 + 35.0 * (t - 7.0)
        tracks = tracker.update(dets(np.array([[x, 0.0]]) + rng.normal(0.0, 0.15, (1, 2)), [VEH], [0]))
        assert list(tracks.id) == [0] and tracks.gap[0] == 0
    assert abs(tracks.speed[0] - 35.0) < 1.0


def test_ids_survive_short_occlusion_and_never_swap() -> None:
    rng = np.random.default_rng(1)
    tracker = Tracker()
    occluded = range(47, 53)  # car 0 hidden over 6 frames while car 1 passes 1.8-5.7 m from it
    seen: dict[int, int] = {}
    for k in range(80):
        frame = dets(two_cars(k, rng), [VEH, VEH], [0, 1])
        if k in occluded:
            frame = frame.select(frame.truth == 1)
        tracks = tracker.update(frame)
        for truth in (0, 1):
            tid = id_of(tracks, frame, truth)
            if k in occluded and truth == 0:
                assert tid is None
                continue
            assert tid is not None
            assert seen.setdefault(truth, tid) == tid
        if k in occluded:
            coasting = tracks.id == seen[0]
            assert coasting.any() and tracks.gap[coasting][0] == k - occluded[0] + 1
    assert seen == {0: 0, 1: 1}
    assert len(tracks) == 2


def test_coasting_track_is_deleted_and_reappearance_gets_new_id() -> None:
    cfg = TrackerConfig(max_coast=10)
    tracker = Tracker(cfg)
    for _ in range(5):
        tracks = tracker.update(dets([[10.0, 0.0]], [VEH], [0]))
    for gap in range(1, cfg.max_coast + 1):
        tracks = tracker.update(Detections.empty())
        assert len(tracks) == 1 and tracks.gap[0] == gap and tracks.detection[0] == -1
    tracks = tracker.update(Detections.empty())
    assert len(tracks) == 0
    tracks = tracker.update(dets([[10.0, 0.0]], [VEH], [0]))
    assert list(tracks.id) == [1] and tracks.hits[0] == 1 and not tracks.confirmed[0]


def test_detection_order_does_not_matter() -> None:
    rng = np.random.default_rng(2)
    frames = []
    for k in range(30):
        xy = np.concatenate([two_cars(k, rng), [[k * 0.14, 5.0], [-3.0, -3.0 - k * 0.1]]])
        frame = dets(xy, [VEH, VEH, PED, PED], [0, 1, 0, 1])
        frames.append(frame.select(np.arange(4) != k % 5) if k > 3 else frame)  # dropouts
    plain, shuffled = Tracker(), Tracker()
    perm_rng = np.random.default_rng(3)
    for frame in frames:
        a = plain.update(frame)
        perm = perm_rng.permutation(len(frame))
        b = shuffled.update(frame.select(perm))
        np.testing.assert_array_equal(a.id, b.id)
        np.testing.assert_array_equal(a.kind, b.kind)
        np.testing.assert_allclose(a.xy, b.xy, atol=1e-12)
        np.testing.assert_allclose(a.velocity, b.velocity, atol=1e-12)
        np.testing.assert_allclose(a.yaw, b.yaw, atol=1e-12)
        np.testing.assert_array_equal(a.gap, b.gap)
        mapped = np.where(b.detection >= 0, perm[np.maximum(b.detection, 0)], -1)
        np.testing.assert_array_equal(a.detection, mapped)
    assert len(a) == 4


def test_kinds_never_associate() -> None:
    tracker = Tracker()
    for _ in range(3):
        tracker.update(dets([[0.0, 0.0]], [VEH], [0]))
    tracks = tracker.update(dets([[0.0, 0.0]], [PED], [0]))
    assert list(tracks.id) == [0, 1] and list(tracks.kind) == [VEH, PED]
    assert list(tracks.detection) == [-1, 0] and list(tracks.gap) == [1, 0]
    tracks = tracker.update(dets([[0.05, 0.0], [0.0, 0.05]], [PED, VEH], [0, 0]))
    assert list(tracks.detection) == [1, 0] and list(tracks.hits) == [4, 2]


def test_empty_frames() -> None:
    tracker = Tracker()
    tracks = tracker.update(Detections.empty())
    assert len(tracks) == 0 and tracks.xy.shape == (0, 2) and tracks.id.dtype == np.int64
    tracker.update(dets([[1.0, 1.0], [4.0, 1.0]], [VEH, PED], [0, 0]))
    tracks = tracker.update(Detections.empty())
    assert list(tracks.gap) == [1, 1] and list(tracks.detection) == [-1, -1]
    tracker.reset()
    assert len(tracker.update(Detections.empty())) == 0
    assert list(tracker.update(dets([[1.0, 1.0]], [VEH], [0])).id) == [2]  # ids are never reused


@pytest.mark.parametrize("heading", [np.pi - 0.01, -np.pi + 0.01])
def test_vehicle_heading_filter_wraps(heading: float) -> None:
    tracker = Tracker()
    for k in range(10):
        yaw = np.pi - 0.02 if k % 2 else -np.pi + 0.02  # straddles the +-pi cut
        tracks = tracker.update(dets([[0.0, 0.0]], [VEH], [0], [yaw if k else heading]))
    assert abs(abs(tracks.yaw[0]) - np.pi) < 0.03


def test_pedestrian_yaw_follows_velocity_then_holds() -> None:
    tracker = Tracker()
    for k in range(20):
        tracks = tracker.update(dets([[2.0, 1.4 * DT * k]], [PED], [0]))
    assert abs(tracks.yaw[0] - np.pi / 2) < 0.05
    for _ in range(30):  # stops: speed decays below 0.3 m/s, the yaw stays
        tracks = tracker.update(dets([[2.0, 1.4 * DT * 19]], [PED], [0]))
    assert tracks.speed[0] < 0.3 and abs(tracks.yaw[0] - np.pi / 2) < 0.3


def test_a_drive_without_tracked_vehicles_has_no_track_histories() -> None:
    from types import SimpleNamespace

    from lbw.data.tracks import track_histories

    empty = np.zeros(0, np.int32)
    log = SimpleNamespace(
        det_frame=lambda: empty,
        det_kind=np.zeros(0, np.int8),
        det_track=empty,
        det_xy=np.zeros((0, 2), np.float32),
        det_yaw=np.zeros(0, np.float32),
        det_truth=empty,
    )
    assert track_histories(log) == []
