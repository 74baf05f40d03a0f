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
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import cv2
import numpy as np

from lbw.data.sample_arrays import EGO, LBW, Samples
from lbw.geometry import wrap_angle
from lbw.perception.lidar import HitKind
from lbw.sim.lights import RED, YELLOW
from lbw.sim.town import Movement, Town, TownGrid

if TYPE_CHECKING:
    from lbw.data.drive import DriveLog, DriveTruth


class Cause(enum.IntEnum):
    """What explains a braking label: the nearest of these in the corridor ahead."""

    NONE = 0
    VEHICLE = 1
    PEDESTRIAN = 2
    LIGHT = 3
    BEND = 4  # the path ahead bends too sharply for the current speed (the map shows it)


@dataclass(frozen=True)
class CauseConfig:
    # the region ahead: reach(v) = margin + v * headway + v^2 / (2 * decel) beyond the front bumper
    decel: float = 2.5  # [m/s^2] about the IDM's braking deceleration sqrt(accel * comfort_decel)
    headway: float = 1.5  # [s] the expert's 1 s headway and 0.5 s: IDM brakes before the gap is due
    margin: float = 4.0  # [m] at rest: the expert's 2 m standstill gap, and as much again
    path_step: int = 5  # [frames] between the future positions the corridor follows
    path_horizon: int = 400  # [frames] of future followed (40 s: through a wait at a red light)
    min_chord: float = 1.0  # [m] shortest chord that sets the direction beyond the last position
    path_spacing: float = 2.0  # [m] between the corridor path's vertices
    # what is in it (the expert's own corridor widths, ExpertConfig)
    vehicle_reach: float = 2.2  # [m] a vehicle's front, centre or rear point this close to the path
    pedestrian_reach: float = 2.6  # [m] a pedestrian, or a point of an occupied crossing
    on_crossing: float = 1.0  # [m] a pedestrian this close to a crossing's road part occupies it
    behind: float = 0.5  # [m] objects this far behind the front bumper still count
    stop_line_slack: float = 0.5  # [m] a path passing this close beyond a stop line's end crosses it
    light_heading: float = math.radians(60.0)  # [rad] path vs the signal's approach heading
    bend_lat_accel: float = 2.0  # [m/s^2] a bend explains braking when its speed at this lateral
    # acceleration (ExpertConfig.max_lat_accel) is ``slow_by`` below the current speed
    # how much of it the ego perceived
    step: float = 1.0  # [m] between the corridor's sample points along its path
    lateral: float = 1.0  # [m] side lines of sample points (the lane is 3.5 m wide)
    mostly_hidden: float = 0.5  # a corridor perceived less than this is "mostly not perceived"
    # the label
    slow_by: float = 1.5  # [m/s] it brakes when its final speed is this far below the speed ...
    standing: float = 0.5  # [m/s] ... or below this


