"""Samples whose label brakes for a cause the ego did not perceive (issue 15, section 5).

A watched car's label is its tracked future. When that future slows down or stands, something
ahead of the car usually explains it: a lead vehicle, a pedestrian, a red light. The model sees
the BEV of what the *ego* perceived; when the explanation lies outside it (typically the lead car
hidden behind the watched car itself, seen from the ego) the label teaches "brake for nothing".
Visibility fusion and refurbishment exist for these samples. Per sample (ego and LbW alike):

- **region ahead**: a corridor along where the viewer drives next (its positions every
  ``path_step`` frames over the next ``path_horizon`` frames, as tracked for the perceived version
  and as simulated for the true one, so a car standing at a junction is followed through its
  coming turn; beyond the last position straight on along its last chord of at least
  ``min_chord``, or along its heading), from its front bumper to ``reach(v) = margin + v *
  headway + v^2 / (2 * decel)`` further along the path, ``v`` the sample's speed: 4 m at rest,
  30 m at Town01's 8.3 m/s limit. The constants were set once on the expert's own reasons (2
  simulated minutes of Town01 dense): the vehicle that binds the expert's speed enters this region
  in 98 % (ego) and 99.6 % (watched cars) of its braking samples.
- **perceived fraction** (``ahead_perceived``): the share of points every ``step`` along the
  corridor, on its centre line and ``lateral`` to either side, inside the ego's visibility polygon
  at the sample's frame (the LiDAR's ray end points; the polygon is star-shaped around the
  sensor, so the two rays bracketing a point's bearing and one cross product decide it exactly).
- **brakes**: the label's final speed (over its last 0.5 s) is ``slow_by`` below the sample's
  speed, or below ``standing`` (the car stops, or stays stopped).
- **cause** (:class:`Cause`, the first one met along the corridor), the expert's own obstacles:
  a vehicle whose front, centre or rear point comes within ``vehicle_reach`` of the corridor's
  centre line, a pedestrian within ``pedestrian_reach``, every metre of a crossing a pedestrian
  occupies (one on its road part, within ``on_crossing`` of it) within ``pedestrian_reach``, and
  the stop line of a red or yellow signal that the centre line crosses along the signal's approach
  (within ``light_heading``) for the movement of the sample's command (any movement of the
  approach under follow-lane); each between ``behind`` behind the front bumper and the corridor's
  end. *Perceived* (``cause``): the ego's detections at the frame, the viewer's own left out, the
  ego itself for LbW samples (the ego knows where it is), and the signal states the ego saw.
  *True* (``true_cause``): every simulated vehicle and pedestrian at the frame and the true
  signal states, along the true path from the true pose.
- **hidden cause**: the label brakes and no perceived cause is in the corridor. The truth splits
  these into a real cause the ego missed (``true_cause != NONE``) and labels that brake with
  nothing in the region (curves, "don't block the box", a pedestrian further up).

The definitions are lenient about what explains a label (any perceived object in the region
counts, moving or not), so the hidden share is a lower bound of what the model must learn without
seeing why.

The causes and their constants live in :mod:`lbw.data.causes`, the corridor's geometry in
:mod:`lbw.data.corridor`, the search along it in :mod:`lbw.data.causes_ahead` and the figures over
a dataset in :mod:`lbw.data.cause_metrics`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from lbw.data.causes import Cause, CauseConfig, CauseMap
from lbw.data.causes_ahead import (
    cause_of,
    nearest_bend,
    nearest_pedestrian,
    nearest_red,
    nearest_vehicle,
    occupied_crossings,
)
from lbw.data.corridor import corridor, corridor_points
from lbw.data.sample_arrays import LBW, Samples
from lbw.perception.lidar import HitKind

if TYPE_CHECKING:
    from lbw.data.drive import DriveLog, DriveTruth


@dataclass(frozen=True)
class LabelCauses:
    """Per-sample results ``(S,)``, stored as the ``Samples`` fields of the same names."""

    brakes: np.ndarray  # bool
    ahead_perceived: np.ndarray  # float16 fraction of the corridor the ego perceived
    cause: np.ndarray  # int8 Cause, perceived
    hidden_cause: np.ndarray  # bool: brakes and cause == NONE
    true_cause: np.ndarray  # int8 Cause, from the simulator's truth


def label_brakes(speed: np.ndarray, waypoints: np.ndarray, dt: float, cfg: CauseConfig) -> np.ndarray:
    """``(S,)`` whether labels ``(S, K, 2)`` (viewer frame, ``dt`` [s] apart) brake from ``speed``
    ``(S,)`` [m/s]: the last interval's speed is ``slow_by`` lower, or below ``standing``."""
    last = np.linalg.norm(waypoints[:, -1] - waypoints[:, -2], axis=1) / dt  # (S,)
    return (speed - last >= cfg.slow_by) | (last < cfg.standing)


