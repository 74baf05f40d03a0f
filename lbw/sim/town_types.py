"""The data types of a built town: lanes in lane coordinates, junctions, lights, sidewalks,
crossings, buildings, and the look-up grid. :mod:`lbw.sim.town_builder` makes them from a town
file; :mod:`lbw.sim.town` re-exports them with :func:`~lbw.sim.town.load_town`. Everything is in
world metres (docs/design.md section 2).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from lbw.geometry import polyline_lengths


class Movement(enum.IntEnum):
    """What a junction passage does; values equal the high-level commands (docs/design.md section 2)."""

    FOLLOW = 0
    LEFT = 1
    RIGHT = 2
    STRAIGHT = 3


class LaneKind(enum.IntEnum):
    ROAD = 0
    CONNECTOR = 1  # inside a junction or corner
    RING = 2  # a roundabout's circulating lane


class JunctionKind(enum.IntEnum):
    CORNER = 0  # degree-2 node, no light, no choice
    SIGNALIZED = 1
    ROUNDABOUT = 2


@dataclass
class Lane:
    """One lane centreline. ``points`` ``(P, 2)`` [m] are sampled about every 0.5 m; lane
    coordinates are ``s`` (arc length [m] from the start) and ``r`` (lateral offset [m], + left)."""

    id: int
    kind: LaneKind
    points: np.ndarray
    width: float
    road: str | None = None  # road id for ROAD lanes
    index: int = 0  # 0 = the lane next to the road's centre line
    junction: str | None = None  # junction id for CONNECTOR and RING lanes
    movement: Movement = Movement.FOLLOW
    light_group: int = -1  # for CONNECTOR lanes of a signalized junction: the signal they obey
    yield_zone: int = -1  # roundabout entries: the zone to see free of moving vehicles first
    successors: list[int] = field(default_factory=list)
    predecessors: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.s = polyline_lengths(self.points)
        d = np.diff(self.points, axis=0)
        seg_yaw = np.arctan2(d[:, 1], d[:, 0])
        self._seg_yaw = seg_yaw

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def position(self, s: float | np.ndarray, r: float | np.ndarray = 0.0) -> np.ndarray:
        """World point(s) at lane coordinates ``(s, r)``."""
        s = np.clip(s, 0.0, self.length)
        x = np.interp(s, self.s, self.points[:, 0])
        y = np.interp(s, self.s, self.points[:, 1])
        yaw = self.heading_at(s)
        r = np.asarray(r, dtype=np.float64)
        return np.stack([x - r * np.sin(yaw), y + r * np.cos(yaw)], -1)

    def centre(self, s: float) -> np.ndarray:
        """``position(s)`` of one arc length on the centre line, without the offset arithmetic: the
        same point at a fraction of the cost (route building asks for two per lane)."""
        s = min(max(s, 0.0), self.length)
        return np.array([np.interp(s, self.s, self.points[:, 0]), np.interp(s, self.s, self.points[:, 1])])

    def heading_at(self, s: float | np.ndarray) -> np.ndarray:
        """Lane heading [rad] at arc length ``s``."""
        idx = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self._seg_yaw) - 1)
        return self._seg_yaw[idx]

    def local_coordinates(self, xy: np.ndarray) -> tuple[float, float]:
        """Lane coordinates ``(s, r)`` of a world point (projection on the nearest segment)."""
        a, b = self.points[:-1], self.points[1:]
        ab = b - a
        t = np.clip(
            np.einsum("ij,ij->i", xy - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0, 1
        )
        proj = a + t[:, None] * ab
        k = int(np.argmin(np.linalg.norm(xy - proj, axis=1)))
        d = xy - proj[k]
        yaw = self._seg_yaw[k]
        r = -np.sin(yaw) * d[0] + np.cos(yaw) * d[1]
        return float(self.s[k] + t[k] * np.hypot(*ab[k])), float(r)


@dataclass
class Junction:
    id: str
    kind: JunctionKind
    center: np.ndarray  # (2,) [m]
    polygon: np.ndarray  # (P, 2) outline of the junction area
    light_groups: list[int] = field(default_factory=list)  # one per (approach, movement)
    phases: list[list[int]] = field(default_factory=list)  # conflict-free sets of light groups
    conflicts: list[tuple[int, int]] = field(default_factory=list)  # light groups whose paths cross
    radius: float = 0.0  # roundabout ring radius [m]


@dataclass
class LightGroup:
    """The signal of one movement (left, right, straight) of one approach at a junction. The
    approach's movements share its stop line; conflict-free groups share phases."""

    id: int
    junction: str
    road: str  # the approach
    approach: int  # index of the approach at its junction (by heading)
    movement: Movement
    connectors: tuple[int, ...]  # the connector lanes it controls
    stop_line: np.ndarray  # (2, 2) segment across the inbound lanes [m]
    position: np.ndarray  # (2,) where the light head stands [m]
    heading: float  # direction of travel of the approach [rad]


