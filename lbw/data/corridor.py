"""The region ahead of a viewer (:mod:`lbw.data.hidden`): where it drives next
(:func:`future_path`), the corridor along that path out to its braking reach (:func:`corridor`)
and the corridor's sample points (:func:`corridor_points`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lbw.data.causes import CauseConfig


@dataclass(frozen=True)
class Corridor:
    """Paths of a batch of samples ``(n, ...)``: vertices in the world and their arc lengths."""

    path: np.ndarray  # (n, V, 2) [m] from the viewer's centre, a vertex every path_spacing
    cum: np.ndarray  # (n, V) [m] arc length at each vertex
    start: float  # [m] arc length of the front bumper
    reach: np.ndarray  # (n,) [m] corridor length beyond the front bumper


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
) -> Corridor:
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
    return Corridor(path, _arc_lengths(path), half_length, reach)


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


def corridor_points(c: Corridor, cfg: CauseConfig) -> tuple[np.ndarray, np.ndarray]:
    """Sample points ``(n, M, 3, 2)`` of the corridor (``step`` apart along the path, on its
    centre line and ``lateral`` to each side) and their validity ``(n, M)`` (within reach)."""
    m = int(np.ceil(c.reach.max() / cfg.step)) + 1 if len(c.reach) else 1
    s = c.start + cfg.step * np.arange(m)  # (M,)
    valid = s[None, :] <= (c.start + c.reach)[:, None] + 1e-9  # (n, M)
    centre, u = _at(c.path, c.cum, s)
    normal = np.stack([-u[..., 1], u[..., 0]], -1)
    offsets = np.array([-cfg.lateral, 0.0, cfg.lateral])
    return centre[:, :, None] + offsets[None, None, :, None] * normal[:, :, None], valid
