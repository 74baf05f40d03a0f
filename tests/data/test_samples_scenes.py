"""Training samples (lbw.data.samples): the config, the ``Samples`` container, and the scenes of
what the ego perceived, on drives built here (tests/data/sample_builders.py)."""

from __future__ import annotations

import numpy as np
from sample_builders import NORTH, PEDESTRIAN, VEHICLE, drive_log, samples_of

from lbw.data.drive import DriveLog
from lbw.data.samples import EGO, LBW, PerceivedScenes, SampleConfig, Samples, _unmarked
from lbw.perception.ego import EgoPerception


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
