"""Waypoints built by hand for the waypoint-controller tests (tests/control/test_pid_*.py): lines
from the origin and arcs of circles tangent to the heading, and the vehicle they are driven by."""

from __future__ import annotations

import math

import numpy as np

from lbw.sim.vehicles import VehicleParams

VP = VehicleParams()  # wheelbase 2.7 m, rear axle 1.35 m behind the centre, 35 deg, 3 / 8 m/s^2, 0.2 coast


def line(step: float, k: int = 5, angle: float = 0.0) -> np.ndarray:
    """``k`` waypoints ``step`` [m] apart on the ray from the origin at ``angle`` [rad]."""
    return step * np.arange(1, k + 1)[:, None] * np.array([math.cos(angle), math.sin(angle)])


def left_circle(radius: float, phi: np.ndarray) -> np.ndarray:
    """Points at angles ``phi`` on the circle of ``radius`` through the origin tangent to +x (centre
    (0, radius)): the path of a car turning left from the origin."""
    return np.stack([radius * np.sin(phi), radius - radius * np.cos(phi)], -1)
