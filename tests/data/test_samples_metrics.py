"""The estimates of watched samples against the truth (lbw.data.samples): the estimation metrics
and the BEV IoU, on hand-built samples and drives."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sample_builders import VEHICLE, drive_log, drive_truth, samples_of

from lbw.bev.render import BevConfig, BevRenderer
from lbw.data.drive import DriveLog, DriveTruth
from lbw.data.samples import EGO, LBW, PerceivedScenes, bev_iou, estimation_metrics
from lbw.perception.ego import EgoPerception

# -- estimates against the truth -------------------------------------------------------------------
ESTIMATION_METRICS = {
    "command_accuracy",
    "speed_mae",
    "waypoint_ade",
    "waypoint_fde",
    "pose_error",
    "heading_error_deg",
}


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
    assert set(m) == ESTIMATION_METRICS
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
    assert set(m) == ESTIMATION_METRICS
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
