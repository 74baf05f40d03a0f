"""One ``Policy`` interface for whoever drives the ego in a closed-loop episode.

A policy drives many episodes at once (the benchmark runner steps them in lock-step so the
learned model runs one batch per step). ``start(world, seed)`` makes the per-episode state (PID
integrators, the perception noise generator, what was last seen); ``act(worlds, states)`` returns
one control (steer, throttle, brake) per episode, or ``None`` where the world's own expert
should drive.

- :class:`ExpertPolicy`: the privileged autopilot (the reference row of every table).
- :class:`OraclePolicy`: what a perfect waypoint network would predict (the true route at the
  expert's planned speeds), through the learned agent's controller: the second reference row,
  what the controller alone costs.
- :class:`RouteFollower`: waypoints read off the true route at a fixed speed, through the PID
  controller (checks the controller without a model).
- :class:`lbw.control.agent.LearnedAgent`: perception -> BEV -> waypoint network -> PID.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from lbw.control.pid import ControllerConfig, PidController
from lbw.geometry import world_to_local
from lbw.sim.expert import expert_decisions, planned_distances
from lbw.sim.planner import ROUTE_SPACING
from lbw.sim.world import World
from lbw.sim.world_types import DT

Control = np.ndarray | None  # (3,) steer, throttle, brake; None = the expert drives


class Policy(Protocol):
    name: str

    def start(self, world: World, seed: int) -> Any: ...

    def act(self, worlds: Sequence[World], states: Sequence[Any]) -> list[Control]: ...


class ExpertPolicy:
    name = "expert"

    def start(self, world: World, seed: int) -> None:
        return None

    def act(self, worlds: Sequence[World], states: Sequence[Any]) -> list[Control]:
        return [None] * len(worlds)


def route_waypoints(world: World, speed: float, count: int = 5, dt: float = 0.5) -> np.ndarray:
    """``(count, 2)`` points of the ego's route ``speed * dt * k`` metres ahead of its progress,
    in the ego frame [m] (stops at the route's end)."""
    return route_points(world, speed * dt * np.arange(1, count + 1))


def route_points(world: World, distances: np.ndarray) -> np.ndarray:
    """``(K, 2)`` points of the ego's route ``distances`` [m] ahead of its progress, in the ego
    frame [m] (stops at the route's end)."""
    routes = world.routes
    size = int(routes.size[0])
    ahead = routes.progress[0] + np.asarray(distances, dtype=np.float64) / ROUTE_SPACING
    idx = np.clip(ahead, 0, size - 1)
    lo = np.floor(idx).astype(int)
    hi = np.minimum(lo + 1, size - 1)
    frac = (idx - lo)[:, None]
    pts = routes.xy[0, lo] * (1 - frac) + routes.xy[0, hi] * frac
    return world_to_local(pts, world.pose[0])


def curve_speed(world: World, speed: float, max_lat_accel: float, reach: float = 15.0) -> float:
    """``speed`` [m/s], lowered so the sharpest route curvature within ``reach`` [m] ahead is
    driven at no more than ``max_lat_accel`` [m/s^2]."""
    routes = world.routes
    lo = int(routes.progress[0])
    hi = min(int(routes.size[0]), lo + int(reach / ROUTE_SPACING) + 1)
    kappa = float(np.abs(routes.curvature[0, lo:hi]).max()) if hi > lo else 0.0
    return min(speed, float(np.sqrt(max_lat_accel / kappa))) if kappa > 1e-6 else speed


class RouteFollower:
    """Follows the true route through the PID controller, ignoring traffic: waypoints at
    ``speed`` [m/s], slower in curves (at most ``max_lat_accel``)."""

    name = "route-follower"

    def __init__(
        self, speed: float = 6.0, max_lat_accel: float = 2.0, controller: ControllerConfig | None = None
    ):
        self.speed = speed
        self.max_lat_accel = max_lat_accel
        self.controller = controller or ControllerConfig()

    def start(self, world: World, seed: int) -> PidController:
        return PidController(self.controller)

    def act(self, worlds: Sequence[World], states: Sequence[PidController]) -> list[Control]:
        out: list[Control] = []
        for world, pid in zip(worlds, states, strict=True):
            speed = curve_speed(world, self.speed, self.max_lat_accel)
            wp = route_waypoints(world, speed, dt=pid.config.waypoint_dt)
            out.append(pid.control(wp, float(world.speed[0]), world.ego_command()))
        return out


def oracle_waypoints(world: World, count: int = 5, dt: float = 0.5) -> np.ndarray:
    """``(count, 2)`` [m], ego frame: where the expert, driving the ego from here, plans to be
    ``dt, 2 dt, ...`` seconds from now (its IDM and curve speeds rolled forward with what binds
    its speed now, :func:`lbw.sim.expert.planned_distances`), on the ego's true route. The expert
    sees every vehicle as it does when it drives the ego itself."""
    cfg = world.config
    rows = np.arange(world.n)
    decided = expert_decisions(
        rows, world.expert_inputs(), world.routes, world.town.speed_limit, cfg.vehicle, cfg.expert
    )
    times = dt * np.arange(1, count + 1)
    distances = planned_distances(
        world.routes,
        0,
        float(world.speed[0]),
        float(decided.gap[0]),
        float(decided.obstacle_speed[0]),
        times,
        world.town.speed_limit,
        cfg.vehicle,
        cfg.expert,
        dt=DT,
    )
    return route_points(world, distances)


@dataclass
class OracleState:
    controller: PidController
    waypoints: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (K, 2) [m] last plan
    command: int = 0


class OraclePolicy:
    """The perfect network's waypoints (:func:`oracle_waypoints`, the same K and spacing as the
    learned agent's) through the learned agent's controller. Its score is the ceiling the
    controller leaves a learned model; the expert's is the ceiling of the driving itself."""

    name = "oracle"

    def __init__(self, controller: ControllerConfig | None = None, waypoints: int = 5):
        self.controller = controller or ControllerConfig()
        self.waypoints = waypoints

    def start(self, world: World, seed: int) -> OracleState:
        return OracleState(PidController(self.controller))

    def act(self, worlds: Sequence[World], states: Sequence[OracleState]) -> list[Control]:
        out: list[Control] = []
        for world, state in zip(worlds, states, strict=True):
            state.waypoints = oracle_waypoints(world, self.waypoints, self.controller.waypoint_dt)
            state.command = world.ego_command()
            out.append(state.controller.control(state.waypoints, float(world.speed[0]), state.command))
        return out
