"""Turn a :class:`TownSpec` into a :class:`Town`: lanes, junction connectors, roundabout rings,
lights, crosswalks, sidewalks, pedestrian rings, buildings and look-up rasters.

Geometry rules (right-hand traffic):
- Lane ``i`` of a road (0 = next to the centre line) runs ``(i + 0.5) * lane_width`` to the right
  of the road's reference line, in its direction of travel.
- At a signalized junction lanes end at a stop line ``trim + crosswalk + 0.5 m`` from the node,
  where ``trim`` keeps neighbouring roads apart; a crosswalk lies between stop line and junction.
- Movements by heading change: |d| < 30 deg straight, else left (d > 0) or right; no U-turns.
  On multi-lane roads the innermost lane turns left, the outermost turns right, all go straight,
  so turning paths of one approach never cross (the approach has the green alone).
- Roundabouts circulate counter-clockwise on one ring lane; every inbound lane merges in (outer
  lanes further downstream), the ring diverges to every outbound lane.
"""

from __future__ import annotations

import math
from collections import defaultdict

import cv2
import numpy as np
import shapely
from shapely.geometry import LineString, MultiPolygon, Point, Polygon, box
from shapely.ops import unary_union

from lbw.geometry import offset_polyline, polyline_lengths, resample_polyline, wrap_angle
from lbw.sim.town_spec import NodeSpec, RoadSpec, TownFileError, TownSpec
from lbw.sim.town_types import (
    Crossing,
    Junction,
    JunctionKind,
    Lane,
    LaneKind,
    LightGroup,
    Movement,
    Town,
    TownGrid,
)

SAMPLE = 0.5  # [m] lane point spacing
CROSSWALK_WIDTH = 3.0  # [m]
STOP_GAP = 0.5  # [m] between crosswalk and stop line
CORNER_EXTRA = 6.0  # [m] trim beyond the road half-width at corners (sets the corner radius)
RING_HALF_WIDTH = 2.5  # [m] half width of a roundabout ring lane
RING_APPROACH = 6.0  # [m] from the ring's outer edge to an arm's yield line
STRAIGHT_LIMIT = math.radians(30)
UTURN_LIMIT = math.radians(150)
YIELD_LOOKBACK = 45.0  # [m] of ring upstream of a merge that must be free (~6 s at ring speed)
YIELD_LOOKAHEAD = 6.0  # [m] of ring just past the merge, too
CONFLICT_DISTANCE = 3.0  # [m] paths through a junction closer than this never share a green (parallel
# lanes are 3.5 m apart; opposing left turns that pass closer than 3 m would touch with tracking error)
GRID_RES = 0.25  # [m / cell] look-up rasters
JAYWALK_MIN_ROAD = 45.0  # [m] roads at least this long get a mid-block crossing


def _catmull_rom(points: np.ndarray, samples_per_segment: int = 20) -> np.ndarray:
    """Smooth curve through ``points`` (centripetal Catmull-Rom), ends kept."""
    p = np.vstack([2 * points[0] - points[1], points, 2 * points[-1] - points[-2]])
    out = []
    for i in range(1, len(p) - 2):
        p0, p1, p2, p3 = p[i - 1], p[i], p[i + 1], p[i + 2]
        t = np.linspace(0, 1, samples_per_segment, endpoint=False)[:, None]
        out.append(
            0.5
            * (
                (2 * p1)
                + (-p0 + p2) * t
                + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t**2
                + (-p0 + 3 * p1 - 3 * p2 + p3) * t**3
            )
        )
    out.append(points[-1:])
    return np.vstack(out)


