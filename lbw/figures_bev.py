"""The paper's Fig. 2 for a real frame of a real drive (``lbw figure bev``): (a) the reference
top-down scene, (b) the ego's LiDAR rays, hits and detections, (c) the ego's BEV with the
visibility overlay and its future waypoints, (d) the estimated BEV of one watched vehicle (the ego's
box drawn in it) with that vehicle's tracked future waypoints.

:func:`dataset_figure` draws (b) to (d) from a stored dataset alone (its drive log and samples:
what the ego perceived, no simulator truth), for the dashboard's dataset page."""

from __future__ import annotations

import cv2
import numpy as np

from lbw.bev.palette import bev_rgb
from lbw.bev.render import VISIBILITY, BevConfig, BevRenderer
from lbw.data.drive import DriveConfig, drive
from lbw.data.samples import EGO, LBW, PerceivedScenes, SampleConfig, Samples, extract_samples
from lbw.data.store import StoredDataset
from lbw.figures import draw_agents, draw_lights, draw_town
from lbw.geometry import box_corners, local_to_pixel, local_to_world, world_to_local
from lbw.sim.town import load_town

PANEL = 384  # [px]


def bev_image(planes: np.ndarray, scale: int) -> np.ndarray:
    """Colour composite (BGR, for OpenCV) of BEV planes ``(8, H, W)`` in the palette the
    recordings use (``lbw.bev.palette``); cells the ego did not perceive are dimmed."""
    h, w = planes.shape[1:]
    img = bev_rgb(planes)[..., ::-1]
    dim = np.where(planes[VISIBILITY, ..., None] > 0, 1.0, 0.45)
    img = (img * dim).astype(np.uint8)
    return cv2.resize(img, (w * scale, h * scale), interpolation=cv2.INTER_NEAREST)


def _waypoints(img: np.ndarray, wp: np.ndarray, renderer: BevRenderer, scale: int, color) -> None:
    px = (local_to_pixel(wp, renderer.config.resolution, renderer.config.viewer) + 0.5) * scale
    for p in px:
        cv2.circle(img, (int(p[0]), int(p[1])), 5, color, -1, cv2.LINE_AA)


