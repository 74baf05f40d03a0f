"""The waypoint controller: predicted waypoints -> (steer, throttle, brake).

A policy that predicts ``K`` waypoints (the agent's future positions ``waypoint_dt`` apart, in its
own frame) hands them to this controller; the oracle (:mod:`lbw.control.oracle`) hands it the
true route at the expert's planned speeds, which is how each design below was judged
(docs/policy.md, "Choosing the controller").

Lateral (:class:`Lateral`):
- ``tangent-arc``: fit the circle through the origin *tangent to the heading* that best matches
  the waypoints, aim at its point as far away as the aim waypoint, PID on the angle. Our first
  transplant of LBC; forcing the tangent makes it cut every turn by 1-2 m.
- ``lbc-projection``: LBC's own: the least-squares circle through the origin and the waypoints
  (free centre), the aim waypoint projected onto it, PID on the angle to that point.
- ``direct``: PID on the angle to the aim waypoint itself.
- ``pure-pursuit``: the expert's own steering law on the waypoint path: the point of the path
  (origin, then the waypoints) at a speed-dependent look-ahead, bicycle geometry about the rear
  axle, no PID.

The aim waypoint (1-based) is set per command (``aim_left``, ``aim_right``, ``aim_other``).

Longitudinal (:class:`Longitudinal`):
- ``lbc``: LBC-like: target speed = mean spacing of the origin and the first ``speed_waypoints``
  waypoints over ``waypoint_dt``; a throttle PID with the gains of LBC's bird's-eye agent
  (1.0, 0.1, 2.5) on the shortfall, clipped to 0.25 m/s and to throttle 0.75 as the PID agents
  descended from LBC do (TransFuser's ``clip_delta`` and ``max_throttle``; LBC's own bird's-eye
  agent clips neither), so it accelerates at ~0.6 m/s^2; a gentle brake only when more than
  2 m/s too fast (ours: LBC only brakes below its stop threshold).
- ``proportional``: acceleration ``speed_gain * (target - speed)`` both ways, turned into throttle
  or brake through the vehicle's own acceleration and braking limits.
- ``plan``: the waypoints' distances along their path are fitted with ``s(t) = v t + a t^2 / 2``
  (least squares over the first ``speed_waypoints``); the planned acceleration ``a`` is fed
  forward and ``speed_gain * (v - speed)`` corrects the speed.

Every mode brakes fully when the target speed is under ``brake_speed`` (the plan is to stand).
PIDs follow LBC: the integral is the mean error over a short window, the derivative the change
over one step (LBC's window starts full of zeros, ours empty: the first steps' integral is the
mean of the errors seen so far, not diluted by zeros). LBC aims at waypoint 3 for left turns and
2 otherwise; our aims were chosen on the oracle (docs/policy.md).
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from lbw.sim.town import Movement
from lbw.sim.vehicles import VehicleParams


class Lateral(enum.StrEnum):
    TANGENT_ARC = "tangent-arc"
    LBC_PROJECTION = "lbc-projection"
    DIRECT = "direct"
    PURE_PURSUIT = "pure-pursuit"


class Longitudinal(enum.StrEnum):
    LBC = "lbc"
    PROPORTIONAL = "proportional"
    PLAN = "plan"


@dataclass(frozen=True)
class PidGains:
    kp: float
    ki: float
    kd: float = 0.0


@dataclass(frozen=True)
class ControllerConfig:
    waypoint_dt: float = 0.5  # [s] between predicted waypoints
    # chosen on the oracle on Town01's development routes (docs/policy.md, benchmarks/controller_selection.py)
    lateral: Lateral = Lateral.PURE_PURSUIT
    longitudinal: Longitudinal = Longitudinal.PROPORTIONAL
    # -- lateral, PID modes (tangent-arc, lbc-projection, direct)
    aim_left: int = 2  # waypoint (1-based) aimed at for left turns
    aim_right: int = 2
    aim_other: int = 2
    steer_turn: PidGains = PidGains(1.0, 0.1)  # on the angle [rad] to the aim point, at turns
    steer_straight: PidGains = PidGains(0.8, 0.1)  # elsewhere
    # LBC's gains were tuned for CARLA cars whose |steer| = 1 turns the wheels about 70 deg; ours
    # turn them 35 deg (VehicleParams.max_steer), so the same wheel angle needs twice the command
    steer_scale: float = 2.0
    window: int = 20  # [steps] of the integral term
    # -- lateral, pure pursuit (the expert's look-ahead, lbw.sim.expert.ExpertConfig)
    lookahead_min: float = 2.5  # [m] at rest
    lookahead_time: float = 0.6  # [s] added look-ahead per m/s
    # -- longitudinal
    speed_waypoints: int = 3  # target speed (and the plan fit) from the first this many waypoints
    brake_speed: float = 1.0  # [m/s] full brake below this target speed
    throttle: PidGains = PidGains(1.0, 0.1, 2.5)  # lbc: on the speed error [m/s]
    max_speed_error: float = 0.25  # [m/s] lbc: the throttle PID sees at most this shortfall
    max_throttle: float = 0.75  # lbc
    overspeed: float = 2.0  # [m/s] lbc: faster than target + this: brake gently
    overspeed_brake: float = 0.3  # lbc
    speed_gain: float = 2.0  # [1/s] proportional, plan: acceleration per m/s of speed error
    vehicle: VehicleParams = field(default_factory=VehicleParams)  # pedal -> acceleration map

    def aim_waypoint(self, command: int) -> int:
        """The aim waypoint's 0-based index for a route command."""
        if command == Movement.LEFT:
            return self.aim_left - 1
        return (self.aim_right if command == Movement.RIGHT else self.aim_other) - 1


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