def in_visibility(points: np.ndarray, frames: np.ndarray, log: DriveLog) -> np.ndarray:
    """``(n, Q)`` whether points ``(n, Q, 2)`` lie inside the ego's visibility polygon at
    ``frames`` ``(n,)`` (:meth:`DriveLog.visibility_polygons`): the polygon of ray end points is
    star-shaped around the sensor, so a point is inside when it is left of the edge between the
    two rays that bracket its bearing."""
    pose = log.ego_pose[frames]  # (n, 3)
    ranges = log.lidar_ranges[frames]  # (n, R)
    rays = ranges.shape[1]
    fan = np.arange(rays + 1) * (2.0 * np.pi / rays)
    cos_k, sin_k = np.cos(fan), np.sin(fan)  # ray directions relative to the sensor's yaw
    d = points - pose[:, None, :2]  # (n, Q, 2)
    cy, sy = np.cos(pose[:, 2])[:, None], np.sin(pose[:, 2])[:, None]
    x, y = cy * d[..., 0] + sy * d[..., 1], -sy * d[..., 0] + cy * d[..., 1]  # sensor frame
    bearing = np.mod(np.arctan2(y, x), 2.0 * np.pi)
    k = np.minimum((bearing * (rays / (2.0 * np.pi))).astype(np.int64), rays - 1)  # (n, Q)
    ra = np.take_along_axis(ranges, k, 1).astype(np.float64)
    rb = np.take_along_axis(ranges, (k + 1) % rays, 1).astype(np.float64)
    ax, ay = ra * cos_k[k], ra * sin_k[k]  # the bracketing edge's ends
    bx, by = rb * cos_k[k + 1], rb * sin_k[k + 1]
    return (bx - ax) * (y - ay) - (by - ay) * (x - ax) >= 0.0


def _by_frame(frames: int, fn: Callable[[np.ndarray], np.ndarray], batch: int = 1000) -> np.ndarray:
    """``fn`` of every frame ``(T, ...)``, ``batch`` frames at a time (bounds memory)."""
    return np.concatenate([fn(np.arange(lo, min(lo + batch, frames))) for lo in range(0, frames, batch)])


