"""The curves a town's lanes are made of, sampled every ``SAMPLE`` metres: smooth reference lines
through a road's via points, junction connectors, roundabout ring arcs, and polylines trimmed to
where their junctions begin."""

from __future__ import annotations

import math

import numpy as np

from lbw.geometry import polyline_lengths, resample_polyline
from lbw.sim.town_spec import TownFileError

SAMPLE = 0.5  # [m] lane point spacing


def catmull_rom(points: np.ndarray, samples_per_segment: int = 20) -> np.ndarray:
    """Smooth curve through ``points`` (centripetal Catmull-Rom), ends kept."""
    p = np.vstack([2 * points[0] - points[1], points, 2 * points[-1] - points[-2]])
    out = []
    for i in range(1, len(p) - 2):
        p0, p1, p2, p3 = p[i - 1], p[i], p[i + 1], p[i + 2]
        t = np.linspace(0, 1, samples_per_segment, endpoint=False)[:, None]
        out.append(
            0.5
            * (
                (2 * p1)
                + (-p0 + p2) * t
                + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t**2
                + (-p0 + 3 * p1 - 3 * p2 + p3) * t**3
            )
        )
    out.append(points[-1:])
    return np.vstack(out)


def bezier(p0: np.ndarray, h0: float, p1: np.ndarray, h1: float) -> np.ndarray:
    """Cubic Bezier from ``p0`` heading ``h0`` to ``p1`` heading ``h1``, sampled every SAMPLE m."""
    chord = float(np.linalg.norm(p1 - p0))
    d = 0.4 * chord
    c0 = p0 + d * np.array([math.cos(h0), math.sin(h0)])
    c1 = p1 - d * np.array([math.cos(h1), math.sin(h1)])
    t = np.linspace(0, 1, max(int(chord / 0.2), 8))[:, None]
    curve = (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * c0 + 3 * (1 - t) * t**2 * c1 + t**3 * p1
    return resample_polyline(curve, SAMPLE)


def ccw_arc(center: np.ndarray, radius: float, a0: float, a1: float) -> np.ndarray:
    """Counter-clockwise arc from angle ``a0`` to ``a1`` [rad]."""
    a1 = a0 + (a1 - a0) % (2 * math.pi)
    n = max(int(radius * (a1 - a0) / SAMPLE), 2)
    a = np.linspace(a0, a1, n + 1)
    return center + radius * np.stack([np.cos(a), np.sin(a)], -1)


def trim_polyline(points: np.ndarray, start: float, end: float, where: str) -> np.ndarray:
    """Keep the part of a polyline between arc lengths ``start`` and ``length - end``."""
    s = polyline_lengths(points)
    if s[-1] - start - end < 5.0:
        raise TownFileError(
            f"{where} is too short ({s[-1]:.1f} m) for its junctions (needs > {start + end + 5:.1f} m)"
        )
    t = np.arange(start, s[-1] - end, SAMPLE)
    t = np.append(t, s[-1] - end)
    return np.stack([np.interp(t, s, points[:, 0]), np.interp(t, s, points[:, 1])], -1)


def heading_out(points: np.ndarray) -> float:
    """Heading of a polyline leaving its first point (measured over ~10 m)."""
    s = polyline_lengths(points)
    k = int(np.searchsorted(s, min(10.0, s[-1])))
    d = points[min(k, len(points) - 1)] - points[0]
    return math.atan2(d[1], d[0])
