"""LBC's waypoint controller: predicted waypoints -> (steer, throttle, brake).

Lateral: fit the circle through the origin, tangent to the heading, that best matches the
waypoints (least squares on its curvature); take the point of that arc as far away as the aim
waypoint (waypoint 3 for left turns, 2 otherwise); a PID on the angle to that point gives the
steering, with its own gains in turns. Longitudinal: the target speed is the mean spacing of the
first waypoints over their time step; a PID on the speed error gives the throttle; below
``brake_speed`` it brakes fully, and well above the target it brakes gently (our cars have no
engine braking worth the name).

PIDs follow LBC: the integral is the mean error over a short window, the derivative the change
over one step.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from lbw.sim.town import Movement


@dataclass(frozen=True)
class PidGains:
    kp: float
    ki: float
    kd: float = 0.0


@dataclass(frozen=True)
class ControllerConfig:
    waypoint_dt: float = 0.5  # [s] between predicted waypoints
    steer_turn: PidGains = PidGains(1.0, 0.1)  # on the angle [rad] to the aim point, at turns
    steer_straight: PidGains = PidGains(0.8, 0.1)  # elsewhere
    throttle: PidGains = PidGains(1.0, 0.1, 2.5)  # on the speed error [m/s]
    # LBC's gains were tuned for CARLA cars whose |steer| = 1 turns the wheels about 70 deg; ours
    # turn them 35 deg (VehicleParams.max_steer), so the same wheel angle needs twice the command
    steer_scale: float = 2.0
    window: int = 20  # [steps] of the integral term
    aim_left: int = 3  # waypoint (1-based) aimed at for left turns
    aim_other: int = 2
    speed_waypoints: int = 3  # target speed from the spacing of the origin and these waypoints
    brake_speed: float = 1.0  # [m/s] full brake below this target speed
    max_speed_error: float = 0.25  # [m/s] the throttle PID sees at most this shortfall (LBC)
    max_throttle: float = 0.75
    overspeed: float = 2.0  # [m/s] faster than target + this: brake gently
    overspeed_brake: float = 0.3


class Pid:
    def __init__(self, gains: PidGains, window: int):
        self.gains = gains
        self.errors: deque[float] = deque(maxlen=window)

    def step(self, error: float) -> float:
        self.errors.append(error)
        g = self.gains
        integral = sum(self.errors) / len(self.errors)
        derivative = self.errors[-1] - self.errors[-2] if len(self.errors) > 1 else 0.0
        return g.kp * error + g.ki * integral + g.kd * derivative


def arc_curvature(waypoints: np.ndarray) -> float:
    """Curvature [1/m] (+ = left) of the least-squares circle through the origin tangent to the
    x axis: points on it satisfy ``kappa (x^2 + y^2) = 2 y``."""
    r2 = (waypoints**2).sum(-1)
    den = float((r2**2).sum())
    return 0.0 if den < 1e-9 else float(2.0 * (waypoints[:, 1] * r2).sum() / den)


def point_on_arc(curvature: float, chord: float) -> np.ndarray:
    """The point at straight-line distance ``chord`` [m] from the origin on the arc of
    ``curvature`` tangent to the x axis."""
    if abs(curvature * chord) < 1e-6:
        return np.array([chord, 0.0])
    half = math.asin(min(1.0, abs(curvature) * chord / 2.0))  # half the turned angle
    return chord * np.array([math.cos(half), math.copysign(math.sin(half), curvature)])


def target_speed(waypoints: np.ndarray, cfg: ControllerConfig) -> float:
    pts = np.concatenate([np.zeros((1, 2)), waypoints[: cfg.speed_waypoints]])
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).mean() / cfg.waypoint_dt)


class PidController:
    """One per episode (the PIDs keep state)."""

    def __init__(self, config: ControllerConfig | None = None):
        self.config = cfg = config or ControllerConfig()
        self.turn = Pid(cfg.steer_turn, cfg.window)
        self.straight = Pid(cfg.steer_straight, cfg.window)
        self.speed = Pid(cfg.throttle, cfg.window)
        self.aim = np.zeros(2)  # last aim point [m], viewer frame (for recordings)
        self.target = 0.0  # last target speed [m/s]

    def control(self, waypoints: np.ndarray, speed: float, command: int) -> np.ndarray:
        """``waypoints`` (K, 2) [m] in the vehicle frame, ``speed`` [m/s], ``command`` the route
        command -> (steer, throttle, brake)."""
        cfg = self.config
        wp = np.asarray(waypoints, dtype=np.float64)
        aim_index = (cfg.aim_left if command == Movement.LEFT else cfg.aim_other) - 1
        chord = float(np.linalg.norm(wp[aim_index]))
        self.aim = point_on_arc(arc_curvature(wp), chord) if chord > 1e-3 else np.array([1.0, 0.0])
        alpha = math.atan2(self.aim[1], self.aim[0])
        turning = command in (Movement.LEFT, Movement.RIGHT)
        steer_pid, idle_pid = (self.turn, self.straight) if turning else (self.straight, self.turn)
        steer = float(np.clip(cfg.steer_scale * steer_pid.step(alpha), -1.0, 1.0))
        idle_pid.errors.clear()
        self.target = target = target_speed(wp, cfg)
        if target < cfg.brake_speed:
            self.speed.errors.clear()
            return np.array([steer, 0.0, 1.0])
        error = float(np.clip(target - speed, 0.0, cfg.max_speed_error))
        throttle = float(np.clip(self.speed.step(error), 0.0, cfg.max_throttle))
        brake = cfg.overspeed_brake if speed > target + cfg.overspeed else 0.0
        return np.array([steer, 0.0 if brake else throttle, brake])