@dataclass(frozen=True)
class CauseMap:
    """What of the town can explain a stop: signals (arrays over light groups ``(G, ...)``) and
    pedestrian crossings (``(C, ...)``), with a raster of the crossings' road parts (a pedestrian
    there occupies the crossing; the expert then stops for all of it)."""

    stop_a: np.ndarray  # (G, 2) [m] one end of each signal's stop line
    stop_b: np.ndarray  # (G, 2) [m] the other end
    stop_heading: np.ndarray  # (G,) [rad] direction of travel of the approach
    stop_movement: np.ndarray  # (G,) int8 Movement the signal controls
    cross_points: np.ndarray  # (C, K, 2) [m] points every metre or less along each crossing
    cross_valid: np.ndarray  # (C, K) bool (crossings differ in length)
    grid: TownGrid  # the town's raster geometry (origin, resolution)
    crossing_cells: np.ndarray  # (H, W) int16 crossing whose road part is within ``on_crossing``
    # of the cell, -1 none

    @staticmethod
    def of(town: Town, cfg: CauseConfig) -> CauseMap:
        g = town.light_groups
        return CauseMap.build(
            np.array([x.stop_line for x in g], np.float64).reshape(-1, 2, 2),
            np.array([x.heading for x in g], np.float64),
            np.array([int(x.movement) for x in g], np.int8),
            np.array([c.points for c in town.crossings], np.float64).reshape(-1, 2, 2),
            town.grid,
            town.sidewalk_width,
            cfg,
        )

    @staticmethod
    def build(
        stop_lines: np.ndarray,
        stop_heading: np.ndarray,
        stop_movement: np.ndarray,
        crossings: np.ndarray,
        grid: TownGrid,
        sidewalk_width: float,
        cfg: CauseConfig,
    ) -> CauseMap:
        """From stop lines ``(G, 2, 2)`` [m] with their approach headings and movements ``(G,)``
        and crossings ``(C, 2, 2)`` [m] (sidewalk to sidewalk, ``sidewalk_width`` [m] wide)."""
        cross = crossings
        length = np.hypot(*(cross[:, 1] - cross[:, 0]).T)
        k = int(np.ceil(length.max(initial=0.0))) + 1  # like the expert's obstacle points
        f = np.minimum(np.arange(k)[None, :] / np.maximum(np.ceil(length), 1.0)[:, None], 1.0)  # (C, K)
        points = cross[:, :1] + f[..., None] * (cross[:, 1:] - cross[:, :1])
        valid = np.arange(k)[None, :] <= np.ceil(length)[:, None]
        # occupancy is read on the road part only: a crossing ends mid-sidewalk, where walkers pass
        u = (cross[:, 1] - cross[:, 0]) / np.maximum(length, 1e-9)[:, None]
        trim = np.minimum(sidewalk_width / 2, length / 2)[:, None]
        road = np.stack([cross[:, 0] + trim * u, cross[:, 1] - trim * u], 1)
        cells = np.full(grid.drivable.shape, -1, np.int16)
        ends = np.round((road - grid.origin) / grid.resolution - 0.5).astype(np.int32)  # cell centres
        thickness = max(int(round(2 * cfg.on_crossing / grid.resolution)), 1)
        for c, (a, b) in enumerate(ends):  # OpenCV points are (col, row) = (x, y) cells
            cv2.line(cells, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), c, thickness)
        return CauseMap(
            stop_lines[:, 0],
            stop_lines[:, 1],
            np.asarray(stop_heading, np.float64),
            np.asarray(stop_movement, np.int8),
            points,
            valid,
            grid,
            cells,
        )


@dataclass(frozen=True)
class LabelCauses:
    """Per-sample results ``(S,)``, stored as the ``Samples`` fields of the same names."""

    brakes: np.ndarray  # bool
    ahead_perceived: np.ndarray  # float16 fraction of the corridor the ego perceived
    cause: np.ndarray  # int8 Cause, perceived
    hidden_cause: np.ndarray  # bool: brakes and cause == NONE
    true_cause: np.ndarray  # int8 Cause, from the simulator's truth


@dataclass(frozen=True)
class _Corridor:
    """Paths of a batch of samples ``(n, ...)``: vertices in the world and their arc lengths."""

    path: np.ndarray  # (n, V, 2) [m] from the viewer's centre, a vertex every path_spacing
    cum: np.ndarray  # (n, V) [m] arc length at each vertex
    start: float  # [m] arc length of the front bumper
    reach: np.ndarray  # (n,) [m] corridor length beyond the front bumper


def label_brakes(speed: np.ndarray, waypoints: np.ndarray, dt: float, cfg: CauseConfig) -> np.ndarray:
    """``(S,)`` whether labels ``(S, K, 2)`` (viewer frame, ``dt`` [s] apart) brake from ``speed``
    ``(S,)`` [m/s]: the last interval's speed is ``slow_by`` lower, or below ``standing``."""
    last = np.linalg.norm(waypoints[:, -1] - waypoints[:, -2], axis=1) / dt  # (S,)
    return (speed - last >= cfg.slow_by) | (last < cfg.standing)


