"""The lane network of a town (:mod:`lbw.sim.town_builder`): road lanes, junction connectors,
roundabout rings, lights with their phases (:mod:`lbw.sim.signal_phases`) and roundabout yield
zones, built from a :class:`TownSpec` and checked.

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

import numpy as np
import shapely
from shapely.geometry import Point

from lbw.geometry import offset_polyline, resample_polyline, wrap_angle
from lbw.sim.lane_curves import SAMPLE, bezier, catmull_rom, ccw_arc, heading_out, trim_polyline
from lbw.sim.signal_phases import signal_phases
from lbw.sim.town_spec import NodeSpec, RoadSpec, TownFileError, TownSpec
from lbw.sim.town_types import Junction, JunctionKind, Lane, LaneKind, LightGroup, Movement

CROSSWALK_WIDTH = 3.0  # [m]
STOP_GAP = 0.5  # [m] between crosswalk and stop line
CORNER_EXTRA = 6.0  # [m] trim beyond the road half-width at corners (sets the corner radius)
RING_HALF_WIDTH = 2.5  # [m] half width of a roundabout ring lane
RING_APPROACH = 6.0  # [m] from the ring's outer edge to an arm's yield line
STRAIGHT_LIMIT = math.radians(30)
UTURN_LIMIT = math.radians(150)
YIELD_LOOKBACK = 45.0  # [m] of ring upstream of a merge that must be free (~6 s at ring speed)
YIELD_LOOKAHEAD = 6.0  # [m] of ring just past the merge, too


def _movement(h_in: float, h_out: float) -> Movement | None:
    d = float(wrap_angle(h_out - h_in))
    if abs(d) > UTURN_LIMIT:
        return None
    if abs(d) < STRAIGHT_LIMIT:
        return Movement.STRAIGHT
    return Movement.LEFT if d > 0 else Movement.RIGHT


class LaneNetwork:
    """A town's lanes, junctions, light groups and yield zones as they are built, with what the
    areas around them need: the roads' reference lines, where the crosswalks lie, the markings."""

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
            pts = catmull_rom(pts)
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
        return heading_out(ref if road.start == node_id else ref[::-1])

    def build_roads(self) -> None:
        for road in self.spec.roads:
            self.ref[road.id] = self.reference_line(road)
        for road in self.spec.roads:
            ref = self.ref[road.id]
            t0, t1 = self.end_trim(road.start, road), self.end_trim(road.end, road)
            core = trim_polyline(ref, t0, t1, f"{self.spec.source}: road {road.id}")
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
            junction.phases, junction.conflicts = signal_phases(
                self.lanes, self.light_groups, junction.light_groups
            )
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
        pts = bezier(lane_in.points[-1], h_in, lane_out.points[0], float(lane_out.heading_at(0.0)))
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
            pts = ccw_arc(center, radius, a0, a1)
            ring = self.add_lane(LaneKind.RING, pts, junction=node_id, movement=Movement.FOLLOW)
            ring_ids.append(ring.id)
        for k in range(n):
            self.link(ring_ids[k - 1], ring_ids[k])  # ring piece k starts at event k
        for k, (angle, what, lane_id) in enumerate(events):
            ring_pt = center + radius * np.array([math.cos(angle), math.sin(angle)])
            tangent = angle + math.pi / 2
            lane = self.lanes[lane_id]
            if what == "merge":
                pts = bezier(lane.points[-1], float(lane.heading_at(lane.length)), ring_pt, tangent)
                c = self.add_lane(LaneKind.CONNECTOR, pts, junction=node_id, index=lane.index)
                self.link(lane_id, c.id)
                self.link(c.id, ring_ids[k])
                c.yield_zone = len(self.yield_zones)
                self.yield_zones.append(np.empty((0, 3)))  # filled once all lanes exist
            else:
                pts = bezier(ring_pt, tangent, lane.points[0], float(lane.heading_at(0.0)))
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


def check_connected(lanes: list[Lane], spec: TownSpec) -> None:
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


def build_lane_network(spec: TownSpec) -> LaneNetwork:
    """The lanes, junctions, lights and yield zones of a validated spec, checked: every lane leads
    somewhere and every road lane reaches every other one."""
    b = LaneNetwork(spec)
    b.build_roads()
    for node_id in b.nodes:
        b.build_junction(node_id)
    b.fill_yield_zones()
    for lane in b.lanes:
        if not lane.successors:
            raise TownFileError(f"{spec.source}: lane {lane.id} ({lane.road or lane.junction}) leads nowhere")
    check_connected(b.lanes, spec)
    return b
