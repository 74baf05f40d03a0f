"""Ego samples (lbw.data.samples) rule by rule, on drives built here: the ego's labels are its
future positions in its own frame, marked with their causes. Expected labels are worked out by
hand from the motion (a car going north at 5 m/s is 1 m further north every 0.2 s, which is
straight ahead in its own frame)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sample_builders import NORTH, VEHICLE, drive_log, drive_truth, samples_of, stub_town

from lbw.data.causes import CauseConfig, CauseMap
from lbw.data.drive import DriveLog, DriveTruth
from lbw.data.samples import EGO, SampleConfig, ego_samples, mark_causes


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
