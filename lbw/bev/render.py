"""Bird's-eye-view rasteriser: a scene (map + boxes + circles + light states) drawn in any agent's
frame, with the ego's visibility map in the same grid (docs/design.md section 2).

Output planes, uint8 0/1, shape ``(8, H, W)``: the 7 BEV channels of :class:`Channel` followed by
the visibility map (:data:`VISIBILITY`). The map planes come from a world raster of the town made
once per (town, resolution) and warped into the viewer's grid with one nearest-neighbour affine
warp; boxes, circles, signals and the visibility polygon are filled with OpenCV at 1/4 pixel
precision.

Grid choice (CPU-friendly): 96 x 96 cells at 0.4 m / cell (2.5 px/m), i.e. LBC's 38.4 m x 38.4 m
field of view (192 x 192 at 5 px/m) at half the resolution and a quarter of the cells. A car is
11 x 5 cells, a pedestrian about 3 x 3; the network of the policy issue trains about 4x faster
than at 192 x 192 (see docs/benchmarks.md).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import cv2
import numpy as np
import shapely

from lbw.geometry import pixel_to_raster_affine, world_to_pixel_affine
from lbw.sim.lights import LightState
from lbw.sim.town import Town

SUBPIXEL_BITS = 2  # OpenCV drawing precision: 1/4 pixel


class Channel(enum.IntEnum):
    ROAD = 0
    MARKING = 1
    VEHICLE = 2
    PEDESTRIAN = 3
    RED = 4
    YELLOW = 5
    GREEN = 6


NUM_CHANNELS = len(Channel)
VISIBILITY = NUM_CHANNELS  # index of the visibility plane after the channels
NUM_PLANES = NUM_CHANNELS + 1
LIGHT_CHANNEL = {
    LightState.RED: Channel.RED,
    LightState.YELLOW: Channel.YELLOW,
    LightState.GREEN: Channel.GREEN,
}


@dataclass(frozen=True)
class BevConfig:
    size: int = 96  # [cells] H = W
    resolution: float = 0.4  # [m / cell]
    behind: float = 8.0  # [m] seen behind the viewer (the viewer stands this far above the bottom)
    light_length: float = 4.0  # [m] of each signal's connectors drawn in its light channel
    light_width: float = 1.2  # [m]
    min_circle_radius: float = 0.6  # [m] pedestrians are drawn at least this big (about 3 x 3 cells)

    @property
    def viewer(self) -> tuple[float, float]:
        """(column, row) of the viewer in corner coordinates of the grid."""
        return self.size / 2.0, self.size - self.behind / self.resolution


@dataclass(frozen=True)
class Scene:
    """Dynamic things to draw, in world coordinates [m]."""

    boxes: np.ndarray  # (B, 4, 2) vehicle box corners (see :func:`lbw.geometry.box_corners`)
    circles: np.ndarray  # (C, 2) pedestrian centres
    circle_radius: float
    lights: np.ndarray  # (G,) int8 light state per light group, -1 = not perceived
    visibility: np.ndarray | None = None  # (R, 2) visibility polygon (ray end points, in order)


@dataclass(frozen=True)
class MapRaster:
    """The town's static planes at one resolution: bit 0 road, bit 1 lane marking."""

    bits: np.ndarray  # (H, W) uint8, row r spans y in origin_y + [r, r + 1) * resolution
    origin: np.ndarray  # (2,) world xy of cell (0, 0)'s corner [m]
    resolution: float  # [m / cell]
    # per light group: polygons (P, 2) over its connectors' first metres [m]
    light_shapes: list[list[np.ndarray]]


def raster_pixels(xy: np.ndarray, origin: np.ndarray, resolution: float) -> np.ndarray:
    """World points ``(..., 2)`` to fixed-point OpenCV pixels of a world raster whose cell (r, c)
    spans ``x in origin_x + [c, c + 1) * res`` (rows grow with y)."""
    centre = (np.asarray(xy) - origin) / resolution - 0.5
    return np.round(centre * (1 << SUBPIXEL_BITS)).astype(np.int32)


def fill_polygons(
    img: np.ndarray, polygons: list[np.ndarray], origin: np.ndarray, resolution: float, value: int
) -> None:
    """Fill world polygons ``(P, 2)`` into a world raster (one OpenCV call for the list)."""
    if polygons:
        pixels = [raster_pixels(p, origin, resolution) for p in polygons]
        cv2.fillPoly(img, pixels, value, cv2.LINE_8, SUBPIXEL_BITS)


_RASTERS: dict[tuple[str, str, float, float, float], MapRaster] = {}


def map_raster(town: Town, resolution: float, light_length: float, light_width: float) -> MapRaster:
    """The town's :class:`MapRaster` (made once per town file, resolution and light length)."""
    key = (town.name, town.source, resolution, light_length, light_width)
    if key not in _RASTERS:
        _RASTERS[key] = _make_map_raster(town, resolution, light_length, light_width)
    return _RASTERS[key]


