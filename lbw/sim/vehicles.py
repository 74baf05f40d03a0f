"""Vehicle dynamics: a kinematic bicycle model, vectorised over vehicles.

The pose is the box centre (docs/design.md: agent frame origin = box centre). Controls are normalised:
``steer`` in [-1, 1] (+ = left) scales the front-wheel angle up to ``max_steer``; ``throttle`` and
``brake`` in [0, 1] scale the accelerations ``max_accel`` and ``max_brake``. Speed never goes
negative (no reverse gear).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit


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
    p = params
    return _bicycle(
        np.ascontiguousarray(pose, dtype=np.float64),
        np.ascontiguousarray(speed, dtype=np.float64),
        np.ascontiguousarray(control, dtype=np.float64),
        dt,
        p.max_steer,
        p.rear_to_center,
        p.wheelbase,
        p.max_accel,
        p.max_brake,
        p.rolling_decel,
        p.max_speed,
    )


@njit(cache=True)
def _bicycle(pose, speed, control, dt, max_steer, lr, wheelbase, max_accel, max_brake, rolling, max_speed):  # noqa: ANN001
    out = np.empty_like(pose)
    new_speed = np.empty_like(speed)
    for i in range(pose.shape[0]):
        steer = min(max(control[i, 0], -1.0), 1.0)
        throttle = min(max(control[i, 1], 0.0), 1.0)
        brake = min(max(control[i, 2], 0.0), 1.0)
        accel = throttle * max_accel - brake * max_brake - (rolling if speed[i] > 0 else 0.0)
        v1 = min(max(speed[i] + accel * dt, 0.0), max_speed)
        v = 0.5 * (speed[i] + v1)
        beta = math.atan(lr / wheelbase * math.tan(steer * max_steer))
        dyaw = v / lr * math.sin(beta) * dt
        # exact arc: chord = 2 sin(dyaw/2) / dyaw * distance, along the mid-step course
        chord = v * dt if abs(dyaw) < 1e-9 else math.sin(dyaw / 2) / (dyaw / 2) * v * dt
        mid = pose[i, 2] + beta + dyaw / 2
        out[i, 0] = pose[i, 0] + chord * math.cos(mid)
        out[i, 1] = pose[i, 1] + chord * math.sin(mid)
        out[i, 2] = (pose[i, 2] + dyaw + math.pi) % (2 * math.pi) - math.pi
        new_speed[i] = v1
    return out, new_speed
