"""Watched (LbW) samples (lbw.data.samples) rule by rule, of one track and of a drive: labels
from the track's smoothed future, the truth behind it, the breaks and drops, the commands through a
junction. Tracks are written down frame by frame (tests/data/sample_builders.py) and the expected
labels worked out by hand from the motion."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest
from sample_builders import NORTH, PEDESTRIAN, VEHICLE, drive_log, drive_truth, junction_map, stub_town, track

from lbw.data.causes import CauseConfig
from lbw.data.drive import DriveLog, DriveTruth
from lbw.data.samples import EGO, LBW, SampleConfig, _track_samples, extract_samples, lbw_samples
from lbw.data.tracks import TrackHistory
from lbw.sim.town import Movement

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
