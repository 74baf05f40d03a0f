"""Rerun logging, one function per stream, and the entity paths they write (docs/recording.md).

Entity paths mirror the world. ``world/...`` is in world metres (x east, y north): a flip of y at
``world`` turns it into the viewer's 2D convention (y down), so the map comes out north up.
``ego/...`` and ``watched/<slot>/...`` are BEV pixel spaces: the planes as segmentation images
(class = channel + 1, named by an annotation context) with waypoints drawn over them in pixel
coordinates. Static data (the map, the route, box outlines, annotation contexts, series styles)
is logged once. Every function takes the :class:`rerun.RecordingStream` explicitly, so several
episodes can record side by side in one process.

This module, :mod:`lbw.record.blueprint` and :mod:`lbw.record.verify` are the only places that
touch the rerun SDK's API.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from lbw.bev.palette import BEV_COLORS, EMPTY_COLOR, RGB, class_ids
from lbw.bev.render import NUM_CHANNELS, VISIBILITY, BevConfig, Channel, map_raster
from lbw.figures import draw_town
from lbw.geometry import box_corners, local_to_pixel
from lbw.sim.lights import LightState
from lbw.sim.town import Town

FRAME = "frame"  # sequence timeline: the step index
SIM_TIME = "sim_time"  # duration timeline [s]

WORLD = "world"
MAP = "world/map"
ROUTE = "world/route"
LIGHTS = "world/lights"
VEHICLES = "world/vehicles"
PEDESTRIANS = "world/pedestrians"
EGO_POSE = "world/ego"  # Transform3D: the ego frame (x forward, y left) in the world
EGO_BOX = "world/ego/box"
EGO_PATH = "world/ego/waypoints"  # in the ego frame [m]
EGO = "ego"
BEV = "ego/bev"
BEV_WAYPOINTS = "ego/bev/waypoints"
VISIBILITY_MAP = "ego/visibility"
CONTROLS = "ego/controls"
SPEED = "ego/speed"
COMMAND = "ego/command"
EVENTS = "ego/events"
FOLLOW = "world/ego/follow"  # below the ego: screen right = ego right, screen up = ego forward


def watched(slot: int) -> str:
    """Root of a watched-vehicle slot in drive recordings: a BEV pixel space like ``ego``."""
    return f"watched/{slot}"


def watched_bev(slot: int) -> str:
    return f"watched/{slot}/bev"


def watched_waypoints(slot: int) -> str:
    return f"watched/{slot}/bev/waypoints"  # .../observed and .../refurbished


def watched_visibility(slot: int) -> str:
    return f"watched/{slot}/visibility"


def watched_track(slot: int) -> str:
    return f"watched/{slot}/track"  # which track fills the slot (text)


VISIBILITY_COLORS: tuple[RGB, RGB] = ((45, 45, 50), (205, 230, 255))  # not perceived, perceived
LIGHT_COLORS: dict[int, RGB] = {
    LightState.RED: (225, 45, 45),
    LightState.YELLOW: (240, 210, 40),
    LightState.GREEN: (60, 200, 70),
}
UNSEEN_LIGHT: RGB = (120, 120, 120)
# colour by light state + 1 (-1 = not perceived)
LIGHT_TABLE = np.array([UNSEEN_LIGHT] + [LIGHT_COLORS.get(k, UNSEEN_LIGHT) for k in range(3)], np.uint8)
EGO_COLOR: RGB = (0, 215, 255)  # cyan: apart from the red of the signals
VEHICLE_COLOR: RGB = (40, 90, 200)
WATCHED_COLOR: RGB = (240, 140, 20)
PEDESTRIAN_COLOR: RGB = (250, 150, 30)
WAYPOINT_COLOR: RGB = (255, 60, 200)
OBSERVED_COLOR: RGB = (255, 255, 255)
REFURBISHED_COLOR: RGB = (255, 60, 200)
ROUTE_COLOR: RGB = (180, 60, 200)
VISIBLE_OUTLINE_COLOR: RGB = (30, 110, 220)  # the ego's LiDAR visibility polygon in the world
CONTROL_SERIES = (("steer", (60, 140, 240)), ("throttle", (60, 200, 70)), ("brake", (225, 45, 45)))
SPEED_SERIES = (("speed", (40, 120, 230)), ("target", (255, 60, 200)))


@dataclass(frozen=True)
class RecordConfig:
    """What a recording holds and how often."""

    application_id: str = "lbw"
    every: int = 1  # [steps] log every n-th step
    map_px_per_m: float = 2.0  # [px / m] of the town image logged once
    drive_seconds: float = 60.0  # [s] simulated: the sample of a collected drive that is recorded
    watched_slots: int = 2  # watched vehicles shown side by side in a drive recording
    refurbish_beta: float = 0.5  # beta of the refurbished waypoints recorded beside the observed ones
    waypoint_radius: float = 1.2  # [px] of waypoint markers in the BEV
    line_radius: float = 0.4  # [px] of waypoint lines in the BEV
    # the SDK batches rows into chunks until one of these is reached (or the file closes); each
    # chunk repeats its schema (~1 KiB), so one chunk per row would be most of the file
    flush_bytes: int = 4 << 20  # [bytes] uncompressed
    flush_rows: int = 1000
    flush_seconds: float = 3600.0  # [s] wall clock

    def __post_init__(self) -> None:
        if self.every < 1:
            raise ValueError(f"every must be >= 1 step, got {self.every}")
        if self.drive_seconds <= 0:
            raise ValueError(f"drive_seconds must be > 0, got {self.drive_seconds}")


def open_stream(
    path: Path, recording_id: str, blueprint: rrb.Blueprint, config: RecordConfig
) -> rr.RecordingStream:
    """A stream that writes ``path`` (no viewer), with ``blueprint`` as the file's default layout
    and only our two timelines (no wall-clock ``log_time`` / ``log_tick``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    batcher = rr.ChunkBatcherConfig(
        flush_tick=config.flush_seconds, flush_num_bytes=config.flush_bytes, flush_num_rows=config.flush_rows
    )
    rec = rr.RecordingStream(
        config.application_id, recording_id=recording_id, send_properties=False, batcher_config=batcher
    )
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    rec.save(path, default_blueprint=blueprint)
    return rec


def close_stream(rec: rr.RecordingStream) -> None:
    """Flush and write the footer: the file is complete when this returns."""
    rec.flush()
    rec.disconnect()  # drops the file sink, which writes the footer (the chunk manifest)


def set_frame(rec: rr.RecordingStream, frame: int, dt: float) -> None:
    rec.set_time(FRAME, sequence=frame)
    rec.set_time(SIM_TIME, duration=frame * dt)


def _rgb(color: RGB) -> list[int]:
    return list(color)


def closed(polygons: np.ndarray) -> np.ndarray:
    """Polygons ``(B, P, 2)`` as closed strips ``(B, P + 1, 2)``."""
    return np.concatenate([polygons, polygons[:, :1]], axis=1)


# ---- static ------------------------------------------------------------------------------------


def log_world_frame(rec: rr.RecordingStream) -> None:
    """World metres with y up, shown by the 2D views' y-down convention: flip y once."""
    flip = rr.Transform3D(mat3x3=[[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])
    rec.log(WORLD, flip, static=True)


_TOWN_PNG: dict[tuple[str, str, float], bytes] = {}


def town_image(town: Town, px_per_m: float) -> bytes:
    """PNG of the town map (north up) as drawn for the figures (made once per town and scale)."""
    key = (town.name, town.source, px_per_m)
    if key not in _TOWN_PNG:
        img, _ = draw_town(town, px_per_m=px_per_m)
        ok, png = cv2.imencode(".png", img)  # the figure is BGR, as imencode expects
        if not ok:
            raise RuntimeError("PNG encoding of the town map failed")
        _TOWN_PNG[key] = png.tobytes()
    return _TOWN_PNG[key]


def log_map(rec: rr.RecordingStream, town: Town, px_per_m: float) -> None:
    """The town image, placed by a transform from its pixels to world metres (static)."""
    x0, _, _, y1 = town.bounds
    k = 1.0 / px_per_m
    # pixel (u, v) -> world (x0 + u k, y1 - v k)
    place = rr.Transform3D(translation=[x0, y1, 0.0], mat3x3=[[k, 0.0, 0.0], [0.0, -k, 0.0], [0.0, 0.0, 1.0]])
    rec.log(MAP, place, static=True)
    png = town_image(town, px_per_m)
    rec.log(MAP, rr.EncodedImage(contents=png, media_type="image/png", draw_order=-10.0), static=True)


def log_follow_frame(rec: rr.RecordingStream) -> None:
    """:data:`FOLLOW` in the ego frame: screen (u, v) -> ego (x, y) = (-v, -u) [m] (static)."""
    m = [[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    rec.log(FOLLOW, rr.Transform3D(mat3x3=m), static=True)


def log_route(rec: rr.RecordingStream, xy: np.ndarray) -> None:
    """The ego's route ``(P, 2)`` [m] (static)."""
    rec.log(ROUTE, rr.LineStrips2D([xy], radii=0.5, colors=[_rgb(ROUTE_COLOR)], draw_order=1.0), static=True)


def light_strips(town: Town, bev: BevConfig) -> tuple[list[np.ndarray], np.ndarray]:
    """Outlines of every signal's area (as drawn in the BEV light channels) and the light group
    of each outline."""
    raster = map_raster(town, bev.resolution, bev.light_length, bev.light_width)
    strips, owner = [], []
    for g, shapes in enumerate(raster.light_shapes):
        for p in shapes:
            strips.append(np.concatenate([p, p[:1]]))
            owner.append(g)
    return strips, np.array(owner, np.int64)


def log_light_outlines(rec: rr.RecordingStream, strips: list[np.ndarray]) -> None:
    rec.log(LIGHTS, rr.LineStrips2D(strips, radii=0.35, draw_order=2.0), static=True)


def log_box(rec: rr.RecordingStream, path: str, length: float, width: float, color: RGB) -> None:
    """A box outline centred on the origin of ``path``'s frame (static)."""
    corners = box_corners(np.zeros(3), length, width)[None]
    rec.log(
        path, rr.LineStrips2D(closed(corners), radii=0.25, colors=[_rgb(color)], draw_order=5.0), static=True
    )


def annotation(classes: list[tuple[int, str, RGB]]) -> rr.AnnotationContext:
    return rr.AnnotationContext([rr.AnnotationInfo(id=i, label=name, color=c) for i, name, c in classes])


BEV_CLASSES = [(0, "empty", EMPTY_COLOR)] + [(int(c) + 1, c.name.lower(), BEV_COLORS[c]) for c in Channel]
VISIBILITY_CLASSES = [(0, "not perceived", VISIBILITY_COLORS[0]), (1, "perceived", VISIBILITY_COLORS[1])]


def log_bev_contexts(rec: rr.RecordingStream, bev: str, visibility: str) -> None:
    """Name the 7 BEV channels (class = channel + 1) and the visibility classes (static)."""
    rec.log(bev, annotation(BEV_CLASSES), static=True)
    rec.log(visibility, annotation(VISIBILITY_CLASSES), static=True)


def log_series_styles(rec: rr.RecordingStream, controls: bool = True) -> None:
    """Names and colours of the time series (static)."""
    for path, series in ((CONTROLS, CONTROL_SERIES), (SPEED, SPEED_SERIES))[0 if controls else 1 :]:
        names, colors = zip(*series, strict=True)
        rec.log(path, rr.SeriesLines(names=list(names), colors=[_rgb(c) for c in colors]), static=True)
    points = rr.SeriesPoints(names=["command"], colors=[[240, 140, 20]], marker_sizes=[2.0])
    rec.log(COMMAND, points, static=True)


# ---- per frame ---------------------------------------------------------------------------------


composite_bev = class_ids  # the recordings' segmentation ids: the palette's classes


def log_planes(rec: rr.RecordingStream, bev: str, visibility: str, planes: np.ndarray) -> None:
    """The 7 BEV channels of ``planes`` ``(8, H, W)`` uint8 as one segmentation image, and the
    visibility plane as another."""
    assert planes.shape[0] > NUM_CHANNELS
    rec.log(bev, rr.SegmentationImage(composite_bev(planes), draw_order=0.0))
    rec.log(visibility, rr.SegmentationImage(planes[VISIBILITY].astype(np.uint8), draw_order=0.0))


def bev_pixels(points: np.ndarray, bev: BevConfig) -> np.ndarray:
    """Viewer-frame points ``(..., 2)`` [m] to rerun image coordinates (pixel centres at +0.5)."""
    return local_to_pixel(points, bev.resolution, bev.viewer) + 0.5


def log_bev_waypoints(
    rec: rr.RecordingStream, path: str, waypoints: np.ndarray, bev: BevConfig, color: RGB, cfg: RecordConfig
) -> None:
    """Waypoints ``(K, 2)`` [m] in the viewer frame as points and a line from the viewer."""
    px = bev_pixels(np.concatenate([np.zeros((1, 2)), waypoints]), bev)
    rec.log(path, rr.LineStrips2D([px], radii=cfg.line_radius, colors=[_rgb(color)], draw_order=10.0))
    rec.log(path, rr.Points2D(px[1:], radii=cfg.waypoint_radius, colors=[_rgb(color)], draw_order=11.0))


def log_ego_pose(rec: rr.RecordingStream, pose: np.ndarray) -> None:
    """The ego frame in the world: ``pose`` (3,) [m, m, rad]."""
    yaw = float(pose[2])
    rec.log(
        EGO_POSE,
        rr.Transform3D(
            translation=[float(pose[0]), float(pose[1]), 0.0],
            rotation=rr.RotationAxisAngle(axis=[0.0, 0.0, 1.0], radians=yaw),
        ),
    )


def log_ego_path(rec: rr.RecordingStream, waypoints: np.ndarray) -> None:
    """Predicted waypoints ``(K, 2)`` [m] in the ego frame, drawn in the world view."""
    pts = np.concatenate([np.zeros((1, 2)), waypoints])
    rec.log(EGO_PATH, rr.LineStrips2D([pts], radii=0.3, colors=[_rgb(WAYPOINT_COLOR)], draw_order=8.0))
    rec.log(EGO_PATH, rr.Points2D(pts[1:], radii=0.6, colors=[_rgb(WAYPOINT_COLOR)], draw_order=9.0))


def log_world_paths(rec: rr.RecordingStream, path: str, paths: np.ndarray, color: RGB) -> None:
    """Polylines ``(n, P, 2)`` [m] in the world (e.g. watched cars' observed futures)."""
    rec.log(path, rr.LineStrips2D(paths, radii=0.25, colors=[_rgb(color)], draw_order=7.0))


def log_outline(rec: rr.RecordingStream, path: str, strip: np.ndarray, color: RGB) -> None:
    """One closed outline ``(P, 2)`` [m] (e.g. the ego's visibility polygon)."""
    rec.log(path, rr.LineStrips2D([strip], radii=0.15, colors=[_rgb(color)], draw_order=3.0))


def log_boxes(
    rec: rr.RecordingStream, path: str, poses: np.ndarray, length: float, width: float, color: RGB
) -> None:
    """Box outlines of vehicles at ``poses`` (N, 3) [m, m, rad]."""
    corners = list(closed(box_corners(poses, length, width))) if len(poses) else []
    rec.log(path, rr.LineStrips2D(corners, radii=0.25, colors=[_rgb(color)], draw_order=4.0))


def log_pedestrians(rec: rr.RecordingStream, xy: np.ndarray, radius: float) -> None:
    rec.log(PEDESTRIANS, rr.Points2D(xy, radii=radius, colors=[_rgb(PEDESTRIAN_COLOR)], draw_order=4.0))


def log_light_states(rec: rr.RecordingStream, states: np.ndarray, owner: np.ndarray) -> None:
    """Colours of the static light outlines from the light groups' states ``(G,)`` (-1 unseen)."""
    colors = (
        LIGHT_TABLE[np.clip(states[owner].astype(np.int64) + 1, 0, 3)] if len(owner) else np.zeros((0, 3))
    )
    rec.log(LIGHTS, rr.LineStrips2D.from_fields(colors=colors))


def log_controls(rec: rr.RecordingStream, control: np.ndarray) -> None:
    """(steer, throttle, brake) as three series of one entity."""
    rec.log(CONTROLS, rr.Scalars(np.asarray(control, np.float64)))


def log_speed(rec: rr.RecordingStream, speed: float, target: float | None) -> None:
    """Speed and the controller's target speed [m/s] (target NaN when there is none)."""
    rec.log(SPEED, rr.Scalars([speed, np.nan if target is None else target]))


def log_command(rec: rr.RecordingStream, command: int) -> None:
    rec.log(COMMAND, rr.Scalars([float(command)]))


def log_event(rec: rr.RecordingStream, text: str, level: str = "WARN") -> None:
    rec.log(EVENTS, rr.TextLog(text, level=level))


def clear(rec: rr.RecordingStream, path: str) -> None:
    """Nothing at ``path`` (and below) from this frame on."""
    rec.log(path, rr.Clear(recursive=True))


def log_text(rec: rr.RecordingStream, path: str, text: str) -> None:
    rec.log(path, rr.TextDocument(text))