# -- geometry of the aim ---------------------------------------------------------------------------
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


def fit_circle(points: np.ndarray) -> tuple[np.ndarray, float] | None:
    """The algebraic least-squares circle (centre ``(2,)`` [m], radius [m]) through ``points``
    ``(N, 2)``, as LBC fits its waypoints; ``None`` when they are (nearly) collinear."""
    mean = points.mean(0)
    u, v = (points - mean).T
    a = np.array([[u @ u, u @ v], [u @ v, v @ v]])
    b = 0.5 * np.array([(u**3).sum() + (u * v * v).sum(), (v**3).sum() + (v * u * u).sum()])
    if abs(np.linalg.det(a)) < 1e-9 * max(float(np.trace(a)) ** 2, 1e-12):
        return None
    centre = np.linalg.solve(a, b)
    radius = math.sqrt(float(centre @ centre) + float(a[0, 0] + a[1, 1]) / len(points))
    if radius > 1e4:
        return None
    return centre + mean, radius


def project_on_circle(point: np.ndarray, circle: tuple[np.ndarray, float] | None) -> np.ndarray:
    """The point of the circle nearest ``point`` (``point`` itself without a circle)."""
    if circle is None:
        return point
    centre, radius = circle
    d = point - centre
    norm = float(np.linalg.norm(d))
    return point if norm < 1e-9 else centre + d / norm * radius


def path_point(waypoints: np.ndarray, distance: float) -> np.ndarray:
    """The point ``distance`` [m] along the path from the origin through ``waypoints`` (past its
    end: on the line of its last segment; a path shorter than 0.1 m: straight ahead)."""
    pts = np.concatenate([np.zeros((1, 2)), waypoints])
    seg = np.diff(pts, axis=0)
    lengths = np.linalg.norm(seg, axis=1)
    total = float(lengths.sum())
    if total < 0.1:
        return np.array([distance, 0.0])
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    k = int(np.searchsorted(cum, distance, side="right")) - 1
    k = min(max(k, 0), len(seg) - 1)
    while lengths[k] < 1e-6 and k > 0:  # a standing end: extend the last real segment
        k -= 1
    return pts[k] + seg[k] / lengths[k] * (distance - cum[k])


def path_distances(waypoints: np.ndarray) -> np.ndarray:
    """``(K,)`` [m] distance along the path from the origin to each waypoint."""
    pts = np.concatenate([np.zeros((1, 2)), waypoints])
    return np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))


def target_speed(waypoints: np.ndarray, cfg: ControllerConfig) -> float:
    """[m/s] mean spacing of the origin and the first ``speed_waypoints`` waypoints over
    ``waypoint_dt`` (LBC's target)."""
    pts = np.concatenate([np.zeros((1, 2)), waypoints[: cfg.speed_waypoints]])
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).mean() / cfg.waypoint_dt)