def future_path(
    xy: np.ndarray, broken: np.ndarray, first: int, frames: np.ndarray, cfg: CauseConfig
) -> np.ndarray:
    """Where an agent drives next: its positions ``(n, V, 2)`` every ``path_step`` frames after
    each of ``frames`` ``(n,)``, out to ``path_horizon``; ``xy`` ``(F, 2)`` are its positions at
    frames ``first .. first + F - 1``, ``broken`` ``(F,)`` marks frames whose position does not
    continue the one before (a respawn, a new drive segment, a long track gap). Positions past the
    end or a break repeat the last good one."""
    steps = cfg.path_step * np.arange(1, cfg.path_horizon // cfg.path_step + 1)
    now = frames.astype(np.int64) - first  # (n,)
    k = now[:, None] + steps[None, :]  # (n, V)
    breaks = np.concatenate([[0], np.cumsum(broken)])  # breaks[k]: broken frames before k
    kk = np.minimum(k, len(xy) - 1)
    ok = np.logical_and.accumulate((k < len(xy)) & (breaks[kk + 1] == breaks[now + 1][:, None]), axis=1)
    good = np.maximum.accumulate(np.where(ok, kk, -1), axis=1)
    return xy[np.where(good >= 0, good, now[:, None])]


def corridor(
    pose: np.ndarray, future: np.ndarray, speed: np.ndarray, half_length: float, cfg: CauseConfig
) -> _Corridor:
    """The region ahead of viewers at ``pose`` ``(n, 3)`` along where they drive next, ``future``
    ``(n, V, 2)`` (:func:`future_path`), then straight on; resampled every ``path_spacing``."""
    n = len(pose)
    pts = np.concatenate([pose[:, None, :2], future], 1).astype(np.float64)  # (n, V+1, 2)
    chords = pts[:, -1:] - pts[:, :-1]  # (n, V, 2) from each position to the last
    long: np.ndarray = np.hypot(chords[..., 0], chords[..., 1]) >= cfg.min_chord  # (n, V)
    latest = long.shape[1] - 1 - np.argmax(long[:, ::-1], axis=1)  # the latest such position
    chord = chords[np.arange(n), latest]
    heading = np.stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])], -1)
    moved = np.any(long, axis=1)  # (n,)
    direction = np.where(
        moved[:, None], chord / np.maximum(np.hypot(chord[:, 0], chord[:, 1]), 1e-9)[:, None], heading
    )
    v = np.maximum(speed.astype(np.float64), 0.0)
    reach = cfg.margin + v * cfg.headway + v * v / (2.0 * cfg.decel)  # (n,)
    end = pts[:, -1] + direction * (half_length + reach)[:, None]
    raw = np.concatenate([pts, end[:, None]], 1)  # (n, V+2, 2)
    # long enough for every sample's corridor, the objects beside its end and the bend test
    total = half_length + (reach.max() if n else 0.0) + cfg.pedestrian_reach + 2 * cfg.path_spacing
    q = cfg.path_spacing * np.arange(int(np.ceil(total / cfg.path_spacing)) + 1)  # (Q,) arc lengths
    path, _ = _at(raw, _arc_lengths(raw), q)
    return _Corridor(path, _arc_lengths(path), half_length, reach)


def _arc_lengths(path: np.ndarray) -> np.ndarray:
    """``(n, V)`` [m] cumulative arc length along polylines ``(n, V, 2)``, from 0."""
    d = np.diff(path, axis=1)
    seg = np.hypot(d[..., 0], d[..., 1])
    return np.concatenate([np.zeros((len(path), 1)), np.cumsum(seg, 1)], 1)