def _detected_pedestrians(
    det_xy: np.ndarray, det_kind: np.ndarray, table: np.ndarray, frames: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Positions ``(n, Dmax, 2)`` of the detections at ``frames`` ``(n,)`` and which of them are
    pedestrians ``(n, Dmax)`` (``table``: :func:`_detection_table`; ``det_*``: :func:`_detection_rows`)."""
    rows = table[frames]
    r = np.maximum(rows, 0)
    return det_xy[r], (rows >= 0) & (det_kind[r] == HitKind.PEDESTRIAN)


def _detection_rows(log: DriveLog) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The drive's detections ``(xy, yaw, kind)``, with one row of no kind when it has none: the
    padded rows of :func:`_detection_table` (-1) index row 0 and are masked out."""
    if len(log.det_xy):
        return log.det_xy, log.det_yaw, log.det_kind
    return (
        np.zeros((1, 2), log.det_xy.dtype),
        np.zeros(1, log.det_yaw.dtype),
        np.full(1, -1, log.det_kind.dtype),
    )


def _detection_table(log: DriveLog) -> np.ndarray:
    """``(T, Dmax)`` detection rows of each frame, padded with -1."""
    counts = np.diff(log.det_offset)
    width = int(counts.max()) if len(counts) and counts.max() > 0 else 1
    table = np.full((log.frames, width), -1, np.int64)
    frame = log.det_frame()
    table[frame, np.arange(len(frame)) - log.det_offset[frame]] = np.arange(len(frame))
    return table


def label_causes(
    samples: Samples,
    future: np.ndarray,
    true_future: np.ndarray,
    log: DriveLog,
    truth: DriveTruth,
    town: CauseMap,
    *,
    dt: float,
    half_length: float,
    cfg: CauseConfig,
    batch: int = 2048,
) -> LabelCauses:
    """Braking, the perceived fraction of the region ahead and its perceived and true causes of
    every sample (ego and LbW alike; the viewer's own detection and body never count). ``future``
    ``(S, V, 2)``: where each viewer drives next as the ego tracked it (:func:`future_path`),
    ``true_future`` as it did; ``dt`` [s] between waypoints, ``half_length`` [m] from a vehicle's
    centre to its front bumper; ``batch`` samples are computed at a time (it bounds memory and
    does not change results)."""
    n = len(samples)
    brakes = label_brakes(samples.speed, samples.waypoints, dt, cfg)
    perceived = np.zeros(n, np.float16)
    cause, true_cause = np.zeros(n, np.int8), np.zeros(n, np.int8)
    table = _detection_table(log)
    det_xy, det_yaw, det_kind = _detection_rows(log)
    is_vehicle = det_kind == HitKind.VEHICLE
    # crossings occupied at every frame of the drive (T, C): by detected and by true pedestrians
    seen_crossings = _by_frame(
        log.frames, lambda u: occupied_crossings(town, *_detected_pedestrians(det_xy, det_kind, table, u))
    )
    true_crossings = _by_frame(log.frames, lambda u: occupied_crossings(town, truth.ped_xy[u], None))
    order = np.argsort(np.maximum(samples.speed, samples.true_speed), kind="stable")
    for lo in range(0, n, batch):
        i = order[lo : lo + batch]  # batches of similar speeds: short corridors together
        f = samples.frame[i].astype(np.int64)
        # what the ego perceived, along the tracked path from the estimated pose
        c = corridor(samples.pose[i], future[i], samples.speed[i], half_length, cfg)
        points, valid = corridor_points(c, cfg)
        inside = in_visibility(points.reshape(len(i), -1, 2), f, log).reshape(valid.shape + (3,))
        perceived[i] = (inside & valid[..., None]).sum((1, 2)) / (3.0 * valid.sum(1))
        rows = table[f]  # (n, Dmax) the frame's detections
        r = np.maximum(rows, 0)
        seen = (rows >= 0) & (rows != samples.exclude[i][:, None])  # the viewer's own left out
        det_pose = np.concatenate([det_xy[r], det_yaw[r][..., None]], -1)
        # a watched car's scene holds the ego (it knows where it is); an ego sample's viewer is it
        vehicles = np.concatenate([det_pose, log.ego_pose[f][:, None]], 1)
        vvalid = np.concatenate([seen & is_vehicle[r], (samples.source[i] == LBW)[:, None]], 1)
        ped = seen & ~is_vehicle[r]
        occupied = seen_crossings[f]
        cause[i] = cause_of(
            [
                nearest_vehicle(c, vehicles, vvalid, half_length, cfg),
                nearest_pedestrian(c, town, det_xy[r].astype(np.float64), ped, occupied, cfg),
                nearest_red(c, town, log.lights[f], samples.command[i], cfg),
                nearest_bend(c, samples.speed[i], cfg),
            ]
        )
        # the simulator's truth, along the true path from the true pose
        tc = corridor(samples.true_pose[i], true_future[i], samples.true_speed[i], half_length, cfg)
        others = np.arange(truth.pose.shape[1])[None, :] != samples.true_index[i][:, None]  # (n, N)
        pxy = truth.ped_xy[f].astype(np.float64)
        all_peds = np.ones(pxy.shape[:2], bool)
        occupied = true_crossings[f]
        true_cause[i] = cause_of(
            [
                nearest_vehicle(tc, truth.pose[f].astype(np.float64), others, half_length, cfg),
                nearest_pedestrian(tc, town, pxy, all_peds, occupied, cfg),
                nearest_red(tc, town, truth.lights[f], samples.true_command[i], cfg),
                nearest_bend(tc, samples.true_speed[i], cfg),
            ]
        )
    return LabelCauses(brakes, perceived, cause, brakes & (cause == Cause.NONE), true_cause)
