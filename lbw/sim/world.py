"""The world: town + vehicles + pedestrians + lights, stepped at dt = 0.1 s.

Vehicle 0 is the ego when the world has one (``ego_route`` given); it is driven by the caller's
controls or, without them, by the expert. Every other vehicle is background traffic driven by the
expert on random routes that grow as it drives. Collisions come from a pymunk space of sensor
shapes (:mod:`lbw.sim.collision_space`); the step, traffic conditions, events and config are in
:mod:`lbw.sim.world_types`.
"""

from __future__ import annotations

import numpy as np
import pymunk

from lbw.geometry import box_corners, segments_intersect, wrap_angle
from lbw.sim._expert_kernel import LIGHT as REASON_LIGHT
from lbw.sim._expert_kernel import light_demand, queue_heads
from lbw.sim.collision_space import CollisionSpace
from lbw.sim.expert import ExpertInputs, expert_controls
from lbw.sim.lights import LightState, TrafficLights
from lbw.sim.pedestrians import Pedestrians
from lbw.sim.planner import NoRouteError, Route, RouteAnchor, build_route, plan_lanes
from lbw.sim.routes_table import CAPACITY, RouteTable
from lbw.sim.town import LaneKind, Town, load_town
from lbw.sim.vehicles import step_bicycle
from lbw.sim.world_types import DT, Event, EventType, WorldConfig, traffic_counts

__all__ = ["World"]

SPAWN_SPACING = 12.0  # [m] between spawned vehicles
EXTEND_BELOW = 120  # [route points] background routes grow when less is left