def _make_map_raster(town: Town, resolution: float, light_length: float, light_width: float) -> MapRaster:
    x0, y0, x1, y1 = town.bounds
    origin = np.array([x0, y0])
    h, w = int(np.ceil((y1 - y0) / resolution)), int(np.ceil((x1 - x0) / resolution))

    road = np.zeros((h, w), np.uint8)
    fill_polygons(road, town.drivable, origin, resolution, 1)
    fill_polygons(road, town.drivable_holes, origin, resolution, 0)
    marking = np.zeros((h, w), np.uint8)
    for line, style in town.markings:
        p = raster_pixels(line, origin, resolution)
        pieces = [p[k : k + 6] for k in range(0, len(p) - 1, 12)] if style == "dashed" else [p]
        cv2.polylines(marking, pieces, False, 1, 1, cv2.LINE_8, SUBPIXEL_BITS)
    shapes = []
    for g in town.light_groups:
        pieces = []
        for lane_id in g.connectors:
            lane = town.lanes[lane_id]
            s = np.linspace(0.0, min(light_length, lane.length), 6)
            pieces.append(shapely.LineString(lane.position(s)).buffer(light_width / 2, cap_style="flat"))
        area = shapely.union_all(pieces).simplify(0.05)
        polys = list(area.geoms) if hasattr(area, "geoms") else [area]
        shapes.append([np.asarray(p.exterior.coords)[:-1] for p in polys if not p.is_empty])
    return MapRaster(road | (marking << 1), origin, resolution, shapes)


class BevRenderer:
    """Renders :class:`Scene` s of one town in any agent frame."""

    def __init__(self, town: Town, config: BevConfig | None = None):
        self.town = town
        self.config = config or BevConfig()
        cfg = self.config
        self.raster = r = map_raster(town, cfg.resolution, cfg.light_length, cfg.light_width)
        # every signal polygon's vertices in one array, so one transform serves a whole frame
        polys = [(g, p) for g, shapes in enumerate(r.light_shapes) for p in shapes]
        self._light_owner = np.array([g for g, _ in polys], np.int64)
        sizes = [len(p) for _, p in polys]
        self._light_points = np.concatenate([p for _, p in polys]) if polys else np.zeros((0, 2))
        self._light_slices = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)

    def affine(self, pose: np.ndarray) -> np.ndarray:
        """World -> fixed-point pixel (1/4 px) affine of the grid of an agent at ``pose``."""
        return world_to_pixel_affine(pose, self.config.resolution, self.config.viewer) * (1 << SUBPIXEL_BITS)

    @staticmethod
    def _px(points: np.ndarray, a: np.ndarray) -> np.ndarray:
        """World points ``(..., 2)`` to fixed-point pixels ``(..., 2)`` int32."""
        shape = points.shape
        q = cv2.transform(np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 1, 2), a)
        return np.rint(q).astype(np.int32).reshape(shape)

    def render_map(self, pose: np.ndarray, out: np.ndarray) -> None:
        """Road and marking planes into ``out`` ``(>=2, H, W)``."""
        cfg, r = self.config, self.raster
        m = pixel_to_raster_affine(pose, cfg.resolution, cfg.viewer, r.origin, r.resolution)
        flags = cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP
        bits = cv2.warpAffine(r.bits, m, (cfg.size, cfg.size), flags=flags, borderValue=0)
        np.bitwise_and(bits, 1, out=out[Channel.ROAD])
        np.right_shift(bits, 1, out=out[Channel.MARKING])

    def render_boxes(self, a: np.ndarray, corners: np.ndarray, plane: np.ndarray) -> None:
        if len(corners):
            cv2.fillPoly(plane, list(self._px(corners, a)), 1, cv2.LINE_8, SUBPIXEL_BITS)

    def render_circles(self, a: np.ndarray, centres: np.ndarray, radius: float, plane: np.ndarray) -> None:
        if len(centres):
            cfg = self.config
            r = int(round(max(radius, cfg.min_circle_radius) / cfg.resolution * (1 << SUBPIXEL_BITS)))
            for c in self._px(centres, a).tolist():
                cv2.circle(plane, (c[0], c[1]), r, 1, -1, cv2.LINE_8, SUBPIXEL_BITS)

    def render_lights(self, a: np.ndarray, states: np.ndarray, out: np.ndarray) -> None:
        if not len(states) or states.max() < 0:
            return
        pts = self._px(self._light_points, a)
        sl, owner = self._light_slices, self._light_owner
        poly_state = states[owner]
        for state, channel in LIGHT_CHANNEL.items():
            polys = [pts[sl[k] : sl[k + 1]] for k in np.nonzero(poly_state == state)[0]]
            if polys:
                cv2.fillPoly(out[channel], polys, 1, cv2.LINE_8, SUBPIXEL_BITS)

    def render_visibility(self, a: np.ndarray, polygon: np.ndarray, plane: np.ndarray) -> None:
        cv2.fillPoly(plane, [self._px(polygon, a)], 1, cv2.LINE_8, SUBPIXEL_BITS)

    def render(self, pose: np.ndarray, scene: Scene, out: np.ndarray | None = None) -> np.ndarray:
        """``(8, H, W)`` uint8: the 7 channels and the visibility plane (zeros without a polygon)
        of ``scene`` as seen from world ``pose`` ``(3,)``. The viewer's own box must not be in
        ``scene.boxes`` (docs/design.md section 2: it is not drawn)."""
        n = self.config.size
        if out is None:
            out = np.zeros((NUM_PLANES, n, n), np.uint8)
        else:
            out.fill(0)
        a = self.affine(pose)
        self.render_map(pose, out)
        self.render_boxes(a, scene.boxes, out[Channel.VEHICLE])
        self.render_circles(a, scene.circles, scene.circle_radius, out[Channel.PEDESTRIAN])
        self.render_lights(a, scene.lights, out)
        if scene.visibility is not None:
            vis = out[VISIBILITY]
            self.render_visibility(a, scene.visibility, vis)
            # perceived objects count as seen, although the rays stop at their surface
            np.bitwise_or(vis, out[Channel.VEHICLE], out=vis)
            np.bitwise_or(vis, out[Channel.PEDESTRIAN], out=vis)
        return out
