"""The expert autopilot (privileged): follows its route, keeps its distance, obeys lights, yields.

Vectorised over every vehicle it drives. Per vehicle:
- lateral: pure pursuit on the route at a speed-dependent look-ahead;
- desired speed: the speed limit, lowered ahead of curves so lateral acceleration stays under
  ``max_lat_accel``;
- longitudinal: the Intelligent Driver Model (IDM) towards the nearest of: a vehicle or
  pedestrian in the route corridor, a red (or stoppable yellow) stop line, a roundabout entry
  whose yield zone is busy, and a junction entry whose exit has no room ("don't block the box").
When two vehicles block each other (crossing or merging paths), the one further ahead goes first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lbw.sim._expert_kernel import VEHICLE, corridor_gaps, drive, plan_distances, zone_busy
from lbw.sim.routes_table import RouteTable
from lbw.sim.vehicles import VehicleParams


@dataclass(frozen=True)
class ExpertConfig:
    lookahead_min: float = 2.5  # [m] pure-pursuit look-ahead at rest
    lookahead_time: float = 0.6  # [s] added look-ahead per m/s
    max_lat_accel: float = 2.0  # [m/s^2] in curves
    horizon: int = 40  # [route points] look-ahead window (ROUTE_SPACING m each)
    accel: float = 2.0  # [m/s^2] IDM maximum acceleration
    comfort_decel: float = 3.0  # [m/s^2] IDM comfortable deceleration
    headway: float = 1.0  # [s] IDM time headway
    min_gap: float = 2.0  # [m] IDM standstill gap
    vehicle_corridor: float = 2.2  # [m] centre-line points of a vehicle this close to the route block it
    # (two half-widths and a margin: catches the corner of a vehicle standing across the path)
    pedestrian_corridor: float = 2.6  # [m]
    stop_margin: float = 1.0  # [m] front bumper stops this far before a stop line
    yellow_decel: float = 4.0  # [m/s^2] stop for yellow only if this suffices
    yield_radius: float = 2.5  # [m] a vehicle this close to a yield zone point is in the zone
    yield_near: float = 15.0  # [m] within this of the merge it holds the zone, standing or not
    yield_time: float = 7.0  # [s] further up it holds the zone if it would reach the merge this soon
    box_room: float = 7.0  # [m] room needed beyond a junction exit before entering


@dataclass
class ExpertInputs:
    """What the expert may look at (all privileged truth)."""

    pose: np.ndarray  # (N, 3) all vehicles
    speed: np.ndarray  # (N,) [m/s]
    vehicle_points: np.ndarray  # (3N, 2) front, centre and rear points of every vehicle
    ped_points: np.ndarray  # (Q, 2) pedestrian obstacle points (positions, occupied crossings)
    ped_owner: np.ndarray  # (Q,) pedestrian of each point
    light_states: np.ndarray  # (G,) LightState
    yield_zone_points: np.ndarray  # (Z_pts, 2)
    yield_zone_dist: np.ndarray  # (Z_pts,) [m] from each point to its zone's merge
    yield_zone_id: np.ndarray  # (Z_pts,) zone of each point
    num_zones: int


def _params(speed_limit: float, vp: VehicleParams, cfg: ExpertConfig) -> np.ndarray:
    return np.array(
        [
            cfg.horizon,
            speed_limit,
            cfg.max_lat_accel,
            cfg.accel,
            cfg.comfort_decel,
            cfg.headway,
            cfg.min_gap,
            cfg.stop_margin,
            cfg.yellow_decel,
            cfg.box_room,
            cfg.lookahead_min,
            cfg.lookahead_time,
            vp.length / 2,
            vp.rear_to_center,
            vp.wheelbase,
            vp.max_steer,
            vp.max_accel,
            vp.max_brake,
            vp.rolling_decel,
        ],
        dtype=np.float64,
    )


def expert_controls(
    rows: np.ndarray,
    inputs: ExpertInputs,
    routes: RouteTable,
    speed_limit: float,
    vp: VehicleParams,
    cfg: ExpertConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Controls ``(len(rows), 3)`` = (steer, throttle, brake) for the vehicles ``rows``, what binds
    each one's speed (the ``_expert_kernel`` reason codes: free, vehicle, pedestrian, light,
    yield, box, route end) and the vehicle it follows (-1 if none)."""
    d = expert_decisions(rows, inputs, routes, speed_limit, vp, cfg)
    return d.controls, d.reason, d.leader