def _at(path: np.ndarray, cum: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points ``(n, M, 2)`` at arc lengths ``s`` ``(M,)`` along polylines ``path`` ``(n, V, 2)``
    with arc lengths ``cum`` ``(n, V)`` (beyond the end: on the last segment's line), and the
    unit tangents ``(n, M, 2)`` there."""
    n, v = cum.shape
    # segment of each point: per-row searchsorted, as one search over rows laid end to end
    inner = cum[:, 1:-1]  # (n, V-2) ends of all segments but the last
    shift = (np.arange(n) * (float(cum[:, -1].max(initial=0.0)) + float(s.max(initial=0.0)) + 1.0))[:, None]
    j = np.searchsorted((inner + shift).ravel(), (s[None, :] + shift).ravel(), side="right")
    j = j.reshape(n, len(s)) - np.arange(n)[:, None] * (v - 2)  # (n, M)
    rows = np.arange(n)[:, None]
    a, b = path[rows, j], path[rows, j + 1]
    e = b - a
    u = e / np.maximum(np.hypot(e[..., 0], e[..., 1]), 1e-9)[..., None]
    return a + u * (s[None, :] - cum[rows, j])[..., None], u


def corridor_points(c: _Corridor, cfg: CauseConfig) -> tuple[np.ndarray, np.ndarray]:
    """Sample points ``(n, M, 3, 2)`` of the corridor (``step`` apart along the path, on its
    centre line and ``lateral`` to each side) and their validity ``(n, M)`` (within reach)."""
    m = int(np.ceil(c.reach.max() / cfg.step)) + 1 if len(c.reach) else 1
    s = c.start + cfg.step * np.arange(m)  # (M,)
    valid = s[None, :] <= (c.start + c.reach)[:, None] + 1e-9  # (n, M)
    centre, u = _at(c.path, c.cum, s)
    normal = np.stack([-u[..., 1], u[..., 0]], -1)
    offsets = np.array([-cfg.lateral, 0.0, cfg.lateral])
    return centre[:, :, None] + offsets[None, None, :, None] * normal[:, :, None], valid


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


def _along(c: _Corridor, rows: np.ndarray, q: np.ndarray, beyond: float) -> tuple[np.ndarray, np.ndarray]:
    """Arc length ``(p,)`` [m] of points ``q`` ``(p, 2)`` projected on the paths of samples
    ``rows`` ``(p,)`` and their distance ``(p,)`` [m] to it (nearest segment among those that
    start within the corridor's end plus ``beyond`` [m]: a sample's result never depends on the
    path further on, which is as long as its batch's longest corridor needs)."""
    path = c.path[rows]  # (p, V, 2)
    ax, ay = path[:, :-1, 0], path[:, :-1, 1]  # (p, V-1) segment starts
    dx, dy = path[:, 1:, 0] - ax, path[:, 1:, 1] - ay
    wx, wy = q[:, :1] - ax, q[:, 1:] - ay
    l2 = dx * dx + dy * dy
    t = np.clip((wx * dx + wy * dy) / np.maximum(l2, 1e-12), 0.0, 1.0)
    ex, ey = wx - t * dx, wy - t * dy
    d2 = ex * ex + ey * ey  # (p, V-1) squared distance to each segment
    far = c.cum[rows, :-1] > (c.start + c.reach[rows] + beyond)[:, None]
    j = np.argmin(np.where(far, np.inf, d2), 1)
    p = np.arange(len(rows))
    return c.cum[rows, j] + t[p, j] * np.sqrt(l2[p, j]), np.sqrt(d2[p, j])


def _nearest_points(
    c: _Corridor, rows: np.ndarray, q: np.ndarray, reach: float, cfg: CauseConfig
) -> np.ndarray:
    """``(n,)`` [m] arc length of the first corridor point within ``reach`` of one of the points
    ``q`` ``(p, 2)`` of samples ``rows`` ``(p,)`` (the expert's gap: where its path first comes
    that close), for points ahead of the front bumper; inf if none."""
    out = np.full(len(c.path), np.inf)
    if len(rows):
        s, dist = _along(c, rows, q, reach)
        entry = s - np.sqrt(np.maximum(reach * reach - dist * dist, 0.0))
        inside = (dist <= reach) & (s >= c.start - cfg.behind) & (entry <= (c.start + c.reach)[rows])
        np.minimum.at(out, rows[inside], np.maximum(entry[inside], c.start))
    return out


def _near(c: _Corridor, xy: np.ndarray, valid: np.ndarray, extra: float) -> tuple[np.ndarray, np.ndarray]:
    """``(rows, objects)`` of the valid objects ``xy`` ``(n, O, 2)`` within straight-line reach of
    the corridor (its length plus ``extra`` [m] from the viewer's centre)."""
    limit = c.start + c.reach + extra  # (n,)
    dx, dy = xy[..., 0] - c.path[:, :1, 0], xy[..., 1] - c.path[:, :1, 1]
    rows, objects = np.nonzero(valid & (dx * dx + dy * dy <= (limit * limit)[:, None]))
    return rows, objects


def _nearest_vehicle(
    c: _Corridor, pose: np.ndarray, valid: np.ndarray, half_length: float, cfg: CauseConfig
) -> np.ndarray:
    """``(n,)`` [m] to the nearest vehicle (``pose`` ``(n, O, 3)``, ``valid`` ``(n, O)``) whose
    front, centre or rear point is in the corridor."""
    rows, obj = _near(c, pose[..., :2], valid, cfg.vehicle_reach + half_length)
    q = _vehicle_points(pose[rows, obj], half_length).reshape(-1, 2)  # (3p, 2)
    return _nearest_points(c, np.repeat(rows, 3), q, cfg.vehicle_reach, cfg)


def _nearest_line(
    c: _Corridor,
    a: np.ndarray,
    b: np.ndarray,
    candidate: np.ndarray,
    heading: np.ndarray | None,
    cfg: CauseConfig,
) -> np.ndarray:
    """``(n,)`` [m] arc length where the path first crosses one of the segments ``a``-``b``
    ``(L, 2)`` that are ``candidate`` ``(n, L)`` for the sample, travelling within
    ``light_heading`` of ``heading`` ``(L,)`` [rad] (any direction when None); inf if none."""
    out = np.full(len(c.path), np.inf)
    if not len(a):
        return out
    mid, half = (a + b) / 2, np.hypot(*(b - a).T) / 2
    limit = (c.start + c.reach)[:, None] + half[None, :] + cfg.stop_line_slack
    dx, dy = mid[None, :, 0] - c.path[:, :1, 0], mid[None, :, 1] - c.path[:, :1, 1]
    rows, g = np.nonzero(candidate & (dx * dx + dy * dy <= limit * limit))
    if not len(rows):
        return out
    p0 = c.path[rows, :-1]  # (p, V-1, 2) segments of each candidate's path
    d = c.path[rows, 1:] - p0
    e = (b - a)[g][:, None]  # (p, 1, 2)
    w = a[g][:, None] - p0
    denom = d[..., 0] * e[..., 1] - d[..., 1] * e[..., 0]
    ok = np.abs(denom) > 1e-9
    denom = np.where(ok, denom, 1.0)
    t = (w[..., 0] * e[..., 1] - w[..., 1] * e[..., 0]) / denom  # along the path segment
    u = (w[..., 0] * d[..., 1] - w[..., 1] * d[..., 0]) / denom  # along the line
    slack = cfg.stop_line_slack / np.maximum(2 * half[g], 1e-9)[:, None]
    cross = ok & (t >= 0) & (t <= 1) & (u >= -slack) & (u <= 1 + slack)
    if heading is not None:
        course = np.arctan2(d[..., 1], d[..., 0])
        cross &= np.abs(wrap_angle(course - heading[g][:, None])) <= cfg.light_heading
    s = np.where(cross, c.cum[rows, :-1] + t * np.hypot(d[..., 0], d[..., 1]), np.inf).min(1)
    inside = (s >= c.start - cfg.behind) & (s <= (c.start + c.reach)[rows])
    np.minimum.at(out, rows[inside], s[inside])
    return out


def _nearest_red(
    c: _Corridor, town: CauseMap, states: np.ndarray, command: np.ndarray, cfg: CauseConfig
) -> np.ndarray:
    """``(n,)`` [m] where the path first crosses the stop line of a red or yellow signal (states
    ``(n, G)``) of the sample's movement ``command`` ``(n,)`` (any under follow-lane)."""
    stop = (states == RED) | (states == YELLOW)
    ours = (command[:, None] == Movement.FOLLOW) | (command[:, None] == town.stop_movement[None, :])
    return _nearest_line(c, town.stop_a, town.stop_b, stop & ours, town.stop_heading, cfg)


def _occupied_crossings(town: CauseMap, xy: np.ndarray, valid: np.ndarray | None) -> np.ndarray:
    """``(n, C)`` crossings occupied by pedestrians ``xy`` ``(n, P, 2)`` (``valid`` ``(n, P)``,
    None: all): within ``on_crossing`` of the crossing's road part (``CauseMap.crossing_cells``)."""
    out = np.zeros((len(xy), len(town.cross_points)), bool)
    rows, cols = town.grid.cells(xy)
    crossing = town.crossing_cells[rows, cols]
    if valid is not None:
        crossing = np.where(valid, crossing, -1)
    r, p = np.nonzero(crossing >= 0)
    out[r, crossing[r, p]] = True
    return out


def _nearest_pedestrian(
    c: _Corridor, town: CauseMap, xy: np.ndarray, valid: np.ndarray, occupied: np.ndarray, cfg: CauseConfig
) -> np.ndarray:
    """``(n,)`` [m] to the nearest pedestrian ``xy`` ``(n, P, 2)`` (``valid`` ``(n, P)``) in the
    corridor, or to the nearest point of a crossing that is ``occupied`` ``(n, C)`` (the expert
    stops for every metre of an occupied crossing)."""
    rows, ped = _near(c, xy, valid, cfg.pedestrian_reach)
    close = _nearest_points(c, rows, xy[rows, ped], cfg.pedestrian_reach, cfg)
    r, k = np.nonzero(occupied)
    points = town.cross_points[k]  # (p, K, 2)
    dx, dy = points[..., 0] - c.path[r, :1, 0], points[..., 1] - c.path[r, :1, 1]
    limit = (c.start + c.reach)[r][:, None] + cfg.pedestrian_reach
    p, q = np.nonzero(town.cross_valid[k] & (dx * dx + dy * dy <= limit * limit))
    return np.minimum(close, _nearest_points(c, r[p], points[p, q], cfg.pedestrian_reach, cfg))


def _by_frame(frames: int, fn: Callable[[np.ndarray], np.ndarray], batch: int = 1000) -> np.ndarray:
    """``fn`` of every frame ``(T, ...)``, ``batch`` frames at a time (bounds memory)."""
    return np.concatenate([fn(np.arange(lo, min(lo + batch, frames))) for lo in range(0, frames, batch)])


def _nearest_bend(c: _Corridor, speed: np.ndarray, cfg: CauseConfig) -> np.ndarray:
    """``(n,)`` [m] arc length of the first vertex of the path, from the viewer's centre to the
    corridor's end, whose curvature caps the speed ``slow_by`` below ``speed`` ``(n,)``. The
    curvature is the turn between the chords to the vertices two steps before and after (4 m
    chords: a tracked path's jitter does not make bends)."""
    p = c.path
    before, after = p[:, 2:-2] - p[:, :-4], p[:, 4:] - p[:, 2:-2]  # (n, Q-4, 2)
    turn = np.abs(
        wrap_angle(np.arctan2(after[..., 1], after[..., 0]) - np.arctan2(before[..., 1], before[..., 0]))
    )
    arc = (np.hypot(before[..., 0], before[..., 1]) + np.hypot(after[..., 0], after[..., 1])) / 2
    cap = np.sqrt(cfg.bend_lat_accel * arc / np.maximum(turn, 1e-9))  # [m/s] at curvature turn / arc
    s = c.cum[:, 2:-2]
    bends = (cap <= (speed.astype(np.float64) - cfg.slow_by)[:, None]) & (s <= (c.start + c.reach)[:, None])
    return np.where(bends, s, np.inf).min(1, initial=np.inf)


def _vehicle_points(pose: np.ndarray, half_length: float) -> np.ndarray:
    """Front, centre and rear points ``(..., 3, 2)`` of vehicles at ``pose`` ``(..., 3)``."""
    u = np.stack([np.cos(pose[..., 2]), np.sin(pose[..., 2])], -1)[..., None, :]
    return pose[..., None, :2] + np.array([1.0, 0.0, -1.0])[:, None] * half_length * u


def _cause_of(distances: list[np.ndarray]) -> np.ndarray:
    """``(n,)`` int8 Cause of the nearest of per-kind distances (VEHICLE, PEDESTRIAN, LIGHT,
    BEND)."""
    stacked = np.stack(distances, 1)  # (n, 4)
    kind = np.argmin(stacked, 1) + 1
    return np.where(np.isfinite(stacked.min(1)), kind, Cause.NONE).astype(np.int8)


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
        log.frames, lambda u: _occupied_crossings(town, *_detected_pedestrians(det_xy, det_kind, table, u))
    )
    true_crossings = _by_frame(log.frames, lambda u: _occupied_crossings(town, truth.ped_xy[u], None))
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
        cause[i] = _cause_of(
            [
                _nearest_vehicle(c, vehicles, vvalid, half_length, cfg),
                _nearest_pedestrian(c, town, det_xy[r].astype(np.float64), ped, occupied, cfg),
                _nearest_red(c, town, log.lights[f], samples.command[i], cfg),
                _nearest_bend(c, samples.speed[i], cfg),
            ]
        )
        # the simulator's truth, along the true path from the true pose
        tc = corridor(samples.true_pose[i], true_future[i], samples.true_speed[i], half_length, cfg)
        others = np.arange(truth.pose.shape[1])[None, :] != samples.true_index[i][:, None]  # (n, N)
        pxy = truth.ped_xy[f].astype(np.float64)
        all_peds = np.ones(pxy.shape[:2], bool)
        occupied = true_crossings[f]
        true_cause[i] = _cause_of(
            [
                _nearest_vehicle(tc, truth.pose[f].astype(np.float64), others, half_length, cfg),
                _nearest_pedestrian(tc, town, pxy, all_peds, occupied, cfg),
                _nearest_red(tc, town, truth.lights[f], samples.true_command[i], cfg),
                _nearest_bend(tc, samples.true_speed[i], cfg),
            ]
        )
    return LabelCauses(brakes, perceived, cause, brakes & (cause == Cause.NONE), true_cause)


@dataclass(frozen=True)
class CauseRows:
    """Boolean masks over a dataset's sample rows ``(S,)``, restricted to one source."""

    rows: np.ndarray  # the samples of the source
    braking: np.ndarray  # ... whose label brakes
    hidden_cause: np.ndarray  # ... whose label brakes with no perceived cause
    perceived_cause: np.ndarray  # ... whose label brakes for a perceived cause
    true_cause_hidden: np.ndarray  # hidden cause, and the truth has a cause in the corridor
    no_true_cause: np.ndarray  # hidden cause, and the truth has none either


class HasSamples(Protocol):
    """A stored dataset (:class:`lbw.data.store.StoredDataset`), as far as the metrics need it."""

    @property
    def samples(self) -> Samples: ...


def hidden_cause_rows(dataset: HasSamples | Samples, source: int | None = 1) -> CauseRows:
    """Row masks of a stored dataset (or its ``Samples``) for metrics on subsets, e.g. a
    trainer's loss on the LbW samples whose label brakes for a cause the ego did not see:
    ``m = hidden_cause_rows(data); loss[m.hidden_cause[rows]]``. ``source``: ``LBW`` (1, the
    default), ``EGO`` (0) or ``None`` for every sample."""
    s = dataset if isinstance(dataset, Samples) else dataset.samples
    rows = np.ones(len(s), np.bool_) if source is None else s.source == source
    hidden = rows & s.hidden_cause
    return CauseRows(
        rows,
        rows & s.brakes,
        hidden,
        rows & s.brakes & ~s.hidden_cause,
        hidden & (s.true_cause != Cause.NONE),
        hidden & (s.true_cause == Cause.NONE),
    )


def cause_metrics(samples: Samples, cfg: CauseConfig) -> dict[str, object]:
    """The collection's figures (``meta.json`` ``causes``): shares of LbW samples whose label
    brakes (and of those, stands: at rest and staying so) and whose cause is hidden, the mean
    perceived fraction of the region ahead, the truth's split of the hidden ones (over samples
    whose true vehicle was not respawned within the horizon), and the ego's own samples'
    figures as a reference."""
    def share(mask: np.ndarray, of: np.ndarray) -> float | None:
        return round(float(mask[of].mean()), 4) if of.any() else None

    def mean(values: np.ndarray, of: np.ndarray) -> float | None:
        return round(float(values[of].mean()), 4) if of.any() else None

    lbw, ego = samples.source == LBW, samples.source == EGO
    m, e = hidden_cause_rows(samples, LBW), hidden_cause_rows(samples, EGO)
    ahead = samples.ahead_perceived.astype(np.float64)
    standing = samples.brakes & (samples.speed < cfg.standing)  # stands and stays standing
    known = lbw & samples.truth_valid & m.hidden_cause
    kinds = {k.name.lower(): share(samples.true_cause == k, known) for k in Cause if k != Cause.NONE}
    return {
        "lbw_brakes": share(m.braking, lbw),
        "lbw_standing": share(standing, lbw),
        "lbw_hidden_cause": share(m.hidden_cause, lbw),
        "lbw_hidden_of_braking": share(m.hidden_cause, m.braking),
        "lbw_hidden_standing": share(standing, m.hidden_cause),
        "lbw_ahead_perceived": mean(ahead, lbw),
        "lbw_ahead_perceived_braking": mean(ahead, m.braking),
        "lbw_hidden_mostly_unperceived": share(ahead < cfg.mostly_hidden, m.hidden_cause),
        "lbw_hidden_true_cause": share(samples.true_cause != Cause.NONE, known),
        "lbw_hidden_true_cause_kind": kinds,
        "lbw_braking_no_true_cause": share(samples.true_cause == Cause.NONE, m.braking & samples.truth_valid),
        "ego_brakes": share(e.braking, ego),
        "ego_hidden_of_braking": share(e.hidden_cause, e.braking),
        "ego_ahead_perceived": mean(ahead, ego),
    }
