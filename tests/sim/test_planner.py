"""Route planning: A* over lanes, dense routes, high-level commands and stop lines."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lbw.sim.planner import (
    COMMAND_LEAD,
    ROUTE_SPACING,
    Route,
    RouteAnchor,
    anchor_at,
    build_route,
    plan_lanes,
    plan_route,
)
from lbw.sim.town import JunctionKind, LaneKind, Movement, load_town

LEAD = int(round(COMMAND_LEAD / ROUTE_SPACING))


@pytest.fixture(scope="module")
def town01():
    return load_town("Town01")


def _signalized_connectors(town, movement: Movement | None = None):
    out = []
    for lane in town.lanes:
        if lane.kind != LaneKind.CONNECTOR or town.junctions[lane.junction].kind != JunctionKind.SIGNALIZED:
            continue
        if movement is None or lane.movement == movement:
            out.append(lane)
    return out


def _through(town, conn, goal_s: float = 20.0) -> tuple[Route, int, int]:
    """Route from the start of the connector's approach lane to ``goal_s`` on its exit lane."""
    (pred,), (succ,) = conn.predecessors, conn.successors
    route = plan_route(town, RouteAnchor(pred, 0.0), RouteAnchor(succ, min(goal_s, town.lanes[succ].length)))
    return route, pred, succ


@pytest.mark.parametrize("movement", [Movement.LEFT, Movement.RIGHT, Movement.STRAIGHT])
def test_command_on_known_turn(town01, movement: Movement) -> None:
    conn = next(
        c
        for c in _signalized_connectors(town01, movement)
        if town01.lanes[c.predecessors[0]].length > 3 * COMMAND_LEAD
    )
    route, pred, succ = _through(town01, conn)
    assert route.lanes == [pred, conn.id, succ]
    at_conn = route.lane == conn.id
    assert at_conn.sum() >= 3
    assert np.all(route.command[at_conn] == movement)
    assert np.all(route.junction == at_conn)
    j0 = int(np.argmax(at_conn))
    j1 = int(len(at_conn) - np.argmax(at_conn[::-1]))  # first point after the connector
    first = int(np.argmax(route.command != Movement.FOLLOW))
    # the command switches on COMMAND_LEAD before the junction ...
    assert j0 - first == LEAD
    lead_m = float(np.linalg.norm(np.diff(route.xy[first : j0 + 1], axis=0), axis=1).sum())
    assert lead_m == pytest.approx(COMMAND_LEAD, abs=ROUTE_SPACING)
    end_of_lane = town01.lanes[pred].points[-1]
    assert float(np.linalg.norm(route.xy[first] - end_of_lane)) == pytest.approx(
        COMMAND_LEAD, abs=1.5 * ROUTE_SPACING
    )
    assert np.all(route.command[first:j1] == movement)
    # ... and is FOLLOW well before and after it
    assert np.all(route.command[:first] == Movement.FOLLOW)
    assert first > 10
    assert np.all(route.command[j1:] == Movement.FOLLOW)
    # the turn's geometry agrees with the command
    dh = math.degrees(
        float((route.yaw[min(j1 + 2, len(route) - 1)] - route.yaw[j0 - 2] + np.pi) % (2 * np.pi) - np.pi)
    )
    if movement == Movement.LEFT:
        assert dh > 30
    elif movement == Movement.RIGHT:
        assert dh < -30
    else:
        assert abs(dh) < 30


def test_stop_group_marks_the_stop_line(town01) -> None:
    conn = _signalized_connectors(town01, Movement.STRAIGHT)[0]
    route, pred, _ = _through(town01, conn)
    assert conn.light_group >= 0  # the signal of this movement, at the approach's stop line
    group = town01.light_groups[conn.light_group]
    assert group.movement == Movement.STRAIGHT and conn.id in group.connectors
    marked = np.nonzero(route.stop_group >= 0)[0]
    assert len(marked) == 1
    k = int(marked[0])
    assert route.stop_group[k] == conn.light_group
    assert not route.junction[k] and route.junction[k + 1]
    # the marked point is on the stop line (within a route step)
    a, b = group.stop_line
    ab = b - a
    t = np.clip(np.dot(route.xy[k] - a, ab) / np.dot(ab, ab), 0, 1)
    assert float(np.linalg.norm(route.xy[k] - (a + t * ab))) < ROUTE_SPACING
    assert np.all(route.yield_zone == -1)


@pytest.mark.parametrize("name", ["Town01", "Town02", "Town03"])
def test_command_matches_connector_movement_everywhere(name: str) -> None:
    town = load_town(name)
    conns = _signalized_connectors(town)
    assert conns
    for conn in conns:
        route, pred, _ = _through(town, conn, goal_s=12.0)
        assert conn.id in route.lanes
        at = route.lane == conn.id
        assert set(route.command[at].tolist()) == {int(conn.movement)}, conn.id
        j0 = int(np.argmax(route.junction))
        assert route.stop_group[j0 - 1] == conn.light_group
        if j0 >= LEAD:
            assert route.command[j0 - LEAD] == conn.movement and np.all(route.command[: j0 - LEAD] == 0)


def test_corners_give_follow(town01) -> None:
    corner_conns = [
        lane
        for lane in town01.lanes
        if lane.kind == LaneKind.CONNECTOR and town01.junctions[lane.junction].kind == JunctionKind.CORNER
    ]
    assert corner_conns
    for conn in corner_conns:
        route, _, _ = _through(town01, conn)
        assert np.all(route.command == Movement.FOLLOW)
        assert np.all(route.stop_group == -1)
        assert route.junction[route.lane == conn.id].all()