def _label(img: np.ndarray, text: str) -> None:
    cv2.rectangle(img, (0, 0), (img.shape[1], 26), (255, 255, 255), -1)
    cv2.putText(img, text, (6, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (20, 20, 20), 1, cv2.LINE_AA)


def _pick(samples: Samples, log) -> tuple[int, int]:
    """A frame whose watched vehicle is near the ego and moving (the clearest picture)."""
    lbw = np.nonzero(samples.source == LBW)[0]
    if not len(lbw):
        raise ValueError("no watched vehicle in this drive; try another seed or more seconds")
    dist = np.linalg.norm(samples.pose[lbw, :2] - log.ego_pose[samples.frame[lbw], :2], axis=1)
    ego_speed = log.ego_speed[samples.frame[lbw]]
    score = np.where((samples.speed[lbw] > 2.0) & (ego_speed > 3.0), 0.0, 100.0) + np.abs(dist - 12.0)
    s = int(lbw[np.argmin(score)])
    ego = np.nonzero((samples.source == EGO) & (samples.frame == samples.frame[s]))[0]
    if not len(ego):
        raise ValueError("the chosen frame has no ego sample")
    return int(ego[0]), s


def bev_figure(town_name: str = "Town01", seed: int = 0, seconds: float = 40.0) -> np.ndarray:
    cfg = DriveConfig(town=town_name, minutes=seconds / 60.0, seed=seed)
    log, truth = drive(cfg)
    town = load_town(town_name)
    samples, _ = extract_samples(log, truth, town, SampleConfig())
    e, j = _pick(samples, log)
    t = int(samples.frame[e])
    scenes = PerceivedScenes(log)
    now = scenes.scene(t)
    length, width = scenes.perception.box_length, scenes.perception.box_width
    renderer = BevRenderer(town)
    scale = PANEL // renderer.config.size
    # (a) and (b): north-up crops of the town around the ego
    ppm = PANEL / 48.0
    full, cv = draw_town(town, px_per_m=ppm)
    draw_lights(full, cv, town, truth.lights[t])
    poses = truth.pose[t].astype(np.float64)
    ref = full.copy()
    draw_agents(ref, cv, poses, length, width, ego=0, pedestrians=truth.ped_xy[t])
    outline = box_corners(samples.pose[j], length + 1.0, width + 1.0)
    cv2.polylines(ref, [cv.px(outline)], True, (200, 60, 200), 3, cv2.LINE_AA, shift=2)
    centre = cv.px(log.ego_pose[t, :2]) // 4
    x0, y0 = int(centre[0]) - PANEL // 2, int(centre[1]) - PANEL // 2

    def crop(img: np.ndarray) -> np.ndarray:
        pad = np.pad(img, ((PANEL, PANEL), (PANEL, PANEL), (0, 0)), constant_values=255)
        return pad[y0 + PANEL : y0 + 2 * PANEL, x0 + PANEL : x0 + 2 * PANEL].copy()

    a = crop(ref)
    rays = (full * 0.6).astype(np.uint8)
    ends = now.visibility
    assert ends is not None
    o = tuple(int(v) for v in cv.px(log.ego_pose[t, :2]))
    for p in cv.px(ends)[::2]:
        cv2.line(rays, o, (int(p[0]), int(p[1])), (90, 200, 250), 1, cv2.LINE_AA, shift=2)
    hit = log.lidar_ranges[t] < cfg.lidar.max_range - 1e-3
    for p in cv.px(ends[hit]):
        cv2.circle(rays, (int(p[0]), int(p[1])), 2 * 4, (255, 255, 255), -1, cv2.LINE_AA, shift=2)
    for c in now.boxes:
        cv2.polylines(rays, [cv.px(c)], True, (60, 230, 60), 2, cv2.LINE_AA, shift=2)
    draw_agents(rays, cv, log.ego_pose[t : t + 1], length, width, ego=0)
    b = crop(rays)
    _label(a, "(a) scene: ego red, watched car outlined")
    _label(b, "(b) LiDAR rays, hits, detections")
    return _row([a, b, *_bev_panels(renderer, scenes, samples, e, j, scale)])


def _bev_panels(
    renderer: BevRenderer, scenes: PerceivedScenes, samples: Samples, e: int, j: int, scale: int
) -> list[np.ndarray]:
    """(c) the ego's BEV of sample ``e`` with its waypoints, (d) the estimated BEV of watched
    sample ``j`` with its own and the ego's futures."""
    c = bev_image(renderer.render(samples.pose[e], scenes.sample(samples, e)), scale)
    _waypoints(c, samples.waypoints[e], renderer, scale, (40, 40, 230))
    d = bev_image(renderer.render(samples.pose[j], scenes.sample(samples, j)), scale)
    ego_in_j = world_to_local(local_to_world(samples.waypoints[e], samples.pose[e]), samples.pose[j])
    _waypoints(d, ego_in_j, renderer, scale, (40, 40, 230))
    _waypoints(d, samples.waypoints[j], renderer, scale, (200, 60, 200))
    for img in (c, d):  # the viewer, for orientation
        v = (np.array(renderer.config.viewer) * scale).astype(int)
        cv2.drawMarker(img, (int(v[0]), int(v[1])), (255, 255, 255), cv2.MARKER_TRIANGLE_UP, 14, 2)
    _label(c, "(c) ego BEV + visibility, ego waypoints")
    _label(d, "(d) watched car's estimated BEV, both futures")
    return [c, d]


def _row(panels: list[np.ndarray]) -> np.ndarray:
    gap = np.full((PANEL, 6, 3), 255, np.uint8)
    out = [panels[0]]
    for p in panels[1:]:
        out += [gap, p]
    return np.hstack(out)


def dataset_figure(data: StoredDataset) -> np.ndarray:
    """Fig. 2 (b)-(d) of a frame of a stored dataset, from what the ego perceived alone: its
    LiDAR rays and detections on the map around it, its BEV and a watched car's estimated BEV
    (the frame :func:`_pick` finds clearest)."""
    town = load_town(data.meta["config"]["drive"]["town"])
    log, samples = data.log, data.samples
    e, j = _pick(samples, log)
    t = int(samples.frame[e])
    scenes = PerceivedScenes(log)
    now = scenes.scene(t)
    renderer = BevRenderer(town, BevConfig(**data.meta["config"]["bev"]))
    scale = PANEL // renderer.config.size
    full, cv = draw_town(town, px_per_m=PANEL / 48.0)
    rays = (full * 0.6).astype(np.uint8)
    max_range = float(data.meta["config"]["drive"]["lidar"]["max_range"])
    ends = now.visibility
    assert ends is not None
    o = tuple(int(v) for v in cv.px(log.ego_pose[t, :2]))
    for p in cv.px(ends)[::2]:
        cv2.line(rays, o, (int(p[0]), int(p[1])), (90, 200, 250), 1, cv2.LINE_AA, shift=2)
    for p in cv.px(ends[log.lidar_ranges[t] < max_range - 1e-3]):
        cv2.circle(rays, (int(p[0]), int(p[1])), 2 * 4, (255, 255, 255), -1, cv2.LINE_AA, shift=2)
    for c in now.boxes:
        cv2.polylines(rays, [cv.px(c)], True, (60, 230, 60), 2, cv2.LINE_AA, shift=2)
    length, width = scenes.perception.box_length, scenes.perception.box_width
    draw_agents(rays, cv, log.ego_pose[t : t + 1], length, width, ego=0)
    outline = box_corners(samples.pose[j], length + 1.0, width + 1.0)
    cv2.polylines(rays, [cv.px(outline)], True, (200, 60, 200), 3, cv2.LINE_AA, shift=2)
    centre = cv.px(log.ego_pose[t, :2]) // 4
    x0, y0 = int(centre[0]) - PANEL // 2, int(centre[1]) - PANEL // 2
    pad = np.pad(rays, ((PANEL, PANEL), (PANEL, PANEL), (0, 0)), constant_values=255)
    b = pad[y0 + PANEL : y0 + 2 * PANEL, x0 + PANEL : x0 + 2 * PANEL].copy()
    _label(b, f"(b) t = {t * 0.1:.0f} s: LiDAR rays, hits, detections")
    return _row([b, *_bev_panels(renderer, scenes, samples, e, j, scale)])
