"""The world: determinism, collision events of each kind, ray casts on the pymunk space, ego events."""

from __future__ import annotations

import math

import numpy as np
import pymunk
import pytest
from shapely.geometry import Point, Polygon
from worlds import RAY, _brute_force, _ray_world, _world

from lbw.geometry import box_corners
from lbw.sim.lights import LightState
from lbw.sim.planner import RouteAnchor, plan_route
from lbw.sim.town import JunctionKind, LaneKind, load_town
from lbw.sim.world import World
from lbw.sim.world_types import Event, EventType, WorldConfig

BRAKE = np.array([0.0, 0.0, 1.0])


def _types(events: list[Event]) -> set[EventType]:
    return {e.type for e in events}


def _convex(poly: np.ndarray) -> bool:
    p = Polygon(poly)
    return p.convex_hull.area - p.area < 1e-6


# -- determinism ---------------------------------------------------------------------------------


def _run(seed: int, steps: int = 200) -> tuple[list[np.ndarray], World]:
    w = World(WorldConfig(town="Town02", traffic="regular", seed=seed))
    out = []
    for _ in range(steps):
        w.step()
        out.append(np.concatenate([w.pose.ravel(), w.speed, w.peds.xy.ravel(), w.light_states.astype(float)]))
    return out, w


def test_determinism_same_seed_bit_identical() -> None:
    a, wa = _run(3)
    b, wb = _run(3)
    assert wa.n == 15 and wa.peds.count == 50
    for k, (x, y) in enumerate(zip(a, b, strict=True)):
        assert np.array_equal(x, y), f"diverged at step {k + 1}"
    assert np.array_equal(wa.pose, wb.pose)
    # traffic actually moved
    assert float(np.max(wa.speed)) > 1.0
    c, _ = _run(4)
    assert not np.array_equal(a[-1], c[-1])
    assert not np.array_equal(a[0], c[0])


# -- collisions ------------------------------------------------------------------------------------


def test_no_collisions_after_spawn() -> None:
    w = World(WorldConfig(town="Town02", traffic="regular", seed=1))
    for _ in range(5):
        events = w.step()
        assert not (_types(events) & {EventType.COLLISION_VEHICLE, EventType.COLLISION_STATIC}), events


@pytest.mark.parametrize("lateral, hit", [(1.9, True), (2.1, False)])
def test_vehicle_vehicle_collision(lateral: float, hit: bool) -> None:
    w = _world(vehicles=2)
    w.step()
    assert not w.events
    yaw = w.pose[0, 2]
    left = np.array([-math.sin(yaw), math.cos(yaw)])
    w.pose[1] = (*(w.pose[0, :2] + lateral * left), yaw)  # side by side, width 2.0
    w.speed[:] = 0.0
    events = w.step()
    got = {(e.type, e.agent, e.counterpart) for e in events}
    want = {(EventType.COLLISION_VEHICLE, 0, 1), (EventType.COLLISION_VEHICLE, 1, 0)}
    if hit:
        assert want <= got
        assert all(e.step == w.step_count for e in events)
    else:
        assert not got & want


def test_vehicle_vehicle_collision_nose_to_tail() -> None:
    w = _world(vehicles=2)
    yaw = w.pose[0, 2]
    fwd = np.array([math.cos(yaw), math.sin(yaw)])
    w.pose[1] = (*(w.pose[0, :2] + 4.0 * fwd), yaw)  # length 4.5: 0.5 m overlap
    w.speed[:] = 0.0
    events = w.step()
    assert (EventType.COLLISION_VEHICLE, 0, 1) in {(e.type, e.agent, e.counterpart) for e in events}


def test_vehicle_building_collision() -> None:
    w = _world(vehicles=1)
    k = next(i for i, b in enumerate(w.town.buildings) if _convex(b) and Polygon(b).area > 100)
    centre = np.array(Polygon(w.town.buildings[k]).centroid.coords[0])
    w.pose[0] = (*centre, 0.3)
    w.speed[:] = 0.0
    events = w.step()
    assert (EventType.COLLISION_STATIC, 0, k) in {(e.type, e.agent, e.counterpart) for e in events}


