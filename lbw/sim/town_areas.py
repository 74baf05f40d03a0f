"""The areas around a town's lane network (:mod:`lbw.sim.lane_network`): the drivable area,
sidewalks and the pedestrians' rings on them, crossings, buildings on the blocks between, and the
look-up rasters (drivable, lane heading, building)."""

from __future__ import annotations

import math

import cv2
import numpy as np
from shapely.geometry import LineString, MultiPolygon, Point, Polygon, box
from shapely.ops import unary_union

from lbw.geometry import offset_polyline, polyline_lengths, resample_polyline
from lbw.sim.lane_curves import SAMPLE, heading_out
from lbw.sim.lane_network import RING_HALF_WIDTH, LaneNetwork
from lbw.sim.town_spec import TownSpec
from lbw.sim.town_types import Crossing, Junction, JunctionKind, Lane, LaneKind

GRID_RES = 0.25  # [m / cell] look-up rasters
JAYWALK_MIN_ROAD = 45.0  # [m] roads at least this long get a mid-block crossing


def drivable_area(lanes: list[Lane], junctions: dict[str, Junction]) -> Polygon | MultiPolygon:
    """The union of the lanes' strips and the junctions' areas (roundabouts: their ring)."""
    strips = [LineString(lane.points).buffer(lane.width / 2 + 0.05, cap_style="flat") for lane in lanes]
    parts = [unary_union(strips)]
    for j in junctions.values():
        if j.kind == JunctionKind.ROUNDABOUT:
            c = Point(*j.center)
            parts.append(
                c.buffer(j.radius + RING_HALF_WIDTH, 64).difference(c.buffer(j.radius - RING_HALF_WIDTH, 64))
            )
        else:
            parts.append(Polygon(j.polygon))
    return unary_union(parts).buffer(0.3).buffer(-0.3)


def crossings(net: LaneNetwork, sidewalk_rings: list[np.ndarray]) -> list[Crossing]:
    """The crosswalks at the signalized junctions' stop lines and a mid-block crossing on every road
    of at least ``JAYWALK_MIN_ROAD``, each from one sidewalk ring to another."""
    ring_lines = [LineString(np.vstack([r, r[:1]])) for r in sidewalk_rings]
    out: list[Crossing] = []

    def snap(p: np.ndarray) -> tuple[int, float, np.ndarray]:
        pt = Point(*p)
        k = int(np.argmin([line.distance(pt) for line in ring_lines]))
        s = ring_lines[k].project(pt)
        q = ring_lines[k].interpolate(s)
        return k, float(s), np.array([q.x, q.y])

    def add(center: np.ndarray, heading: float, half: float, groups: tuple[int, ...], marked: bool) -> None:
        normal = np.array([-math.sin(heading), math.cos(heading)])
        ka, sa, pa = snap(center + normal * half)
        kb, sb, pb = snap(center - normal * half)
        if ka == kb or np.linalg.norm(pa - pb) > 2 * half + 4:
            return
        out.append(Crossing(len(out), np.array([pa, pb]), (ka, kb), (sa, sb), groups, marked))

    sw = net.spec.sidewalk_width
    for (road_id, node_id), dist in net.crosswalk_at.items():
        road = next(r for r in net.spec.roads if r.id == road_id)
        ref = net.ref[road_id] if road.start == node_id else net.ref[road_id][::-1]
        s = polyline_lengths(ref)
        c = np.array([np.interp(dist, s, ref[:, 0]), np.interp(dist, s, ref[:, 1])])
        h = heading_out(ref[int(np.searchsorted(s, dist)) :])
        groups = tuple(g.id for g in net.light_groups if g.junction == node_id and g.road == road_id)
        add(c, h, net.half_width(road) + sw / 2, groups, True)
    for road in net.spec.roads:
        ref = net.ref[road.id]
        s = polyline_lengths(ref)
        if s[-1] < JAYWALK_MIN_ROAD:
            continue
        mid = s[-1] / 2
        c = np.array([np.interp(mid, s, ref[:, 0]), np.interp(mid, s, ref[:, 1])])
        h = heading_out(ref[int(np.searchsorted(s, mid)) :])
        add(c, h, net.half_width(road) + sw / 2, (), False)
    return out


def sidewalk_rings(drivable: Polygon | MultiPolygon, sidewalk_width: float) -> list[np.ndarray]:
    """The pedestrians' paths: closed rings along the middle of the sidewalks (longer than 20 m),
    points every ``SAMPLE`` metres."""
    sw = sidewalk_width
    ped_paths = drivable.buffer(sw / 2, join_style="mitre", mitre_limit=2.0)
    rings: list[np.ndarray] = []
    for poly in polygons(ped_paths):
        for ring in [poly.exterior, *poly.interiors]:
            pts = np.asarray(ring.coords)
            if LineString(pts).length > 20:
                rings.append(resample_polyline(pts, SAMPLE)[:-1])
    return rings


def polygons(geom: Polygon | MultiPolygon) -> list[Polygon]:
    if geom.is_empty:
        return []
    return list(geom.geoms) if isinstance(geom, MultiPolygon) else [geom]


def building_footprints(blocks: Polygon | MultiPolygon, spec: TownSpec) -> list[np.ndarray]:
    b = spec.buildings
    out = []
    x0, y0, x1, y1 = spec.bounds
    lot = b.lot
    for block in polygons(blocks.buffer(-b.setback, join_style="mitre")):
        bx0, by0, bx1, by1 = block.bounds
        xs = np.arange(x0, x1 + lot, lot)
        ys = np.arange(y0, y1 + lot, lot)
        for gx in xs:
            for gy in ys:
                if gx > bx1 or gx + lot < bx0 or gy > by1 or gy + lot < by0:
                    continue
                cell = box(gx + b.alley / 2, gy + b.alley / 2, gx + lot - b.alley / 2, gy + lot - b.alley / 2)
                piece = block.intersection(cell)
                for poly in polygons(piece) if isinstance(piece, Polygon | MultiPolygon) else []:
                    if (
                        poly.area > 25.0
                        and min(poly.bounds[2] - poly.bounds[0], poly.bounds[3] - poly.bounds[1]) > 3.0
                    ):
                        out.append(np.asarray(poly.simplify(0.2).exterior.coords)[:-1])
    return out


def rasterize(
    polys: list[np.ndarray], holes: list[np.ndarray], origin: np.ndarray, shape: tuple[int, int]
) -> np.ndarray:
    img = np.zeros(shape, np.uint8)
    to_px = [np.round((p - origin) / GRID_RES).astype(np.int32) for p in polys]
    cv2.fillPoly(img, to_px, 1)
    if holes:
        cv2.fillPoly(img, [np.round((p - origin) / GRID_RES).astype(np.int32) for p in holes], 0)
    return img.astype(bool)


def lane_heading_grid(lanes: list[Lane], origin: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """``shape`` raster of the road lanes' headings [rad] (each cell of a curved lane: its nearest
    segment's), NaN off the road lanes."""
    heading = np.full(shape, np.nan, np.float32)
    for lane in lanes:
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
    return heading
