"""The world: town + vehicles + pedestrians + lights, stepped at dt = 0.1 s.

Vehicle 0 is the ego when the world has one (``ego_route`` given); it is driven by the caller's
controls or, without them, by the expert. Every other vehicle is background traffic driven by the
expert on random routes that grow as it drives. Collision detection uses a pymunk space of sensor
shapes (vehicles, pedestrians, buildings, light poles) with the default bounding-box tree, which is
exact for queries on kinematic shapes (``use_spatial_hash`` missed them).
"""

from __future__ import annotations

import enum
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
import pymunk
import pymunk.batch as pmb
import shapely

from lbw.geometry import box_corners, segments_intersect, wrap_angle
from lbw.sim._expert_kernel import LIGHT as REASON_LIGHT
from lbw.sim._expert_kernel import light_demand, queue_heads
from lbw.sim.expert import ExpertConfig, ExpertInputs, expert_controls
from lbw.sim.lights import LightConfig, LightState, TrafficLights
from lbw.sim.pedestrians import PedestrianConfig, Pedestrians
from lbw.sim.planner import NoRouteError, Route, RouteAnchor, build_route, plan_lanes
from lbw.sim.routes_table import CAPACITY, RouteTable
from lbw.sim.town import LaneKind, Town, load_town
from lbw.sim.vehicles import VehicleParams, step_bicycle

DT = 0.1  # [s] world step


class Traffic(enum.StrEnum):
    EMPTY = "empty"
    REGULAR = "regular"
    DENSE = "dense"


# (vehicles, pedestrians) besides the ego, as NoCrash (PROTOCOL.md)
TRAFFIC_COUNTS: dict[str, dict[Traffic, tuple[int, int]]] = {
    "Town01": {Traffic.EMPTY: (0, 0), Traffic.REGULAR: (20, 50), Traffic.DENSE: (100, 250)},
    "Town02": {Traffic.EMPTY: (0, 0), Traffic.REGULAR: (15, 50), Traffic.DENSE: (70, 150)},
    "Town03": {Traffic.EMPTY: (0, 0), Traffic.REGULAR: (30, 80), Traffic.DENSE: (120, 250)},
}


def traffic_counts(town: Town, traffic: Traffic | str) -> tuple[int, int]:
    """Background (vehicles, pedestrians) for a town and traffic condition; towns without an entry
    get Town01's counts scaled by their total road-lane length."""
    traffic = Traffic(traffic)
    if town.name in TRAFFIC_COUNTS:
        return TRAFFIC_COUNTS[town.name][traffic]
    vehicles, pedestrians = TRAFFIC_COUNTS["Town01"][traffic]

    def lane_length(t: Town) -> float:
        return sum(lane.length for lane in t.road_lanes())

    scale = lane_length(town) / lane_length(load_town("Town01"))
    return int(round(vehicles * scale)), int(round(pedestrians * scale))


def convex_pieces(polygon: np.ndarray) -> list[np.ndarray]:
    """The polygon itself when convex, else its constrained Delaunay triangles."""
    poly = shapely.Polygon(polygon)
    if poly.convex_hull.area - poly.area < 1e-6 * max(poly.area, 1.0):
        return [polygon]
    tris = shapely.constrained_delaunay_triangles(poly)
    return [np.asarray(t.exterior.coords)[:-1] for t in tris.geoms if t.area > 1e-9]


class EventType(enum.StrEnum):
    COLLISION_VEHICLE = "collision_vehicle"
    COLLISION_PEDESTRIAN = "collision_pedestrian"
    COLLISION_STATIC = "collision_static"
    OFF_ROAD = "off_road"
    OPPOSITE_LANE = "opposite_lane"
    RED_LIGHT = "red_light"
    GOAL_REACHED = "goal_reached"


COLLISIONS = frozenset(
    {EventType.COLLISION_VEHICLE, EventType.COLLISION_PEDESTRIAN, EventType.COLLISION_STATIC}
)


@dataclass(frozen=True)
class Event:
    type: EventType
    agent: int  # vehicle index
    counterpart: int = -1  # other vehicle / pedestrian index / building index, -1 if none
    step: int = 0


@dataclass(frozen=True)
class WorldConfig:
    town: str = "Town01"
    traffic: Traffic = Traffic.REGULAR
    seed: int = 0
    num_vehicles: int | None = None  # override the traffic table
    num_pedestrians: int | None = None
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    lights: LightConfig = field(default_factory=LightConfig)
    pedestrians: PedestrianConfig = field(default_factory=PedestrianConfig)
    stuck_after: float = 30.0  # [s] stopped this long, not queued for a red: a background vehicle respawns
    goal_radius: float = 5.0  # [m]


