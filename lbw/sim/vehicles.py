"""Vehicle dynamics: a kinematic bicycle model, vectorised over vehicles.

The pose is the box centre (DESIGN.md: agent frame origin = box centre). Controls are normalised:
``steer`` in [-1, 1] (+ = left) scales the front-wheel angle up to ``max_steer``; ``throttle`` and
``brake`` in [0, 1] scale the accelerations ``max_accel`` and ``max_brake``. Speed never goes
negative (no reverse gear).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class VehicleParams:
    length: float = 4.5  # [m] box length
    width: float = 2.0  # [m] box width
    wheelbase: float = 2.7  # [m]
    rear_to_center: float = 1.35  # [m] rear axle to box centre (lr)
    max_steer: float = math.radians(35.0)  # [rad] front-wheel angle at |steer| = 1
    max_accel: float = 3.0  # [m/s^2] at throttle = 1
    max_brake: float = 8.0  # [m/s^2] at brake = 1
    rolling_decel: float = 0.2  # [m/s^2] when coasting
    max_speed: float = 20.0  # [m/s]


def slip_angle(steer: np.ndarray, params: VehicleParams) -> np.ndarray:
    """Slip angle beta [rad] of the box centre for normalised steering."""
    delta = np.clip(steer, -1.0, 1.0) * params.max_steer
    return np.arctan(params.rear_to_center / params.wheelbase * np.tan(delta))


def turn_radius(steer: float, params: VehicleParams) -> float:
    """Radius [m] of the circle the box centre drives at constant steering (closed form)."""
    beta = float(slip_angle(np.array(steer), params))
    return math.inf if beta == 0 else params.rear_to_center / abs(math.sin(beta))


def step_bicycle(
    pose: np.ndarray, speed: np.ndarray, control: np.ndarray, dt: float, params: VehicleParams
) -> tuple[np.ndarray, np.ndarray]:
    """Advance ``pose`` ``(N, 3)`` and ``speed`` ``(N,)`` [m/s] by ``dt`` [s] under ``control``
    ``(N, 3)`` = (steer, throttle, brake). Within a step the centre moves on an exact arc at the
    mean speed, so a constant control traces the closed-form circle."""
    steer = np.clip(control[:, 0], -1.0, 1.0)
    throttle = np.clip(control[:, 1], 0.0, 1.0)
    brake = np.clip(control[:, 2], 0.0, 1.0)
    accel = (
        throttle * params.max_accel
        - brake * params.max_brake
        - np.where(speed > 0, params.rolling_decel, 0.0)
    )
    new_speed = np.clip(speed + accel * dt, 0.0, params.max_speed)
    v = 0.5 * (speed + new_speed)
    beta = slip_angle(steer, params)
    omega = v / params.rear_to_center * np.sin(beta)  # [rad/s]
    course = pose[:, 2] + beta
    dyaw = omega * dt
    small = np.abs(dyaw) < 1e-9
    safe = np.where(small, 1.0, dyaw)
    # exact arc: chord factor sin(x)/x and mid-course direction
    chord = np.where(small, 1.0, np.sin(safe / 2) / (safe / 2)) * v * dt
    mid = course + dyaw / 2
    out = np.empty_like(pose)
    out[:, 0] = pose[:, 0] + chord * np.cos(mid)
    out[:, 1] = pose[:, 1] + chord * np.sin(mid)
    out[:, 2] = (pose[:, 2] + dyaw + np.pi) % (2 * np.pi) - np.pi
    return out, new_speed