def test_two_junctions_in_a_row(town01) -> None:
    pairs = [
        (conn, town01.lanes[n])
        for conn in _signalized_connectors(town01, Movement.LEFT)
        for n in town01.lanes[conn.successors[0]].successors
        if town01.lanes[n].movement == Movement.RIGHT
    ]
    assert pairs
    conn, nxt = pairs[0]
    lanes = [conn.predecessors[0], conn.id, conn.successors[0], nxt.id, nxt.successors[0]]
    route = build_route(town01, lanes, 0.0, 10.0)
    cmd = route.command
    runs = [int(cmd[0])] + [int(b) for a, b in zip(cmd, cmd[1:], strict=False) if b != a]
    assert [r for r in runs if r != Movement.FOLLOW] == [Movement.LEFT, Movement.RIGHT]
    assert (route.stop_group >= 0).sum() == 2


def test_roundabout_route_yields_without_light() -> None:
    town = load_town("Town03")
    rb = next(j for j in town.junctions.values() if j.kind == JunctionKind.ROUNDABOUT)
    entry = next(
        lane
        for lane in town.lanes
        if lane.kind == LaneKind.CONNECTOR and lane.junction == rb.id and lane.yield_zone >= 0
    )
    (approach,) = entry.predecessors
    exits = [
        lane
        for lane in town.lanes
        if lane.kind == LaneKind.ROAD
        and any(
            town.lanes[p].kind == LaneKind.CONNECTOR and town.lanes[p].junction == rb.id
            for p in lane.predecessors
        )
        and lane.road != town.lanes[approach].road
    ]
    route = plan_route(town, RouteAnchor(approach, 0.0), RouteAnchor(exits[0].id, 10.0))
    k = int(np.argmax(route.junction))
    assert route.yield_zone[k - 1] == entry.yield_zone
    assert np.all(route.stop_group == -1)
    assert any(town.lanes[lid].kind == LaneKind.RING for lid in route.lanes)
    cmd = set(route.command[route.junction].tolist())
    assert len(cmd) == 1 and cmd != {Movement.FOLLOW}


def test_route_geometry(town01) -> None:
    road = town01.road_lanes()
    start, goal = road[0], road[len(road) // 2]
    route = plan_route(town01, RouteAnchor(start.id, 5.0), RouteAnchor(goal.id, goal.length / 2))
    n = len(route)
    for arr in (
        route.yaw,
        route.curvature,
        route.lane,
        route.command,
        route.stop_group,
        route.yield_zone,
        route.junction,
    ):
        assert arr.shape[0] == n
    steps = np.linalg.norm(np.diff(route.xy, axis=0), axis=1)
    assert np.all(steps <= ROUTE_SPACING + 1e-9) and np.all(steps > 0.9 * ROUTE_SPACING)
    np.testing.assert_allclose(route.xy[0], start.position(5.0), atol=1e-9)
    assert np.linalg.norm(route.xy[-1] - goal.position(goal.length / 2)) < ROUTE_SPACING
    assert route.length == pytest.approx((n - 1) * ROUTE_SPACING)
    # consecutive lanes are linked, and route points follow the lane order
    for a, b in zip(route.lanes, route.lanes[1:], strict=False):
        assert b in town01.lanes[a].successors
    order = {lid: k for k, lid in enumerate(route.lanes)}
    assert np.all(np.diff([order[int(x)] for x in route.lane]) >= 0)
    # heading follows the path
    d = np.diff(route.xy, axis=0)
    seg_yaw = np.arctan2(d[:, 1], d[:, 0])
    err = (route.yaw[1:-1] - seg_yaw[1:] + np.pi) % (2 * np.pi) - np.pi
    assert np.abs(err).max() < 0.3
    assert np.all(route.curvature >= 0)


def test_plan_lanes_same_lane_and_shortest(town01) -> None:
    lane = town01.road_lanes()[3]
    assert plan_lanes(town01, RouteAnchor(lane.id, 2.0), RouteAnchor(lane.id, 10.0)) == [lane.id]
    # behind the start on the same lane: a loop back through the network
    loop = plan_lanes(town01, RouteAnchor(lane.id, 10.0), RouteAnchor(lane.id, 2.0))
    assert loop[0] == loop[-1] == lane.id and len(loop) > 3
    # A* finds the shortest path: compare with Dijkstra over lane lengths
    import heapq

    start, goal = town01.road_lanes()[0].id, town01.road_lanes()[-1].id
    dist, heap = {start: 0.0}, [(0.0, start)]
    while heap:
        d, u = heapq.heappop(heap)
        if d > dist[u]:
            continue
        for v in town01.lanes[u].successors:
            nd = d + town01.lanes[v].length
            if nd < dist.get(v, math.inf):
                dist[v] = nd
                heapq.heappush(heap, (nd, v))
    path = plan_lanes(town01, RouteAnchor(start, 0.0), RouteAnchor(goal, 0.0))
    assert path[0] == start and path[-1] == goal
    cost = sum(town01.lanes[lid].length for lid in path[1:])
    assert cost == pytest.approx(dist[goal], rel=1e-9)


def test_anchor_at_round_trip(town01) -> None:
    for lane in town01.road_lanes()[:10]:
        s = lane.length / 3
        a = anchor_at(town01, lane.position(s), float(lane.heading_at(s)))
        assert a.lane == lane.id and a.s == pytest.approx(s, abs=1e-6)