class World:
    """A running simulation. Arrays are live views, updated in place by :meth:`step`:
    ``pose`` ``(N, 3)`` [m, m, rad], ``speed`` ``(N,)`` [m/s], ``control`` ``(N, 3)``,
    ``peds.xy`` ``(P, 2)``; ``light_states`` ``(G,)``; ``t`` [s]."""

    def __init__(self, config: WorldConfig, ego_route: Route | None = None, town: Town | None = None):
        self.config = config
        self.town = town if town is not None else load_town(config.town)
        self.rng = np.random.default_rng(config.seed)
        nb, npd = traffic_counts(self.town, config.traffic)
        nb = config.num_vehicles if config.num_vehicles is not None else nb
        npd = config.num_pedestrians if config.num_pedestrians is not None else npd
        self.has_ego = ego_route is not None
        self.ego_route = ego_route
        n = nb + int(self.has_ego)
        self.n = n
        vp = config.vehicle
        self.pose = np.zeros((n, 3))
        self.speed = np.zeros(n)
        self.control = np.zeros((n, 3))
        self.expert_reason = np.zeros(n, np.int64)  # what binds each expert-driven vehicle's speed
        self.expert_leader = np.full(n, -1, np.int64)  # the vehicle it follows, -1 if none
        self.routes = RouteTable(n, max(CAPACITY, len(ego_route) + 1) if ego_route is not None else CAPACITY)
        self.stopped_for = np.zeros(n)
        self.t = 0.0
        self.step_count = 0
        self.respawns = 0
        self.lights = TrafficLights(self.town, config.lights, self.rng)
        self.light_states = self.lights.states()
        self._road_lanes = [lane.id for lane in self.town.lanes if lane.kind == LaneKind.ROAD]
        self._confined: dict[int, frozenset[int]] = {}  # vehicle -> the only lanes its routes use
        self._lane_group = np.array([lane.light_group for lane in self.town.lanes], np.int64)
        if self.has_ego:
            assert ego_route is not None
            self.routes.set(0, ego_route)
            self.pose[0] = (*ego_route.xy[0], ego_route.yaw[0])
        self._spawn_background(range(int(self.has_ego), n))
        self.peds = Pedestrians(self.town, npd, config.pedestrians, self.rng)
        zones = [z for z in self.town.yield_zones]
        packed = np.vstack(zones) if zones and sum(len(z) for z in zones) else np.zeros((0, 3))
        self._zone_pts, self._zone_dist = (
            np.ascontiguousarray(packed[:, :2]),
            np.ascontiguousarray(packed[:, 2]),
        )
        self._zone_id = (
            np.concatenate([np.full(len(z), k) for k, z in enumerate(zones)])
            if zones
            else np.zeros(0, np.int64)
        )
        self.collisions = CollisionSpace(self.town, n, self.peds.count, vp, config.pedestrians.radius)
        self.space = self.collisions.space  # what the ego's LiDAR casts its rays in
        self.collisions.sync(self.pose, self.peds.xy)
        # one stop line per approach, shared by its movement signals
        self._stop_line_groups = self.town.approach_signals()
        self._stop_lines = np.array(
            [self.town.light_groups[m[0]].stop_line for m in self._stop_line_groups]
        ).reshape(-1, 2, 2)
        self.events: list[Event] = []
        self.ego_prev_front = self._front(0) if self.has_ego else None

    # -- set-up ----------------------------------------------------------------------------------
    def _road_lanes_in(self, allowed: frozenset[int] | None) -> list[int]:
        """The road lanes, or those of them in ``allowed`` (a confined vehicle's)."""
        return self._road_lanes if allowed is None else [k for k in self._road_lanes if k in allowed]

    def _spawn_slots(self, i: int | None = None) -> list[tuple[int, float]]:
        slots = []
        allowed = self._confined.get(i) if i is not None else None
        for lid in self._road_lanes_in(allowed):
            lane = self.town.lanes[lid]
            for s in np.arange(6.0, lane.length - 6.0, SPAWN_SPACING):
                slots.append((lid, float(s)))
        return slots

    def _spawn_background(self, indices: range | list[int]) -> None:
        slots = self._spawn_slots()
        order = self.rng.permutation(len(slots))
        chosen = set(indices)
        taken_arr = [self.pose[j].copy() for j in range(self.n) if j not in chosen]
        k = 0
        for i in indices:
            while True:
                if k >= len(order):
                    raise ValueError(f"{self.town.name} has no room for {self.n} vehicles")
                lid, s = slots[order[k]]
                k += 1
                if self._spawn_clear(lid, s, taken_arr):
                    break
            self._place(i, lid, s)
            taken_arr.append(self.pose[i].copy())

    def _spawn_clear(self, lane_id: int, s: float, taken: list[np.ndarray]) -> bool:
        """Free spawn spot: ``SPAWN_SPACING`` from vehicles heading the same way, 5 m from any."""
        lane = self.town.lanes[lane_id]
        xy, yaw = lane.position(s), float(lane.heading_at(s))
        for p in taken:
            d = float(np.hypot(*(xy - p[:2])))
            same_way = np.cos(yaw - p[2]) > 0.5
            if d < 5.0 or (same_way and d < SPAWN_SPACING):
                return False
        return True

    def _place(self, i: int, lane_id: int, s: float) -> None:
        lane = self.town.lanes[lane_id]
        route = self._random_route(RouteAnchor(lane_id, s), allowed=self._confined.get(i))
        self.routes.set(i, route)
        self.pose[i] = (*lane.position(s), float(lane.heading_at(s)))
        self.speed[i] = 0.0
        self.stopped_for[i] = 0.0

    def _random_route(
        self, start: RouteAnchor, min_length: float = 200.0, allowed: frozenset[int] | None = None
    ) -> Route:
        goals = self._road_lanes_in(allowed)
        for _ in range(20):
            goal_lane = int(self.rng.choice(goals))
            lane = self.town.lanes[goal_lane]
            goal = RouteAnchor(goal_lane, lane.length)
            try:
                lanes = plan_lanes(self.town, start, goal, allowed)
            except NoRouteError:
                continue
            route = build_route(self.town, lanes, start.s, None)
            if route.length >= min_length or _ == 19:
                return route
        raise NoRouteError(f"no random route from lane {start.lane}")

    # -- stepping --------------------------------------------------------------------------------
    def _front(self, i: int) -> np.ndarray:
        yaw = self.pose[i, 2]
        return self.pose[i, :2] + self.config.vehicle.length / 2 * np.array([np.cos(yaw), np.sin(yaw)])

    def vehicle_points(self) -> np.ndarray:
        """``(3N, 2)`` front, centre and rear points on every vehicle's centre line [m]."""
        fwd = np.stack([np.cos(self.pose[:, 2]), np.sin(self.pose[:, 2])], -1) * (
            self.config.vehicle.length / 2 - 0.3
        )
        xy = self.pose[:, :2]
        return np.concatenate([xy + fwd, xy, xy - fwd])

    def expert_inputs(self) -> ExpertInputs:
        ped_points, ped_owner = self.peds.obstacle_points()
        return ExpertInputs(
            self.pose,
            self.speed,
            self.vehicle_points(),
            ped_points,
            ped_owner,
            self.light_states,
            self._zone_pts,
            self._zone_dist,
            self._zone_id,
            len(self.town.yield_zones),
        )

    def step(self, ego_control: np.ndarray | None = None) -> list[Event]:
        """Advance one step. ``ego_control`` = (steer, throttle, brake) for vehicle 0; ``None``
        lets the expert drive the ego too. Returns this step's events."""
        cfg = self.config
        vp = cfg.vehicle
        rows = np.arange(int(self.has_ego and ego_control is not None), self.n)
        if rows.size:
            self.control[rows], self.expert_reason[rows], self.expert_leader[rows] = expert_controls(
                rows, self.expert_inputs(), self.routes, self.town.speed_limit, vp, cfg.expert
            )
        if self.has_ego and ego_control is not None:
            self.control[0] = np.asarray(ego_control, dtype=np.float64)
        self.pose[:], self.speed[:] = step_bicycle(self.pose, self.speed, self.control, DT, vp)
        self.t += DT
        self.step_count += 1
        self.light_states = self.lights.update(
            DT,
            self._light_demand(),
            self.peds.crossing_calls(len(self.light_states)),
            self._light_occupancy(),
        )
        self.peds.step(DT, self.light_states, self.vehicle_points())
        self.routes.update_progress(self.pose[:, :2])
        self.collisions.sync(self.pose, self.peds.xy)
        events = self.collisions.step(DT, self.step_count)
        if self.has_ego:
            events.extend(self._ego_events())
        self._maintain_background()
        self.events = events
        return events

    def _ego_events(self) -> list[Event]:
        out = []
        grid = self.town.grid
        corners = box_corners(self.pose[0], self.config.vehicle.length, self.config.vehicle.width)
        if (~grid.is_drivable(corners)).sum() >= 2 or not grid.is_drivable(self.pose[0, :2]):
            out.append(Event(EventType.OFF_ROAD, 0, step=self.step_count))
        # any part of the footprint on a lane that runs the other way (a corner over the centre line)
        heading = grid.heading(np.vstack([self.pose[0, :2], corners]))
        against = np.isfinite(heading) & (np.abs(wrap_angle(self.pose[0, 2] - heading)) > np.pi / 2)
        if against.any():
            out.append(Event(EventType.OPPOSITE_LANE, 0, step=self.step_count))
        front = self._front(0)
        prev = self.ego_prev_front
        self.ego_prev_front = front
        if prev is not None and self.town.light_groups:
            out.extend(self._red_light_events(prev, front))
        if self.ego_route is not None:
            goal = self.ego_route.xy[-1]
            # near the goal *and* near the route's end: a route may pass close to its goal earlier
            near_end = self.routes.remaining()[0] < 2 * self.config.goal_radius
            if near_end and np.linalg.norm(self.pose[0, :2] - goal) < self.config.goal_radius:
                out.append(Event(EventType.GOAL_REACHED, 0, step=self.step_count))
        return out

    def _red_light_events(self, prev: np.ndarray, front: np.ndarray) -> list[Event]:
        """The ego's front bumper crossed a stop line against a red light. The signal that applies
        is the one of the ego's route movement there; off the route, the approach's most
        permissive one."""
        groups = self.town.light_groups
        lines = self._stop_lines
        crossed = segments_intersect(prev[None], front[None], lines[:, 0], lines[:, 1])
        out = []
        k = int(np.floor(self.routes.progress[0]))
        near = self.routes.stop_group[0, max(k - 4, 0) : k + 4]
        route_groups = set(near[near >= 0].tolist())
        for line in np.nonzero(crossed)[0]:
            members = self._stop_line_groups[int(line)]
            if np.cos(self.pose[0, 2] - groups[members[0]].heading) <= 0.3:
                continue  # crossing it backwards or sideways
            mine = [g for g in members if g in route_groups]
            state = min(int(self.light_states[g]) for g in (mine or members))
            if state == LightState.RED:
                out.append(Event(EventType.RED_LIGHT, 0, (mine or members)[0], self.step_count))
        return out

    def _maintain_background(self) -> None:
        first = int(self.has_ego)
        if first >= self.n:
            return
        bg = slice(first, self.n)
        stuck = (self.speed < 0.1) & ~self._queued_for_light()
        self.stopped_for[bg] = np.where(stuck[bg], self.stopped_for[bg] + DT, 0.0)
        remaining = self.routes.remaining()
        for i in np.nonzero(remaining[bg] < EXTEND_BELOW)[0] + first:
            lane = int(self.routes.last_lane[i])
            try:
                start = RouteAnchor(lane, self.town.lanes[lane].length)
                route = self._random_route(start, 150.0, self._confined.get(int(i)))
            except NoRouteError:
                continue
            self.routes.extend(int(i), route)
        for i in np.nonzero(self.stopped_for[bg] > self.config.stuck_after)[0] + first:
            self.respawn(int(i))

    def _light_demand(self, reach: int = 40) -> np.ndarray:
        """``(G,)``: some vehicle's route reaches the group's stop line within ``reach`` metres."""
        r = self.routes
        return light_demand(r.stop_group, r.progress, r.size, reach, len(self.light_states))

    def _light_occupancy(self) -> np.ndarray:
        """``(G,)``: a vehicle is on one of the group's connectors (inside its junction)."""
        occupied = np.zeros(len(self.light_states), bool)
        k = np.minimum(np.floor(self.routes.progress).astype(np.int64), self.routes.size - 1)
        groups = self._lane_group[self.routes.lane[np.arange(self.n), k]]
        occupied[groups[groups >= 0]] = True
        return occupied

    def _queued_for_light(self) -> np.ndarray:
        """``(N,)``: the vehicle waits at a red light, or in a queue whose head does. Such waits
        are traffic, not deadlock; a queue that loops back on itself is deadlock."""
        return self.expert_reason[queue_heads(self.expert_leader)] == REASON_LIGHT

    def respawn(self, i: int) -> bool:
        """Move background vehicle ``i`` to a random free spot away from the ego, on a new random
        route (how deadlocks resolve, and how a collection drive visits the whole town). False
        when no spot is free."""
        slots = self._spawn_slots(i)
        for k in self.rng.permutation(len(slots)):
            lid, s = slots[k]
            xy = self.town.lanes[lid].position(s)
            clear = self._spawn_clear(lid, s, [p for j, p in enumerate(self.pose) if j != i])
            far = not self.has_ego or np.linalg.norm(self.pose[0, :2] - xy) > 40.0
            if clear and far:
                self._place(i, lid, s)
                # the bodies too: a query between steps (a LiDAR scan) sees the vehicle where it is
                self.collisions.moved(i, self.pose, self.peds.xy)
                self.respawns += 1
                return True
        return False

    def confine(self, i: int, lanes: frozenset[int]) -> None:
        """From now on background vehicle ``i`` drives only on ``lanes`` (a strongly connected set,
        so its routes can always go on); it is moved to a free spot on them at once."""
        self._confined[i] = lanes
        if not self.respawn(i):
            raise ValueError(f"no free spot on the {len(lanes)} lanes vehicle {i} is confined to")

    # -- queries ---------------------------------------------------------------------------------
    def identify(self, shape: pymunk.Shape) -> tuple[str, int]:
        """What a pymunk shape of this world is: ``("vehicle", i)``, ``("pedestrian", i)`` or
        ``("static", k)`` (buildings first, then light poles)."""
        return self.collisions.identify(shape)

    def route_commands(self) -> np.ndarray:
        """``(N,)`` int8: each vehicle's route command at its position (docs/design.md section 2)."""
        k = np.minimum(np.floor(self.routes.progress).astype(np.int64), self.routes.size - 1)
        return self.routes.command[np.arange(self.n), k]

    def ego_command(self) -> int:
        """The route command at the ego's position."""
        return int(self.route_commands()[0])

    def distance_to_goal(self) -> float:
        if self.ego_route is None:
            return float("nan")
        return float(np.linalg.norm(self.pose[0, :2] - self.ego_route.xy[-1]))