@dataclass
class Crossing:
    """A place where pedestrians cross a road: a crosswalk (gated by its approach's light groups:
    it opens when all are red; by a gap in traffic when there are none) or an unmarked mid-block
    crossing (``marked == False``)."""

    id: int
    points: np.ndarray  # (2, 2) from one sidewalk ring to another [m]
    rings: tuple[int, int]
    ring_s: tuple[float, float]
    light_groups: tuple[int, ...]
    marked: bool


@dataclass
class Town:
    name: str
    bounds: tuple[float, float, float, float]
    lane_width: float
    sidewalk_width: float
    speed_limit: float  # [m/s]
    lanes: list[Lane]
    junctions: dict[str, Junction]
    light_groups: list[LightGroup]
    crossings: list[Crossing]
    sidewalk_rings: list[np.ndarray]  # closed pedestrian paths, (P, 2) each, first != last
    buildings: list[np.ndarray]  # polygons (P, 2)
    drivable: list[np.ndarray]  # outline polygons of the drivable area (exteriors)
    drivable_holes: list[np.ndarray]
    sidewalks: list[np.ndarray]  # outline polygons of sidewalk areas (exteriors)
    sidewalk_holes: list[np.ndarray]
    markings: list[tuple[np.ndarray, str]]  # (polyline, "solid" | "dashed")
    yield_zones: list[np.ndarray]  # (P, 3) x, y [m] and distance to the merge [m] a roundabout entry watches
    grid: TownGrid
    source: str = ""

    @cached_property
    def light_positions(self) -> np.ndarray:
        """``(G, 2)`` where each light group's head stands [m] (``(0, 2)`` without lights)."""
        return np.array([g.position for g in self.light_groups], np.float64).reshape(-1, 2)

    def approach_signals(self) -> list[list[int]]:
        """The light groups of each signalized approach (they share its stop line), in group order."""
        by_approach: dict[tuple[str, str], list[int]] = {}
        for g in self.light_groups:
            by_approach.setdefault((g.junction, g.road), []).append(g.id)
        return list(by_approach.values())

    def road_lanes(self) -> list[Lane]:
        return [lane for lane in self.lanes if lane.kind == LaneKind.ROAD]

    def nearest_lane(
        self, xy: np.ndarray, yaw: float | None = None, kinds: tuple[LaneKind, ...] = (LaneKind.ROAD,)
    ) -> tuple[int, float, float]:
        """Nearest lane to a world point (optionally agreeing in heading within 60 deg).
        Returns ``(lane id, s, r)``."""
        best: tuple[float, int, float, float] | None = None
        xy = np.asarray(xy, dtype=np.float64)
        for lane in self.lanes:
            if lane.kind not in kinds:
                continue
            lo, hi = lane.points.min(0) - 5, lane.points.max(0) + 5
            if np.any(xy < lo) or np.any(xy > hi):
                continue
            s, r = lane.local_coordinates(xy)
            if yaw is not None:
                dyaw = (yaw - float(lane.heading_at(s)) + np.pi) % (2 * np.pi) - np.pi
                if abs(dyaw) > np.pi / 3:
                    continue
            score = abs(r)
            if best is None or score < best[0]:
                best = (score, lane.id, s, r)
        if best is None:
            raise ValueError(f"no lane near {xy.tolist()} in {self.name}")
        return best[1], best[2], best[3]


@dataclass
class TownGrid:
    """Rasters of the town for O(1) look-ups. Cell (row, col) covers
    ``x in [x0 + col*res, x0 + (col+1)*res)``, ``y in [y0 + row*res, ...)``."""

    origin: np.ndarray  # (2,) world xy of cell (0, 0)'s corner [m]
    resolution: float  # [m / cell]
    drivable: np.ndarray  # (H, W) bool
    lane_heading: np.ndarray  # (H, W) float32, road-lane heading [rad], NaN in junctions / off road
    building: np.ndarray  # (H, W) bool

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ij = np.floor((np.asarray(xy) - self.origin) / self.resolution).astype(np.int64)
        h, w = self.drivable.shape
        return np.clip(ij[..., 1], 0, h - 1), np.clip(ij[..., 0], 0, w - 1)

    def is_drivable(self, xy: np.ndarray) -> np.ndarray:
        r, c = self.cells(xy)
        return self.drivable[r, c]

    def heading(self, xy: np.ndarray) -> np.ndarray:
        r, c = self.cells(xy)
        return self.lane_heading[r, c]