def test_a_contact_is_one_event_however_long_and_whatever_pieces_it_touches() -> None:
    """Standing in a building for 20 steps is one collision; leaving it and coming back is a
    second. A concave building is several convex pymunk pieces: sliding from one piece to the
    next while still inside is the same contact."""
    w = _world(vehicles=1)
    k = next(i for i, b in enumerate(w.town.buildings) if not _convex(b) and Polygon(b).area > 200)
    poly = Polygon(w.town.buildings[k])
    inside = [np.array(p.coords[0]) for p in (poly.representative_point(), poly.centroid) if poly.contains(p)]
    start = w.pose[0].copy()

    def hits() -> int:
        return sum(e.type == EventType.COLLISION_STATIC and e.agent == 0 for e in w.step(BRAKE))

    w.pose[0] = (*inside[0], 0.0)
    total = hits()
    minx, miny, maxx, maxy = poly.bounds
    # walk the car across the whole building, in contact all the way
    for x in np.linspace(minx, maxx, 40):
        for y in (miny + 0.3 * (maxy - miny), miny + 0.7 * (maxy - miny)):
            if poly.buffer(-0.5).contains(Point(x, y)):
                w.pose[0] = (x, y, 0.0)
                total += hits()
    assert total == 1
    w.pose[0] = start
    assert hits() == 0
    w.pose[0] = (*inside[0], 0.0)
    assert hits() == 1


def test_vehicle_light_pole_collision() -> None:
    w = _world(vehicles=1)
    g = w.town.light_groups[0]
    w.pose[0] = (*g.position, g.heading)
    w.speed[:] = 0.0
    events = w.step()
    want = (EventType.COLLISION_STATIC, 0, len(w.town.buildings) + g.id)
    assert want in {(e.type, e.agent, e.counterpart) for e in events}


def test_vehicle_pedestrian_collision() -> None:
    w = _world(vehicles=1, peds=1)
    w.step()
    assert EventType.COLLISION_PEDESTRIAN not in _types(w.events)
    # pedestrians are re-placed from their sidewalk state every step: move the vehicle onto them
    w.pose[0] = (*w.peds.xy[0], w.peds.yaw[0])
    w.speed[:] = 0.0
    events = w.step()
    assert (EventType.COLLISION_PEDESTRIAN, 0, 0) in {(e.type, e.agent, e.counterpart) for e in events}


def _corner_lane(town):
    """Outer lane of Town02's corner C00 (the lane nearest building 0)."""
    junction = town.junctions["C00"]
    assert junction.kind == JunctionKind.CORNER
    conns = [lane for lane in town.lanes if lane.kind == LaneKind.CONNECTOR and lane.junction == "C00"]
    b0 = Polygon(town.buildings[0])
    return min(conns, key=lambda lane: b0.distance(Point(*lane.position(lane.length / 2))))


def test_no_static_collision_on_the_road_at_a_corner() -> None:
    w = _world(vehicles=1)
    town = w.town
    lane = _corner_lane(town)
    s = lane.length / 2
    pose = np.array([*lane.position(s, -0.6), float(lane.heading_at(s))])  # 0.6 m wide of the centre line
    corners = box_corners(pose, w.config.vehicle.length, w.config.vehicle.width)
    assert town.grid.is_drivable(corners).all() and town.grid.is_drivable(pose[:2])  # fully on the road
    box = Polygon(corners)
    assert all(box.distance(Polygon(b)) > 0.5 for b in town.buildings)  # touching no building
    w.pose[0] = pose
    w.speed[:] = 0.0
    events = w.step()
    assert EventType.COLLISION_STATIC not in _types(events), events


# -- ray casting -----------------------------------------------------------------------------------


