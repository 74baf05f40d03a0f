"""Route planning over the lane graph (A*) and the high-level commands along a route.

A :class:`Route` is a dense path sampled every ``ROUTE_SPACING`` metres with per-point attributes
(lane, command, light group whose stop line is there, roundabout yield zone, speed limit), so the
expert and the metrics can look ahead with array slicing alone.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from lbw.geometry import polyline_lengths
from lbw.sim.town import JunctionKind, LaneKind, Movement, Town

ROUTE_SPACING = 1.0  # [m] between route points
COMMAND_LEAD = 9.0  # [m] a turn command switches on this far before the junction (LBC)


class NoRouteError(ValueError):
    """No drivable route between the given places."""


@dataclass(frozen=True)
class RouteAnchor:
    """A place on the lane graph."""

    lane: int
    s: float  # [m]


@dataclass
class Route:
    """A dense route. All arrays share the first dimension ``P`` (points ``ROUTE_SPACING`` apart).

    - ``xy`` ``(P, 2)`` [m], ``yaw`` ``(P,)`` [rad], ``curvature`` ``(P,)`` [1/m]
    - ``lane`` ``(P,)`` lane id, ``command`` ``(P,)`` :class:`Movement` value
    - ``stop_group`` ``(P,)`` light group with a stop line at this point, else -1
    - ``yield_zone`` ``(P,)`` roundabout yield zone to check at this point, else -1
    - ``junction`` ``(P,)`` bool, inside a junction (connector or ring lane)
    """

    lanes: list[int]
    xy: np.ndarray
    yaw: np.ndarray
    curvature: np.ndarray
    lane: np.ndarray
    command: np.ndarray
    stop_group: np.ndarray
    yield_zone: np.ndarray
    junction: np.ndarray

    @property
    def length(self) -> float:
        return (len(self.xy) - 1) * ROUTE_SPACING

    def __len__(self) -> int:
        return len(self.xy)


def plan_lanes(
    town: Town, start: RouteAnchor, goal: RouteAnchor, allowed: frozenset[int] | None = None
) -> list[int]:
    """A* over lanes from ``start`` to ``goal`` (through ``allowed`` lanes only, when given);
    returns the lane ids, start and goal included."""
    lanes = town.lanes
    if start.lane == goal.lane and goal.s >= start.s:
        return [start.lane]
    goal_xy = lanes[goal.lane].position(goal.s)
    first_cost = lanes[start.lane].length - start.s
    frontier: list[tuple[float, float, int]] = [(first_cost, first_cost, start.lane)]
    came: dict[int, int] = {}
    best = {start.lane: first_cost}
    while frontier:
        _, cost, lane_id = heapq.heappop(frontier)
        if cost > best.get(lane_id, math.inf):
            continue
        for nxt in lanes[lane_id].successors:
            if allowed is not None and nxt not in allowed:
                continue
            if nxt == goal.lane:
                path = [nxt, lane_id]
                while path[-1] != start.lane:
                    path.append(came[path[-1]])
                return path[::-1]
            new_cost = cost + lanes[nxt].length
            if new_cost < best.get(nxt, math.inf):
                best[nxt] = new_cost
                came[nxt] = lane_id
                h = float(np.linalg.norm(lanes[nxt].points[-1] - goal_xy))
                heapq.heappush(frontier, (new_cost + h, new_cost, nxt))
    raise NoRouteError(f"no route in {town.name} from lane {start.lane} to lane {goal.lane}")


def movement_for_turn(heading_change: float) -> Movement:
    """The command of a junction passage that turns the heading by ``heading_change`` [rad]
    (from the road lane before it to the road lane after it); a U-turn counts as a left."""
    dh = (heading_change + math.pi) % (2 * math.pi) - math.pi
    if abs(dh) > math.radians(150):
        return Movement.LEFT
    if abs(dh) < math.radians(30):
        return Movement.STRAIGHT
    return Movement.LEFT if dh > 0 else Movement.RIGHT


def build_route(town: Town, lane_ids: list[int], start_s: float, end_s: float | None) -> Route:
    """Dense route along ``lane_ids`` from ``start_s`` on the first lane to ``end_s`` on the last
    (``None`` = its end)."""
    pieces, lane_tag = [], []
    for k, lid in enumerate(lane_ids):
        lane = town.lanes[lid]
        s0 = start_s if k == 0 else 0.0
        s1 = (end_s if end_s is not None else lane.length) if k == len(lane_ids) - 1 else lane.length
        keep = (lane.s > s0) & (lane.s < s1)
        pts = np.vstack([lane.centre(s0), lane.points[keep], lane.centre(s1)])
        if k > 0:
            pts = pts[1:]
        pieces.append(pts)
        lane_tag.append(np.full(len(pts), lid))
    raw = np.vstack(pieces)
    raw_lane = np.concatenate(lane_tag)
    s = polyline_lengths(raw)
    keep = np.concatenate([[True], np.diff(s) > 1e-6])
    raw, raw_lane, s = raw[keep], raw_lane[keep], s[keep]
    t = np.arange(0.0, s[-1] + 1e-9, ROUTE_SPACING)
    if len(t) < 2:
        t = np.array([0.0, s[-1]])
    xy = np.stack([np.interp(t, s, raw[:, 0]), np.interp(t, s, raw[:, 1])], -1)
    idx = np.clip(np.searchsorted(s, t, side="right") - 1, 0, len(raw) - 1)
    lane_at = raw_lane[idx]
    d = np.gradient(xy, axis=0)
    yaw = np.arctan2(d[:, 1], d[:, 0])
    dyaw = np.gradient(np.unwrap(yaw))
    curvature = np.abs(dyaw) / ROUTE_SPACING
    n = len(xy)
    command = np.zeros(n, np.int8)
    stop_group = np.full(n, -1, np.int32)
    yield_zone = np.full(n, -1, np.int32)
    lanes_on, which = np.unique(lane_at, return_inverse=True)  # a route passes a few lanes only
    junction = np.array([town.lanes[int(lid)].kind != LaneKind.ROAD for lid in lanes_on], bool)[which]
    # stop lines / yield points: the first point of a junction passage after a road lane
    for entry in (np.nonzero(junction[1:] & ~junction[:-1])[0] + 1).tolist():
        conn = town.lanes[int(lane_at[entry])]
        if conn.light_group >= 0:
            stop_group[entry - 1] = conn.light_group
        if conn.yield_zone >= 0:
            yield_zone[entry - 1] = conn.yield_zone
    # commands: per junction passage, by heading change between its road lanes
    k = 0
    while k < n:
        if not junction[k]:
            k += 1
            continue
        j0 = k
        while k < n and junction[k]:
            k += 1
        j1 = k  # first road point after the passage (or n)
        jid = town.lanes[int(lane_at[j0])].junction
        kind = town.junctions[jid].kind if jid is not None else JunctionKind.CORNER
        if kind == JunctionKind.CORNER:
            continue
        mv = movement_for_turn(float(yaw[min(j1, n - 1)] - yaw[max(j0 - 1, 0)]))
        lead = int(round(COMMAND_LEAD / ROUTE_SPACING))
        command[max(j0 - lead, 0) : j1] = mv
    return Route(list(lane_ids), xy, yaw, curvature, lane_at, command, stop_group, yield_zone, junction)


def plan_route(town: Town, start: RouteAnchor, goal: RouteAnchor) -> Route:
    """Shortest route from ``start`` to ``goal``, densely sampled."""
    return build_route(town, plan_lanes(town, start, goal), start.s, goal.s)


def anchor_at(town: Town, xy: np.ndarray, yaw: float | None = None) -> RouteAnchor:
    """The road-lane place nearest to a world point (agreeing with ``yaw`` when given)."""
    lane, s, _ = town.nearest_lane(np.asarray(xy, dtype=np.float64), yaw)
    return RouteAnchor(lane, s)