def speed_plan(waypoints: np.ndarray, cfg: ControllerConfig) -> tuple[float, float]:
    """(v [m/s], a [m/s^2]) of the least-squares ``s(t) = v t + a t^2 / 2`` through the first
    ``speed_waypoints`` waypoints' path distances at ``t = waypoint_dt, 2 waypoint_dt, ...``."""
    n = max(2, min(cfg.speed_waypoints, len(waypoints)))
    s = path_distances(waypoints)[:n]
    t = cfg.waypoint_dt * np.arange(1, n + 1)
    design = np.stack([t, 0.5 * t * t], -1)
    (v, a), *_ = np.linalg.lstsq(design, s, rcond=None)
    return float(v), float(a)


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
        wp = np.asarray(waypoints, dtype=np.float64)
        steer = self._steer(wp, speed, command)
        throttle, brake = self._pedals(wp, speed)
        return np.array([steer, throttle, brake])

    # -- lateral ---------------------------------------------------------------------------------
    def _steer(self, wp: np.ndarray, speed: float, command: int) -> float:
        cfg = self.config
        if cfg.lateral == Lateral.PURE_PURSUIT:
            return self._pure_pursuit(wp, speed)
        aim_at = wp[cfg.aim_waypoint(command)]
        chord = float(np.linalg.norm(aim_at))
        if chord < 1e-3:
            self.aim = np.array([1.0, 0.0])
        elif cfg.lateral == Lateral.TANGENT_ARC:
            self.aim = point_on_arc(arc_curvature(wp), chord)
        elif cfg.lateral == Lateral.LBC_PROJECTION:
            self.aim = project_on_circle(aim_at, fit_circle(np.concatenate([np.zeros((1, 2)), wp])))
        else:
            self.aim = aim_at
        alpha = math.atan2(self.aim[1], self.aim[0])
        turning = command in (Movement.LEFT, Movement.RIGHT)
        steer_pid, idle_pid = (self.turn, self.straight) if turning else (self.straight, self.turn)
        idle_pid.errors.clear()
        return float(np.clip(cfg.steer_scale * steer_pid.step(alpha), -1.0, 1.0))

    def _pure_pursuit(self, wp: np.ndarray, speed: float) -> float:
        cfg, vp = self.config, self.config.vehicle
        self.aim = path_point(wp, cfg.lookahead_min + cfg.lookahead_time * max(speed, 0.0))
        tx, ty = self.aim[0] + vp.rear_to_center, self.aim[1]  # about the rear axle
        delta = math.atan(2.0 * vp.wheelbase * ty / max(tx * tx + ty * ty, 1.0))
        return float(np.clip(delta / vp.max_steer, -1.0, 1.0))

    # -- longitudinal ----------------------------------------------------------------------------
    def _pedals(self, wp: np.ndarray, speed: float) -> tuple[float, float]:
        cfg = self.config
        self.target = target = target_speed(wp, cfg)
        if target < cfg.brake_speed:
            self.speed.errors.clear()
            return 0.0, 1.0
        if cfg.longitudinal == Longitudinal.LBC:
            error = float(np.clip(target - speed, 0.0, cfg.max_speed_error))
            throttle = float(np.clip(self.speed.step(error), 0.0, cfg.max_throttle))
            brake = cfg.overspeed_brake if speed > target + cfg.overspeed else 0.0
            return (0.0 if brake else throttle), brake
        if cfg.longitudinal == Longitudinal.PROPORTIONAL:
            accel = cfg.speed_gain * (target - speed)
        else:
            v_plan, a_plan = speed_plan(wp, cfg)
            self.target = v_plan
            accel = a_plan + cfg.speed_gain * (v_plan - speed)
        return self._accelerate(accel, speed)

    def _accelerate(self, accel: float, speed: float) -> tuple[float, float]:
        """(throttle, brake) that give ``accel`` [m/s^2] through the vehicle model."""
        vp = self.config.vehicle
        rolling = vp.rolling_decel if speed > 0 else 0.0
        if accel + rolling >= 0.0:
            return float(np.clip((accel + rolling) / vp.max_accel, 0.0, 1.0)), 0.0
        return 0.0, float(np.clip(-(accel + rolling) / vp.max_brake, 0.0, 1.0))