def _bezier(p0: np.ndarray, h0: float, p1: np.ndarray, h1: float) -> np.ndarray:
    """Cubic Bezier from ``p0`` heading ``h0`` to ``p1`` heading ``h1``, sampled every SAMPLE m."""
    chord = float(np.linalg.norm(p1 - p0))
    d = 0.4 * chord
    c0 = p0 + d * np.array([math.cos(h0), math.sin(h0)])
    c1 = p1 - d * np.array([math.cos(h1), math.sin(h1)])
    t = np.linspace(0, 1, max(int(chord / 0.2), 8))[:, None]
    curve = (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * c0 + 3 * (1 - t) * t**2 * c1 + t**3 * p1
    return resample_polyline(curve, SAMPLE)


def _arc(center: np.ndarray, radius: float, a0: float, a1: float) -> np.ndarray:
    """Counter-clockwise arc from angle ``a0`` to ``a1`` [rad]."""
    a1 = a0 + (a1 - a0) % (2 * math.pi)
    n = max(int(radius * (a1 - a0) / SAMPLE), 2)
    a = np.linspace(a0, a1, n + 1)
    return center + radius * np.stack([np.cos(a), np.sin(a)], -1)


def _trim(points: np.ndarray, start: float, end: float, where: str) -> np.ndarray:
    """Keep the part of a polyline between arc lengths ``start`` and ``length - end``."""
    s = polyline_lengths(points)
    if s[-1] - start - end < 5.0:
        raise TownFileError(
            f"{where} is too short ({s[-1]:.1f} m) for its junctions (needs > {start + end + 5:.1f} m)"
        )
    t = np.arange(start, s[-1] - end, SAMPLE)
    t = np.append(t, s[-1] - end)
    return np.stack([np.interp(t, s, points[:, 0]), np.interp(t, s, points[:, 1])], -1)


def _heading_out(points: np.ndarray) -> float:
    """Heading of a polyline leaving its first point (measured over ~10 m)."""
    s = polyline_lengths(points)
    k = int(np.searchsorted(s, min(10.0, s[-1])))
    d = points[min(k, len(points) - 1)] - points[0]
    return math.atan2(d[1], d[0])


def _movement(h_in: float, h_out: float) -> Movement | None:
    d = float(wrap_angle(h_out - h_in))
    if abs(d) > UTURN_LIMIT:
        return None
    if abs(d) < STRAIGHT_LIMIT:
        return Movement.STRAIGHT
    return Movement.LEFT if d > 0 else Movement.RIGHT


class _Builder:
    def __init__(self, spec: TownSpec):
        self.spec = spec
        self.w = spec.lane_width
        self.nodes: dict[str, NodeSpec] = {n.id: n for n in spec.nodes}
        self.node_roads: dict[str, list[RoadSpec]] = defaultdict(list)
        for r in spec.roads:
            self.node_roads[r.start].append(r)
            self.node_roads[r.end].append(r)
        self.lanes: list[Lane] = []
        self.junctions: dict[str, Junction] = {}
        self.light_groups: list[LightGroup] = []
        self.yield_zones: list[np.ndarray] = []
        # (road id, node id) -> {"in": [lane ids by index], "out": [...]}
        self.ends: dict[tuple[str, str], dict[str, list[int]]] = defaultdict(lambda: {"in": [], "out": []})
        self.ref: dict[str, np.ndarray] = {}
        self.markings: list[tuple[np.ndarray, str]] = []
        self.crosswalk_at: dict[tuple[str, str], float] = {}  # (road, node) -> trim distance of the crosswalk

    # -- roads ---------------------------------------------------------------------------------
    def kind(self, node_id: str) -> JunctionKind:
        if self.nodes[node_id].roundabout_radius is not None:
            return JunctionKind.ROUNDABOUT
        return JunctionKind.CORNER if len(self.node_roads[node_id]) == 2 else JunctionKind.SIGNALIZED

    def half_width(self, road: RoadSpec) -> float:
        return road.lanes * self.w

    def reference_line(self, road: RoadSpec) -> np.ndarray:
        pts = np.array([self.nodes[road.start].xy, *road.via, self.nodes[road.end].xy], dtype=np.float64)
        if len(pts) > 2:
            pts = _catmull_rom(pts)
        return resample_polyline(pts, SAMPLE)

    def end_trim(self, node_id: str, road: RoadSpec) -> float:
        """Distance from the node to where the road's lanes end [m]."""
        kind = self.kind(node_id)
        node = self.nodes[node_id]
        roads = self.node_roads[node_id]
        hw = max(self.half_width(r) for r in roads)
        if kind == JunctionKind.ROUNDABOUT:
            return float(node.roundabout_radius) + RING_HALF_WIDTH + RING_APPROACH  # type: ignore[arg-type]
        headings = sorted(self.arm_heading(node_id, r) for r in roads)
        gaps = np.diff(headings + [headings[0] + 2 * math.pi])
        min_gap = float(np.min(gaps))
        trim = hw / math.tan(min(min_gap, math.pi / 2) / 2) + 1.0
        if kind == JunctionKind.CORNER:
            return hw + CORNER_EXTRA
        self.crosswalk_at[(road.id, node_id)] = trim + CROSSWALK_WIDTH / 2
        return trim + CROSSWALK_WIDTH + STOP_GAP

    def arm_heading(self, node_id: str, road: RoadSpec) -> float:
        ref = self.ref[road.id]
        return _heading_out(ref if road.start == node_id else ref[::-1])

    def build_roads(self) -> None:
        for road in self.spec.roads:
            self.ref[road.id] = self.reference_line(road)
        for road in self.spec.roads:
            ref = self.ref[road.id]
            t0, t1 = self.end_trim(road.start, road), self.end_trim(road.end, road)
            core = _trim(ref, t0, t1, f"{self.spec.source}: road {road.id}")
            self.markings.append((core, "solid"))
            for line, end_node, start_node in (
                (core, road.end, road.start),
                (core[::-1], road.start, road.end),
            ):
                for i in range(road.lanes):
                    pts = offset_polyline(line, -(i + 0.5) * self.w)
                    lane = self.add_lane(LaneKind.ROAD, pts, road=road.id, index=i)
                    self.ends[(road.id, end_node)]["in"].append(lane.id)
                    self.ends[(road.id, start_node)]["out"].append(lane.id)
                    if i > 0:
                        self.markings.append((offset_polyline(line, -i * self.w), "dashed"))

    def add_lane(self, kind: LaneKind, points: np.ndarray, **kw: object) -> Lane:
        lane = Lane(id=len(self.lanes), kind=kind, points=np.ascontiguousarray(points), width=self.w, **kw)  # type: ignore[arg-type]
        self.lanes.append(lane)
        return lane

    def link(self, a: int, b: int) -> None:
        self.lanes[a].successors.append(b)
        self.lanes[b].predecessors.append(a)

    # -- junctions -----------------------------------------------------------------------------
    def build_junction(self, node_id: str) -> None:
        kind = self.kind(node_id)
        if kind == JunctionKind.ROUNDABOUT:
            self.build_roundabout(node_id)
            return
        roads = self.node_roads[node_id]
        junction = Junction(node_id, kind, np.array(self.nodes[node_id].xy), np.zeros((0, 2)))
        connector_points = []
        order = sorted(roads, key=lambda r: self.arm_heading(node_id, r))
        for approach, road_in in enumerate(order):
            ins = self.ends[(road_in.id, node_id)]["in"]
            h_in = float(self.lanes[ins[0]].heading_at(self.lanes[ins[0]].length))
            exits: list[tuple[Movement, list[int]]] = []
            for road_out in roads:
                if road_out is road_in:
                    continue
                outs = self.ends[(road_out.id, node_id)]["out"]
                mv = _movement(h_in, float(self.lanes[outs[0]].heading_at(0.0)))
                if mv is not None:
                    exits.append((Movement.FOLLOW if kind == JunctionKind.CORNER else mv, outs))
            by_movement: dict[Movement, list[int]] = defaultdict(list)
            for i, lane_in_id in enumerate(ins):
                for mv, outs, j in self.lane_exits(i, len(ins), exits):
                    connector_points.append(self.add_connector(node_id, lane_in_id, outs[j], mv, i))
                    by_movement[mv].append(len(self.lanes) - 1)
            if kind == JunctionKind.SIGNALIZED:
                for mv in sorted(by_movement):
                    group = self.add_light_group(node_id, road_in, approach, mv, ins, by_movement[mv])
                    junction.light_groups.append(group)
        if kind == JunctionKind.SIGNALIZED:
            junction.phases, junction.conflicts = self.phases(junction.light_groups)
        pts = np.vstack(connector_points)
        hull = shapely.MultiPoint(pts).convex_hull.buffer(self.w / 2)
        junction.polygon = np.asarray(hull.exterior.coords)[:-1]
        self.junctions[node_id] = junction

    @staticmethod
    def lane_exits(
        i: int, n_in: int, exits: list[tuple[Movement, list[int]]]
    ) -> list[tuple[Movement, list[int], int]]:
        """Movements that inbound lane ``i`` of ``n_in`` may take, with the outbound lane index.
        Innermost lane turns left, outermost turns right, all go straight; a lane left with no
        movement turns concentrically (lane i to lane i), which crosses no other path."""
        chosen: list[tuple[Movement, list[int], int]] = []
        for mv, outs in exits:
            if mv in (Movement.STRAIGHT, Movement.FOLLOW):
                chosen.append((mv, outs, min(i, len(outs) - 1)))
            elif mv == Movement.LEFT and i == 0:
                chosen.append((mv, outs, 0))
            elif mv == Movement.RIGHT and i == n_in - 1:
                chosen.append((mv, outs, len(outs) - 1))
        if not chosen:
            chosen = [(mv, outs, min(i, len(outs) - 1)) for mv, outs in exits]
        return chosen

    def add_connector(
        self, node_id: str, lane_in_id: int, lane_out_id: int, mv: Movement, index: int
    ) -> np.ndarray:
        lane_in, lane_out = self.lanes[lane_in_id], self.lanes[lane_out_id]
        h_in = float(lane_in.heading_at(lane_in.length))
        pts = _bezier(lane_in.points[-1], h_in, lane_out.points[0], float(lane_out.heading_at(0.0)))
        c = self.add_lane(LaneKind.CONNECTOR, pts, junction=node_id, movement=mv, index=index)
        self.link(lane_in_id, c.id)
        self.link(c.id, lane_out_id)
        return pts

    def add_light_group(
        self, node_id: str, road: RoadSpec, approach: int, mv: Movement, ins: list[int], connectors: list[int]
    ) -> int:
        """A signal for one movement of one approach; the approach's movements share a stop line."""
        ends = np.array([self.lanes[i].points[-1] for i in ins])
        heading = float(self.lanes[ins[0]].heading_at(self.lanes[ins[0]].length))
        normal = np.array([-math.sin(heading), math.cos(heading)])
        half = self.w / 2
        a = ends[0] + normal * half  # left edge of the innermost lane
        b = ends[-1] - normal * half
        pos = b - normal * (1.0 + self.spec.sidewalk_width / 2)  # light pole mid-sidewalk, right side
        g = LightGroup(
            len(self.light_groups),
            node_id,
            road.id,
            approach,
            mv,
            tuple(connectors),
            np.array([a, b]),
            pos,
            heading,
        )
        self.light_groups.append(g)
        for c in connectors:
            self.lanes[c].light_group = g.id
        if not any(x.junction == node_id and x.road == road.id for x in self.light_groups[:-1]):
            self.markings.append((np.array([a, b]), "solid"))
        return g.id

    def phases(self, groups: list[int]) -> tuple[list[list[int]], list[tuple[int, int]]]:
        """Conflict-free signal phases over a junction's movement groups. Two groups of different
        approaches conflict when their paths come within ``CONFLICT_DISTANCE`` or merge into the
        same lane. Each phase starts from a group not yet served and takes, in order, every group
        compatible with all its members; phases are numbered in that order. Every approach is all
        red in at least one phase, so its crosswalk opens. Returns the phases and the conflicting
        pairs."""
        lines = {
            g: [LineString(self.lanes[c].points) for c in self.light_groups[g].connectors] for g in groups
        }
        exits = {g: {self.lanes[c].successors[0] for c in self.light_groups[g].connectors} for g in groups}

        def paths_conflict(g: int, h: int) -> bool:
            if self.light_groups[g].approach == self.light_groups[h].approach:
                return False
            if exits[g] & exits[h]:
                return True
            return any(a.distance(b) < CONFLICT_DISTANCE for a in lines[g] for b in lines[h])

        pairs = [(g, h) for g in groups for h in groups if g < h and paths_conflict(g, h)]
        conflicting = set(pairs) | {(h, g) for g, h in pairs}

        def conflict(g: int, h: int) -> bool:
            return (g, h) in conflicting

        phases: list[list[int]] = []  # each starts with the group it was built for
        served: set[int] = set()
        for g in groups:
            if g in served:
                continue
            phase = [g]
            for h in groups:
                if h not in phase and not any(conflict(h, m) for m in phase):
                    phase.append(h)
            phases.append(phase)
            served.update(phase)
        # drop phases that serve no signal the others do not (they only lengthen the cycle)
        for phase in list(reversed(phases)):
            rest = [q for q in phases if q is not phase]
            if rest and all(any(g in q for q in rest) for g in phase):
                phases.remove(phase)
        # pedestrians cross an approach while all its signals are red: give each approach a phase
        # in which it is all red, taking it out of a phase that was not built for it
        approach = {g: self.light_groups[g].approach for g in groups}
        for a in sorted(set(approach.values())):
            if any(all(approach[g] != a for g in phase) for phase in phases):
                continue
            spare = [phase for phase in phases if approach[phase[0]] != a]
            if spare:
                spare[-1][:] = [g for g in spare[-1] if approach[g] != a]
        return [sorted(phase) for phase in phases], pairs

    def build_roundabout(self, node_id: str) -> None:
        node = self.nodes[node_id]
        center = np.array(node.xy, dtype=np.float64)
        radius = float(node.roundabout_radius)  # type: ignore[arg-type]
        roads = self.node_roads[node_id]
        events: list[tuple[float, str, int]] = []  # (angle on ring, "merge"/"diverge", lane id)
        for road in roads:
            theta = self.arm_heading(node_id, road)
            ins = self.ends[(road.id, node_id)]["in"]
            outs = self.ends[(road.id, node_id)]["out"]
            for lane_id in ins:
                off = float(np.linalg.norm(self.lanes[lane_id].points[-1] - center))
                phi = math.atan2(off * 0.6, radius) + 0.12 * self.lanes[lane_id].index
                events.append((theta + phi, "merge", lane_id))
            for lane_id in outs:
                off = float(np.linalg.norm(self.lanes[lane_id].points[0] - center))
                phi = math.atan2(off * 0.6, radius) + 0.12 * self.lanes[lane_id].index
                events.append((theta - phi, "diverge", lane_id))
        events.sort(key=lambda e: e[0] % (2 * math.pi))
        ring_ids: list[int] = []
        n = len(events)
        for k in range(n):
            a0 = events[k][0]
            a1 = events[(k + 1) % n][0]
            pts = _arc(center, radius, a0, a1)
            ring = self.add_lane(LaneKind.RING, pts, junction=node_id, movement=Movement.FOLLOW)
            ring_ids.append(ring.id)
        for k in range(n):
            self.link(ring_ids[k - 1], ring_ids[k])  # ring piece k starts at event k
        for k, (angle, what, lane_id) in enumerate(events):
            ring_pt = center + radius * np.array([math.cos(angle), math.sin(angle)])
            tangent = angle + math.pi / 2
            lane = self.lanes[lane_id]
            if what == "merge":
                pts = _bezier(lane.points[-1], float(lane.heading_at(lane.length)), ring_pt, tangent)
                c = self.add_lane(LaneKind.CONNECTOR, pts, junction=node_id, index=lane.index)
                self.link(lane_id, c.id)
                self.link(c.id, ring_ids[k])
                c.yield_zone = len(self.yield_zones)
                self.yield_zones.append(np.empty((0, 3)))  # filled once all lanes exist
            else:
                pts = _bezier(ring_pt, tangent, lane.points[0], float(lane.heading_at(0.0)))
                c = self.add_lane(LaneKind.CONNECTOR, pts, junction=node_id, index=lane.index)
                self.link(ring_ids[k - 1], c.id)
                self.link(c.id, lane_id)
        ring = Point(*center).buffer(radius + RING_HALF_WIDTH, 64)
        self.junctions[node_id] = Junction(
            node_id, JunctionKind.ROUNDABOUT, center, np.asarray(ring.exterior.coords)[:-1], radius=radius
        )

    def fill_yield_zones(self) -> None:
        """A roundabout entry must see free the ring (and other entries) upstream of its merge and
        the first metres past it. Zone points are ``(x, y, distance to the merge [m])``."""
        for lane in self.lanes:
            if lane.yield_zone < 0:
                continue
            (merge_ring,) = lane.successors
            pts: list[np.ndarray] = []
            stack = [(p, 0.0) for p in self.lanes[merge_ring].predecessors if p != lane.id]
            seen = set()
            while stack:
                lid, dist = stack.pop()
                if lid in seen:
                    continue
                seen.add(lid)
                other = self.lanes[lid]
                keep = other.s >= other.length - (YIELD_LOOKBACK - dist)
                to_merge = dist + other.length - other.s[keep]
                pts.append(np.column_stack([other.points[keep], to_merge]))
                remaining = dist + other.length
                if remaining < YIELD_LOOKBACK and other.kind != LaneKind.ROAD:
                    stack.extend((p, remaining) for p in other.predecessors)
            ring = self.lanes[merge_ring]
            past = ring.s <= YIELD_LOOKAHEAD
            pts.append(np.column_stack([ring.points[past], np.zeros(past.sum())]))
            self.yield_zones[lane.yield_zone] = np.vstack(pts)

    # -- areas ---------------------------------------------------------------------------------
    def drivable_area(self) -> Polygon | MultiPolygon:
        strips = [
            LineString(lane.points).buffer(lane.width / 2 + 0.05, cap_style="flat") for lane in self.lanes
        ]
        parts = [unary_union(strips)]
        for j in self.junctions.values():
            if j.kind == JunctionKind.ROUNDABOUT:
                c = Point(*j.center)
                parts.append(
                    c.buffer(j.radius + RING_HALF_WIDTH, 64).difference(
                        c.buffer(j.radius - RING_HALF_WIDTH, 64)
                    )
                )
            else:
                parts.append(Polygon(j.polygon))
        return unary_union(parts).buffer(0.3).buffer(-0.3)

    def crossings(self, sidewalk_rings: list[np.ndarray]) -> list[Crossing]:
        ring_lines = [LineString(np.vstack([r, r[:1]])) for r in sidewalk_rings]
        out: list[Crossing] = []

        def snap(p: np.ndarray) -> tuple[int, float, np.ndarray]:
            pt = Point(*p)
            k = int(np.argmin([line.distance(pt) for line in ring_lines]))
            s = ring_lines[k].project(pt)
            q = ring_lines[k].interpolate(s)
            return k, float(s), np.array([q.x, q.y])

        def add(
            center: np.ndarray, heading: float, half: float, groups: tuple[int, ...], marked: bool
        ) -> None:
            normal = np.array([-math.sin(heading), math.cos(heading)])
            ka, sa, pa = snap(center + normal * half)
            kb, sb, pb = snap(center - normal * half)
            if ka == kb or np.linalg.norm(pa - pb) > 2 * half + 4:
                return
            out.append(Crossing(len(out), np.array([pa, pb]), (ka, kb), (sa, sb), groups, marked))

        sw = self.spec.sidewalk_width
        for (road_id, node_id), dist in self.crosswalk_at.items():
            road = next(r for r in self.spec.roads if r.id == road_id)
            ref = self.ref[road_id] if road.start == node_id else self.ref[road_id][::-1]
            s = polyline_lengths(ref)
            c = np.array([np.interp(dist, s, ref[:, 0]), np.interp(dist, s, ref[:, 1])])
            h = _heading_out(ref[int(np.searchsorted(s, dist)) :])
            groups = tuple(g.id for g in self.light_groups if g.junction == node_id and g.road == road_id)
            add(c, h, self.half_width(road) + sw / 2, groups, True)
        for road in self.spec.roads:
            ref = self.ref[road.id]
            s = polyline_lengths(ref)
            if s[-1] < JAYWALK_MIN_ROAD:
                continue
            mid = s[-1] / 2
            c = np.array([np.interp(mid, s, ref[:, 0]), np.interp(mid, s, ref[:, 1])])
            h = _heading_out(ref[int(np.searchsorted(s, mid)) :])
            add(c, h, self.half_width(road) + sw / 2, (), False)
        return out


def _polygons(geom: Polygon | MultiPolygon) -> list[Polygon]:
    if geom.is_empty:
        return []
    return list(geom.geoms) if isinstance(geom, MultiPolygon) else [geom]


def _buildings(blocks: Polygon | MultiPolygon, spec: TownSpec) -> list[np.ndarray]:
    b = spec.buildings
    out = []
    x0, y0, x1, y1 = spec.bounds
    lot = b.lot
    for block in _polygons(blocks.buffer(-b.setback, join_style="mitre")):
        bx0, by0, bx1, by1 = block.bounds
        xs = np.arange(x0, x1 + lot, lot)
        ys = np.arange(y0, y1 + lot, lot)
        for gx in xs:
            for gy in ys:
                if gx > bx1 or gx + lot < bx0 or gy > by1 or gy + lot < by0:
                    continue
                cell = box(gx + b.alley / 2, gy + b.alley / 2, gx + lot - b.alley / 2, gy + lot - b.alley / 2)
                piece = block.intersection(cell)
                for poly in _polygons(piece) if isinstance(piece, Polygon | MultiPolygon) else []:
                    if (
                        poly.area > 25.0
                        and min(poly.bounds[2] - poly.bounds[0], poly.bounds[3] - poly.bounds[1]) > 3.0
                    ):
                        out.append(np.asarray(poly.simplify(0.2).exterior.coords)[:-1])
    return out


def _rasterize(
    polys: list[np.ndarray], holes: list[np.ndarray], origin: np.ndarray, shape: tuple[int, int]
) -> np.ndarray:
    img = np.zeros(shape, np.uint8)
    to_px = [np.round((p - origin) / GRID_RES).astype(np.int32) for p in polys]
    cv2.fillPoly(img, to_px, 1)
    if holes:
        cv2.fillPoly(img, [np.round((p - origin) / GRID_RES).astype(np.int32) for p in holes], 0)
    return img.astype(bool)


def _check_connected(lanes: list[Lane], spec: TownSpec) -> None:
    """Every road lane must reach every other one, or traffic would drain into a trap."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    rows = [lane.id for lane in lanes for _ in lane.successors]
    cols = [nxt for lane in lanes for nxt in lane.successors]
    graph = csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(lanes), len(lanes)))
    _, label = connected_components(graph, directed=True, connection="strong")
    road = [lane for lane in lanes if lane.kind == LaneKind.ROAD]
    main = np.bincount(label[[lane.id for lane in road]]).argmax()
    trapped = sorted({f"{lane.road} lane {lane.index}" for lane in road if label[lane.id] != main})
    if trapped:
        raise TownFileError(
            f"{spec.source}: lanes not strongly connected to the rest: {', '.join(trapped[:6])}"
        )


def build_town(spec: TownSpec) -> Town:
    """Build the full :class:`Town` from a validated spec."""
    b = _Builder(spec)
    b.build_roads()
    for node_id in b.nodes:
        b.build_junction(node_id)
    b.fill_yield_zones()
    for lane in b.lanes:
        if not lane.successors:
            raise TownFileError(f"{spec.source}: lane {lane.id} ({lane.road or lane.junction}) leads nowhere")
    _check_connected(b.lanes, spec)

    drivable = b.drivable_area()
    sw = spec.sidewalk_width
    with_walks = drivable.buffer(sw, join_style="mitre", mitre_limit=2.0)
    sidewalk_area = with_walks.difference(drivable)
    ped_paths = drivable.buffer(sw / 2, join_style="mitre", mitre_limit=2.0)
    rings: list[np.ndarray] = []
    for poly in _polygons(ped_paths):
        for ring in [poly.exterior, *poly.interiors]:
            pts = np.asarray(ring.coords)
            if LineString(pts).length > 20:
                rings.append(resample_polyline(pts, SAMPLE)[:-1])
    x0, y0, x1, y1 = spec.bounds
    blocks = box(x0, y0, x1, y1).difference(with_walks)
    buildings = _buildings(blocks, spec)

    origin = np.array([x0, y0])
    shape = (int(math.ceil((y1 - y0) / GRID_RES)), int(math.ceil((x1 - x0) / GRID_RES)))
    d_polys = _polygons(drivable)
    drv_ext = [np.asarray(p.exterior.coords) for p in d_polys]
    drv_holes = [np.asarray(h.coords) for p in d_polys for h in p.interiors]
    drivable_grid = _rasterize(drv_ext, drv_holes, origin, shape)
    heading = np.full(shape, np.nan, np.float32)
    for lane in b.lanes:
        if lane.kind != LaneKind.ROAD:
            continue
        mask = np.zeros(shape, np.uint8)
        left = offset_polyline(lane.points, lane.width / 2)
        right = offset_polyline(lane.points, -lane.width / 2)
        poly = np.vstack([left, right[::-1]])
        cv2.fillPoly(mask, [np.round((poly - origin) / GRID_RES).astype(np.int32)], 1)
        heading[mask.astype(bool)] = float(np.median(lane.heading_at(lane.s)))
        # per-cell heading for curved lanes: nearest segment's heading
        if np.ptp(np.unwrap(lane._seg_yaw)) > 0.05:
            rr, cc = np.nonzero(mask)
            xy = origin + (np.stack([cc, rr], -1) + 0.5) * GRID_RES
            from scipy.spatial import cKDTree

            k = cKDTree(lane.points[:-1]).query(xy)[1]
            heading[rr, cc] = lane._seg_yaw[k]
    building_grid = _rasterize(buildings, [], origin, shape)

    sw_polys = _polygons(sidewalk_area)
    return Town(
        name=spec.name,
        bounds=spec.bounds,
        lane_width=spec.lane_width,
        sidewalk_width=sw,
        speed_limit=spec.speed_limit,
        lanes=b.lanes,
        junctions=b.junctions,
        light_groups=b.light_groups,
        crossings=b.crossings(rings),
        sidewalk_rings=rings,
        buildings=buildings,
        drivable=drv_ext,
        drivable_holes=drv_holes,
        sidewalks=[np.asarray(p.exterior.coords) for p in sw_polys],
        sidewalk_holes=[np.asarray(h.coords) for p in sw_polys for h in p.interiors],
        markings=b.markings,
        yield_zones=b.yield_zones,
        grid=TownGrid(origin, GRID_RES, drivable_grid, heading, building_grid),
        source=spec.source,
    )