def _pymunk_rays(
    w: World, origin: np.ndarray, dirs: np.ndarray, skip_vehicle: int
) -> tuple[np.ndarray, list]:
    """segment_query_first for every ray; the casting vehicle's own box is put in a shape group the
    query filter shares (a ray starting inside a shape reports it at alpha 0)."""
    own = next(s for s, (kind, i) in w.collisions.shape_owner.items() if kind == 1 and i == skip_vehicle)
    saved = own.filter
    own.filter = pymunk.ShapeFilter(group=7, categories=saved.categories, mask=saved.mask)
    try:
        out, shapes = np.full(len(dirs), np.inf), []
        for k, d in enumerate(dirs):
            end = origin + RAY * d
            hit = w.space.segment_query_first(tuple(origin), tuple(end), 0.0, pymunk.ShapeFilter(group=7))
            if hit is not None:
                out[k] = hit.alpha * RAY
            shapes.append(None if hit is None else w.collisions.shape_owner[hit.shape])
        return out, shapes
    finally:
        own.filter = saved


def _check_rays(w: World) -> tuple[np.ndarray, list]:
    origin = w.pose[0, :2].copy()
    angles = np.radians(np.arange(360.0)) + 0.001
    dirs = np.stack([np.cos(angles), np.sin(angles)], -1)
    got, shapes = _pymunk_rays(w, origin, dirs, 0)
    want = _brute_force(w, origin, dirs, 0)
    np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
    fin = np.isfinite(want)
    err = np.abs(got[fin] - want[fin])
    assert err.max(initial=0.0) < 1e-6, (np.degrees(angles[fin][np.argmax(err)]), err.max())
    return got, shapes


def test_ray_casts_match_brute_force() -> None:
    w = _ray_world()
    got, shapes = _check_rays(w)
    kinds = [s for s in shapes if s is not None]
    assert sum(1 for s in kinds if s == (1, 1)) >= 5  # the car ahead (kinematic)
    assert sum(1 for s in kinds if s == (1, 2)) >= 5  # the car beside, at an angle
    assert sum(1 for s in kinds if s[0] == 3) >= 20  # buildings
    assert np.isinf(got).sum() >= 10  # open road ahead / behind
    # the car ahead: straight-ahead ray hits its rear at 10 - length / 2
    ahead = int(
        np.argmin(
            np.abs(((np.radians(np.arange(360.0)) + 0.001) - w.pose[0, 2] + np.pi) % (2 * np.pi) - np.pi)
        )
    )
    assert got[ahead] == pytest.approx(float(np.linalg.norm(w.pose[1, :2] - w.pose[0, :2])) - 2.25, abs=0.05)


def test_ray_casts_follow_moved_vehicles() -> None:
    w = _ray_world()
    _check_rays(w)
    # move the car ahead sideways, then again after a step: the space follows the poses
    lane_yaw = w.pose[0, 2]
    w.pose[1, :2] += 1.0 * np.array([-math.sin(lane_yaw), math.cos(lane_yaw)])
    w.speed[:] = 0.0
    w.step()
    _check_rays(w)


def test_ray_casts_match_brute_force_near_concave_building() -> None:
    town = load_town("Town02")
    lane = _corner_lane(town)
    w = _ray_world(lane.id, lane.length / 2)
    _check_rays(w)


# -- ego events ------------------------------------------------------------------------------------


def _corner_route(town):
    """A road lane leading into Town02's corner C00, and its exit lane."""
    conn = next(lane for lane in town.lanes if lane.kind == LaneKind.CONNECTOR and lane.junction == "C00")
    (before,), (after,) = conn.predecessors, conn.successors
    return before, after


def test_off_road_when_driving_straight_through_a_corner() -> None:
    town = load_town("Town02")
    before, after = _corner_route(town)
    lane = town.lanes[before]
    route = plan_route(town, RouteAnchor(before, lane.length - 25.0), RouteAnchor(after, 20.0))
    w = World(WorldConfig(town="Town02", traffic="empty"), ego_route=route)
    assert w.n == 1 and w.has_ego and w.peds.count == 0
    off_at = None
    for k in range(120):
        events = w.step(np.array([0.0, 0.6, 0.0]))
        if EventType.OFF_ROAD in _types(events):
            off_at = k
            break
    assert off_at is not None
    # not before passing the end of the lane: the ego was on the road until the corner
    assert off_at > 10
    assert (
        float(
            np.dot(
                w.pose[0, :2] - lane.points[-1],
                [math.cos(lane.heading_at(lane.length)), math.sin(lane.heading_at(lane.length))],
            )
        )
        > 0
    )
    assert not town.grid.is_drivable(box_corners(w.pose[0], 4.5, 2.0)).all()


