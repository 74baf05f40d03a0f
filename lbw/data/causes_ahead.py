"""Where along a corridor (:mod:`lbw.data.corridor`) each kind of cause first comes: vehicles,
pedestrians and the crossings they occupy, the stop lines of red signals, bends too sharp for the
speed; and which of them is nearest (:func:`cause_of`). Distances are arc lengths [m] along the
corridor's path, inf where none is in it."""

from __future__ import annotations

import numpy as np

from lbw.data.causes import Cause, CauseConfig, CauseMap
from lbw.data.corridor import Corridor
from lbw.geometry import wrap_angle
from lbw.sim.lights import RED, YELLOW
from lbw.sim.town import Movement


def _along(c: Corridor, rows: np.ndarray, q: np.ndarray, beyond: float) -> tuple[np.ndarray, np.ndarray]:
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
    c: Corridor, rows: np.ndarray, q: np.ndarray, reach: float, cfg: CauseConfig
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


def _near(c: Corridor, xy: np.ndarray, valid: np.ndarray, extra: float) -> tuple[np.ndarray, np.ndarray]:
    """``(rows, objects)`` of the valid objects ``xy`` ``(n, O, 2)`` within straight-line reach of
    the corridor (its length plus ``extra`` [m] from the viewer's centre)."""
    limit = c.start + c.reach + extra  # (n,)
    dx, dy = xy[..., 0] - c.path[:, :1, 0], xy[..., 1] - c.path[:, :1, 1]
    rows, objects = np.nonzero(valid & (dx * dx + dy * dy <= (limit * limit)[:, None]))
    return rows, objects


def nearest_vehicle(
    c: Corridor, pose: np.ndarray, valid: np.ndarray, half_length: float, cfg: CauseConfig
) -> np.ndarray:
    """``(n,)`` [m] to the nearest vehicle (``pose`` ``(n, O, 3)``, ``valid`` ``(n, O)``) whose
    front, centre or rear point is in the corridor."""
    rows, obj = _near(c, pose[..., :2], valid, cfg.vehicle_reach + half_length)
    q = _vehicle_points(pose[rows, obj], half_length).reshape(-1, 2)  # (3p, 2)
    return _nearest_points(c, np.repeat(rows, 3), q, cfg.vehicle_reach, cfg)


def _nearest_line(
    c: Corridor,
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


def nearest_red(
    c: Corridor, town: CauseMap, states: np.ndarray, command: np.ndarray, cfg: CauseConfig
) -> np.ndarray:
    """``(n,)`` [m] where the path first crosses the stop line of a red or yellow signal (states
    ``(n, G)``) of the sample's movement ``command`` ``(n,)`` (any under follow-lane)."""
    stop = (states == RED) | (states == YELLOW)
    ours = (command[:, None] == Movement.FOLLOW) | (command[:, None] == town.stop_movement[None, :])
    return _nearest_line(c, town.stop_a, town.stop_b, stop & ours, town.stop_heading, cfg)


def occupied_crossings(town: CauseMap, xy: np.ndarray, valid: np.ndarray | None) -> np.ndarray:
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


def nearest_pedestrian(
    c: Corridor, town: CauseMap, xy: np.ndarray, valid: np.ndarray, occupied: np.ndarray, cfg: CauseConfig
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


def nearest_bend(c: Corridor, speed: np.ndarray, cfg: CauseConfig) -> np.ndarray:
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


def cause_of(distances: list[np.ndarray]) -> np.ndarray:
    """``(n,)`` int8 Cause of the nearest of per-kind distances (VEHICLE, PEDESTRIAN, LIGHT,
    BEND)."""
    stacked = np.stack(distances, 1)  # (n, 4)
    kind = np.argmin(stacked, 1) + 1
    return np.where(np.isfinite(stacked.min(1)), kind, Cause.NONE).astype(np.int8)
