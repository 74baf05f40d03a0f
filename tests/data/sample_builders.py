"""Drives built by hand for the tests of lbw.data.samples (tests/data/test_samples_*.py): tracks
and poses written down frame by frame, a stub town (a grid, no lanes, no lights), no simulator."""

from __future__ import annotations

import math
from collections.abc import Sequence
from types import SimpleNamespace

import numpy as np

from lbw.data.commands import JunctionMap
from lbw.data.drive import DriveLog, DriveTruth
from lbw.data.hidden import LabelCauses
from lbw.data.samples import LBW, Samples, _unmarked
from lbw.data.tracks import TrackHistory
from lbw.perception.lidar import HitKind
from lbw.sim.town import TownGrid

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