def test_opposite_lane_event() -> None:
    town = load_town("Town02")
    lane = max(town.road_lanes(), key=lambda lane: lane.length)
    route = plan_route(town, RouteAnchor(lane.id, 10.0), RouteAnchor(lane.id, 40.0))
    w = World(WorldConfig(town="Town02", traffic="empty"), ego_route=route)
    events = w.step(BRAKE)
    assert not (_types(events) & {EventType.OPPOSITE_LANE, EventType.OFF_ROAD})
    # onto the other direction's lane, facing against its traffic
    w.pose[0] = (*lane.position(20.0, lane.width), float(lane.heading_at(20.0)))
    events = w.step(BRAKE)
    assert EventType.OPPOSITE_LANE in _types(events)
    assert EventType.OFF_ROAD not in _types(events)


def test_opposite_lane_counts_the_footprint_not_the_centre() -> None:
    """The car's centre in its own lane but its left side 0.4 m over the centre line: on the
    opposite lane (the centre alone would not tell)."""
    town = load_town("Town02")
    lane = max(town.road_lanes(), key=lambda lane: lane.length)
    route = plan_route(town, RouteAnchor(lane.id, 10.0), RouteAnchor(lane.id, 40.0))
    w = World(WorldConfig(town="Town02", traffic="empty"), ego_route=route)
    half_width = w.config.vehicle.width / 2
    inside = lane.width / 2 - half_width - 0.2  # [m] to the left: the side 0.2 m inside the lane
    over = lane.width / 2 - half_width + 0.4  # the side 0.4 m over the centre line
    for offset, expected in ((inside, False), (over, True)):
        w.pose[0] = (*lane.position(20.0, offset), float(lane.heading_at(20.0)))
        assert town.grid.heading(w.pose[0, :2]) == pytest.approx(float(lane.heading_at(20.0)))
        assert (EventType.OPPOSITE_LANE in _types(w.step(BRAKE))) == expected, offset


def _signal_route(town):
    conn = next(
        lane
        for lane in town.lanes
        if lane.kind == LaneKind.CONNECTOR and town.junctions[lane.junction].kind == JunctionKind.SIGNALIZED
    )
    (before,), (after,) = conn.predecessors, conn.successors
    lane = town.lanes[before]
    # centre 3 m before the stop line: the front bumper is 0.75 m before it
    return plan_route(
        town, RouteAnchor(before, lane.length - 3.0), RouteAnchor(after, 10.0)
    ), conn.light_group


def _forced(states: np.ndarray, members: list[int], group: int, state: LightState) -> np.ndarray:
    states[members] = LightState.RED
    states[group] = state
    return states


@pytest.mark.parametrize("state", [LightState.RED, LightState.GREEN])
def test_red_light_event(state: LightState) -> None:
    town = load_town("Town02")
    route, group = _signal_route(town)
    w = World(WorldConfig(town="Town02", traffic="empty"), ego_route=route)
    # force the ego's signal (the lights are actuated): every group of its junction red, or ours green
    junction = town.light_groups[group].junction
    members = [g.id for g in town.light_groups if g.junction == junction]
    w.lights.update = lambda dt, demand, calls, occupied=None: _forced(
        w.lights.states(), members, group, state
    )  # type: ignore[method-assign]
    w.speed[0] = 10.0
    events = w.step(np.array([0.0, 0.0, 0.0]))  # 1 m on: the front crosses the stop line
    red = [e for e in events if e.type == EventType.RED_LIGHT]
    if state == LightState.RED:
        assert [(e.agent, e.counterpart) for e in red] == [(0, group)]
    else:
        assert red == []