@dataclass(frozen=True)
class ExpertDecisions:
    """What the expert decided for each of its rows."""

    controls: np.ndarray  # (n, 3) steer, throttle, brake
    reason: np.ndarray  # (n,) what binds the speed (_expert_kernel codes)
    leader: np.ndarray  # (n,) the vehicle followed, -1 if none
    gap: np.ndarray  # (n,) [m] to what binds the speed, BIG (1e18) when free
    obstacle_speed: np.ndarray  # (n,) [m/s] of that obstacle (0 for stop lines and route ends)


def expert_decisions(
    rows: np.ndarray,
    inputs: ExpertInputs,
    routes: RouteTable,
    speed_limit: float,
    vp: VehicleParams,
    cfg: ExpertConfig,
) -> ExpertDecisions:
    """:func:`expert_controls` with the binding gap and obstacle speed of every row (what the
    expert's speed plan, :func:`planned_distances`, starts from)."""
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    pose = inputs.pose
    nv = len(pose)
    pts = np.concatenate([inputs.vehicle_points, inputs.ped_points])
    owner = np.concatenate([np.tile(np.arange(nv), 3), -1 - inputs.ped_owner.astype(np.int64)])
    gap, blocker = corridor_gaps(
        rows,
        routes.xy,
        routes.progress,
        routes.size,
        cfg.horizon,
        pts,
        owner,
        nv,
        cfg.vehicle_corridor,
        cfg.pedestrian_corridor,
        vp.length / 2,
        pose,
    )
    busy = zone_busy(
        inputs.yield_zone_points,
        inputs.yield_zone_dist,
        inputs.yield_zone_id.astype(np.int64),
        inputs.num_zones,
        pose,
        inputs.speed,
        cfg.yield_radius,
        cfg.yield_near,
        cfg.yield_time,
    )
    lights = inputs.light_states.astype(np.int64) if inputs.light_states.size else np.zeros(1, np.int64)
    controls, reason, binding = drive(
        rows,
        pose,
        inputs.speed,
        routes.xy,
        routes.curvature,
        routes.stop_group,
        routes.yield_zone,
        routes.junction,
        routes.progress,
        routes.size,
        gap,
        blocker,
        lights,
        busy,
        _params(speed_limit, vp, cfg),
    )
    leader = np.where(reason == VEHICLE, blocker, -1)
    return ExpertDecisions(controls, reason, leader, binding[:, 0].copy(), binding[:, 1].copy())


def planned_distances(
    routes: RouteTable,
    row: int,
    speed: float,
    gap: float,
    obstacle_speed: float,
    times: np.ndarray,
    speed_limit: float,
    vp: VehicleParams,
    cfg: ExpertConfig,
    dt: float = 0.1,
) -> np.ndarray:
    """``(K,)`` distances [m] along route row ``row`` that the expert plans to cover by each of
    ``times`` [s] from now (multiples of ``dt``), with what binds its speed now (``gap``,
    ``obstacle_speed``) kept as it is: its IDM and curve speeds rolled forward."""
    steps = np.rint(np.asarray(times, dtype=np.float64) / dt).astype(np.int64)
    if steps.min() < 1 or np.any(np.diff(steps) < 0):
        raise ValueError(f"times must be increasing multiples of {dt} s, got {times}")
    return plan_distances(
        routes.curvature[row],
        float(routes.progress[row]),
        int(routes.size[row]),
        float(speed),
        float(gap),
        float(obstacle_speed),
        _params(speed_limit, vp, cfg),
        dt,
        steps,
    )