CT_VEHICLE, CT_PEDESTRIAN, CT_STATIC = 1, 2, 3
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
        self._build_space(vp)
        # one stop line per approach, shared by its movement signals
        self._stop_line_groups = self.town.approach_signals()
        self._stop_lines = np.array(
            [self.town.light_groups[m[0]].stop_line for m in self._stop_line_groups]
        ).reshape(-1, 2, 2)
        self.events: list[Event] = []
        self._pending: list[Event] = []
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

    def _build_space(self, vp: VehicleParams) -> None:
        space = pymunk.Space()  # default bounding-box tree (exact for kinematic shapes)
        self.space = space
        self._touching: Counter[tuple[int, int, int, int]] = Counter()  # touching shape pairs per contact
        self._bodies: list[pymunk.Body] = []
        self._shape_owner: dict[pymunk.Shape, tuple[int, int]] = {}
        for i in range(self.n):
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            shape: pymunk.Shape = pymunk.Poly.create_box(body, (vp.length, vp.width))
            shape.sensor = True
            shape.collision_type = CT_VEHICLE
            # a group of its own: a sensor on vehicle i queries with group i + 1 to skip its own box
            shape.filter = pymunk.ShapeFilter(group=i + 1, categories=0b001, mask=0b111)
            space.add(body, shape)
            self._bodies.append(body)
            self._shape_owner[shape] = (CT_VEHICLE, i)
        for i in range(self.peds.count):
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            shape = pymunk.Circle(body, self.config.pedestrians.radius)
            shape.sensor = True
            shape.collision_type = CT_PEDESTRIAN
            shape.filter = pymunk.ShapeFilter(categories=0b010, mask=0b001)  # pedestrians hit vehicles only
            space.add(body, shape)
            self._bodies.append(body)
            self._shape_owner[shape] = (CT_PEDESTRIAN, i)
        for k, poly in enumerate(self.town.buildings):
            for piece in convex_pieces(poly):  # pymunk.Poly would take a concave outline's hull
                shape = pymunk.Poly(space.static_body, [tuple(p) for p in piece])
                shape.sensor = True
                shape.collision_type = CT_STATIC
                shape.filter = pymunk.ShapeFilter(categories=0b100, mask=0b001)
                space.add(shape)
                self._shape_owner[shape] = (CT_STATIC, k)
        for g in self.town.light_groups:
            shape = pymunk.Circle(space.static_body, 0.3, tuple(g.position))
            shape.sensor = True
            shape.collision_type = CT_STATIC
            shape.filter = pymunk.ShapeFilter(categories=0b100, mask=0b001)
            space.add(shape)
            self._shape_owner[shape] = (CT_STATIC, len(self.town.buildings) + g.id)
        space.on_collision(CT_VEHICLE, None, begin=self._on_contact, separate=self._on_separate)
        # body order as the batch API iterates it
        buf = pmb.Buffer()
        pmb.get_space_bodies(space, pmb.BodyFields.BODY_ID, buf)
        ids = np.frombuffer(buf.int_buf(), dtype=np.int64)
        by_id = {b.id: k for k, b in enumerate(self._bodies)}
        # the static body is iterated too: it reads the all-zero last row of the sync buffer
        self._batch_order = np.array([by_id.get(int(x), -1) for x in ids], dtype=np.int64)
        fields = pmb.get_body_layout(pmb.BodyFields.POSITION | pmb.BodyFields.ANGLE).fields
        pos_at, ang_at = fields[pmb.BodyFields.POSITION][0], fields[pmb.BodyFields.ANGLE][0]
        self._batch_columns = np.empty(3, np.int64)
        self._batch_columns[[pos_at, pos_at + 1, ang_at]] = [0, 1, 2]  # record column -> x, y, yaw
        self._sync_space()

    def _contact_pair(self, arbiter: pymunk.Arbiter) -> tuple[int, int, int, int]:
        """(vehicle, its index, other's type, other's index) of a touching pair of shapes."""
        a, b = arbiter.shapes
        ta, ia = self._shape_owner[a]
        tb, ib = self._shape_owner[b]
        if ta != CT_VEHICLE:
            (ta, ia), (tb, ib) = (tb, ib), (ta, ia)
        return ta, ia, tb, ib

    def _on_contact(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        """A collision event per contact: when a vehicle starts touching something it touched
        with none of its shapes (a building is several convex pieces) the step before."""
        pair = self._contact_pair(arbiter)
        self._touching[pair] += 1
        if self._touching[pair] > 1:
            return
        _, ia, tb, ib = pair
        kind = {
            CT_VEHICLE: EventType.COLLISION_VEHICLE,
            CT_PEDESTRIAN: EventType.COLLISION_PEDESTRIAN,
            CT_STATIC: EventType.COLLISION_STATIC,
        }[tb]
        self._pending.append(Event(kind, ia, ib, self.step_count))
        if tb == CT_VEHICLE:
            self._pending.append(Event(kind, ib, ia, self.step_count))

    def _on_separate(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        pair = self._contact_pair(arbiter)
        self._touching[pair] -= 1
        if self._touching[pair] <= 0:
            del self._touching[pair]

    def _sync_space(self) -> None:
        np_ = self.peds.count
        data = np.zeros((self.n + np_ + 1, 3))
        data[: self.n] = self.pose
        if np_:
            data[self.n : self.n + np_, :2] = self.peds.xy
        buf = pmb.Buffer()
        buf.set_float_buf(np.ascontiguousarray(data[self._batch_order][:, self._batch_columns]).reshape(-1))
        pmb.set_space_bodies(self.space, pmb.BodyFields.POSITION | pmb.BodyFields.ANGLE, buf)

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
        self._sync_space()
        self._pending = []
        self.space.step(DT)
        events = sorted(set(self._pending), key=lambda e: (e.agent, e.type, e.counterpart))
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
        kind, index = self._shape_owner[shape]
        return {CT_VEHICLE: "vehicle", CT_PEDESTRIAN: "pedestrian", CT_STATIC: "static"}[kind], index

    def route_commands(self) -> np.ndarray:
        """``(N,)`` int8: each vehicle's route command at its position (DESIGN.md commands)."""
        k = np.minimum(np.floor(self.routes.progress).astype(np.int64), self.routes.size - 1)
        return self.routes.command[np.arange(self.n), k]

    def ego_command(self) -> int:
        """The route command at the ego's position."""
        return int(self.route_commands()[0])

    def distance_to_goal(self) -> float:
        if self.ego_route is None:
            return float("nan")
        return float(np.linalg.norm(self.pose[0, :2] - self.ego_route.xy[-1]))