def test_expert_reaches_the_goal() -> None:
    town = load_town("Town02")
    # ~80 m: along a road lane, through a junction, onto the next road
    start = max(town.road_lanes(), key=lambda lane: lane.length)
    conn = town.lanes[start.successors[0]]
    after = town.lanes[conn.successors[0]]
    s0 = max(0.0, start.length - 50.0)
    goal_s = min(after.length, 80.0 - (start.length - s0) - conn.length)
    route = plan_route(town, RouteAnchor(start.id, s0), RouteAnchor(after.id, goal_s))
    assert 60.0 < route.length < 100.0
    w = World(WorldConfig(town="Town02", traffic="empty"), ego_route=route)
    reached = None
    seen: set[EventType] = set()
    for k in range(600):
        events = w.step()
        seen |= _types(events)
        if EventType.GOAL_REACHED in _types(events):
            reached = k
            break
    assert reached is not None, (w.distance_to_goal(), w.pose[0], w.speed[0])
    assert w.distance_to_goal() < w.config.goal_radius
    assert not seen & {
        EventType.OFF_ROAD,
        EventType.OPPOSITE_LANE,
        EventType.RED_LIGHT,
        EventType.COLLISION_STATIC,
        EventType.COLLISION_VEHICLE,
        EventType.COLLISION_PEDESTRIAN,
    }, seen


# -- documented contracts ----------------------------------------------------------------------------


def test_control_array_is_live() -> None:
    w = World(WorldConfig(town="Town02", traffic="regular", seed=3))
    control = w.control
    w.step()
    assert control is w.control and np.abs(control).sum() > 0


def test_pose_and_speed_arrays_are_live() -> None:
    w = World(WorldConfig(town="Town02", traffic="regular", seed=3))
    pose, speed = w.pose, w.speed
    for _ in range(20):
        w.step()
    assert np.array_equal(pose, w.pose) and np.array_equal(speed, w.speed)


def test_traffic_of_unlisted_small_town_is_scaled_down() -> None:
    from lbw.sim.town_builder import build_town
    from lbw.sim.town_spec import parse_town

    spec = parse_town(
        {
            "format": "lbw-town",
            "version": 1,
            "name": "Tees",
            "bounds": [-20, -20, 140, 140],
            "nodes": [
                {"id": k, "xy": xy}
                for k, xy in {
                    "A": [0, 0],
                    "N": [60, 0],
                    "B": [120, 0],
                    "C": [120, 120],
                    "D": [0, 120],
                    "M": [60, 60],
                }.items()
            ],
            "roads": [{"from": a, "to": b} for a, b in ["AN", "NB", "BC", "CD", "DA", "NM", "MC", "MD"]],
        }
    )
    town = build_town(spec)
    big = load_town("Town01")
    area = lambda b: (b[2] - b[0]) * (b[3] - b[1])  # noqa: E731
    assert area(town.bounds) < 0.2 * area(big.bounds)
    w = World(WorldConfig(town="Tees", traffic="regular"), town=town)
    w_big = World(WorldConfig(town="Town01", traffic="regular"))
    assert w.n < w_big.n and w.peds.count < w_big.peds.count


def test_a_respawned_vehicle_is_where_queries_look_before_the_next_step() -> None:
    """World.respawn moved the pose but not the pymunk body: a LiDAR scan between steps saw the
    vehicle at its old spot."""
    import pymunk

    w = World(WorldConfig(town="Town02", traffic="regular", seed=3))
    w.step()
    old = w.pose[3, :2].copy()
    assert w.respawn(3)
    new = w.pose[3, :2]
    assert np.linalg.norm(new - old) > 1.0
    everything = pymunk.ShapeFilter(categories=0b001, mask=pymunk.ShapeFilter.ALL_MASKS())
    hit = w.space.point_query_nearest((float(new[0]), float(new[1])), 0.0, everything)
    assert hit is not None and w.identify(hit.shape) == ("vehicle", 3)
    stale = w.space.point_query_nearest((float(old[0]), float(old[1])), 0.0, everything)
    assert stale is None or w.identify(stale.shape) != ("vehicle", 3)
