"""Recording a sample of a collected drive: what the ego perceived and what it learns from.

Per frame of the first ``RecordConfig.drive_seconds`` of the drive: the ego's pose, its
detections (``world/vehicles``, ``world/pedestrians``: what it perceived, not the truth, which a
dataset does not keep), the lights it saw, its LiDAR visibility polygon, its BEV and visibility
map with its true future waypoints; and for the watched vehicles, each one's estimated BEV (drawn
from the ego's perception in the watched car's tracked frame), its visibility map, its observed
waypoints (its tracked future) and, given an ego-only model, its refurbished waypoints
``beta * observed + (1 - beta) * f_ego(estimated BEV)`` (the relabelling of
:func:`lbw.train.bc.refurbished_labels`). Watched vehicles fill ``RecordConfig.watched_slots``
slots: a track keeps its slot while it has samples, a free slot takes the nearest new track.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lbw.bev.render import NUM_PLANES, BevConfig, BevRenderer
from lbw.data.samples import EGO, LBW, PerceivedScenes
from lbw.data.store import StoredDataset
from lbw.geometry import local_to_world
from lbw.perception.lidar import HitKind
from lbw.record import streams as s
from lbw.record.blueprint import drive_blueprint
from lbw.sim.town import load_town
from lbw.sim.vehicles import VehicleParams
from lbw.sim.world_types import DT
from lbw.train.refurbish import refurbish

Progress = Callable[[float, str], None]
VISIBLE_OUTLINE = "world/visibility"  # the ego's LiDAR visibility polygon [m], world frame
WATCHED_BOXES = "world/watched"
WATCHED_PATHS = "world/watched/waypoints"


@dataclass(frozen=True)
class DriveSample:
    """Rows of the stored samples by frame: ``ego[t]`` the ego sample (-1 if none) and
    ``lbw[t]`` the LbW sample rows at frame t."""

    frames: np.ndarray  # (F,) int frames recorded
    ego: dict[int, int]
    lbw: dict[int, np.ndarray]


def sample_rows(data: StoredDataset, config: s.RecordConfig) -> DriveSample:
    samples = data.samples
    n = min(data.log.frames, int(round(config.drive_seconds / DT)))
    frames = np.arange(0, n, config.every)
    ego = {int(f): int(r) for r, f in enumerate(samples.frame) if samples.source[r] == EGO and f < n}
    rows = np.nonzero((samples.source == LBW) & (samples.frame < n))[0]
    by_frame: dict[int, np.ndarray] = {}
    if len(rows):
        order = rows[np.argsort(samples.frame[rows], kind="stable")]
        split = np.flatnonzero(np.diff(samples.frame[order])) + 1
        for part in np.split(order, split):
            by_frame[int(samples.frame[part[0]])] = part
    return DriveSample(frames, ego, by_frame)


def assign_slots(slots: list[int | None], present: dict[int, float]) -> list[int | None]:
    """Next slot contents: a track keeps its slot while ``present`` (track -> distance [m] to the
    ego); free slots take the nearest unslotted tracks."""
    out = [t if t is not None and t in present else None for t in slots]
    waiting = sorted((d, t) for t, d in present.items() if t not in out)
    for k in range(len(out)):
        if out[k] is None and waiting:
            out[k] = waiting.pop(0)[1]
    return out


class DriveRecorder:
    """Writes a sample of the drive in ``data`` to ``path`` (:func:`record_drive`)."""

    def __init__(
        self,
        data: StoredDataset,
        path: Path,
        config: s.RecordConfig | None = None,
        ego_model: Path | str | None = None,
    ):
        self.data, self.path = data, Path(path)
        self.config = cfg = config or s.RecordConfig()
        drive = data.meta["config"]["drive"]
        self.town = load_town(drive["town"])
        self.bev = BevConfig(**data.meta["config"]["bev"])
        self.renderer = BevRenderer(self.town, self.bev)
        self.scenes = PerceivedScenes(data.log)
        self.vehicle = VehicleParams()
        self.agent = _ego_model(ego_model, self.bev, cfg.watched_slots) if ego_model is not None else None
        rec_id = f"{data.meta['key']}-drive"
        self.rec = s.open_stream(self.path, rec_id, drive_blueprint(self.town, cfg.watched_slots), cfg)
        self._lights, self._light_owner = s.light_strips(self.town, self.bev)
        self.slots: list[int | None] = [None] * cfg.watched_slots
        self._planes = np.zeros((NUM_PLANES, self.bev.size, self.bev.size), np.uint8)
        self._static()

    def _static(self) -> None:
        rec, vp = self.rec, self.vehicle
        s.log_world_frame(rec)
        s.log_map(rec, self.town, self.config.map_px_per_m)
        s.log_light_outlines(rec, self._lights)
        s.log_box(rec, s.EGO_BOX, vp.length, vp.width, s.EGO_COLOR)
        s.log_follow_frame(rec)
        s.log_bev_contexts(rec, s.BEV, s.VISIBILITY_MAP)
        for k in range(self.config.watched_slots):
            s.log_bev_contexts(rec, s.watched_bev(k), s.watched_visibility(k))
        s.log_series_styles(rec, controls=False)  # a stored drive keeps no controls

    def log_frame(self, t: int, ego_row: int, lbw_rows: np.ndarray) -> None:
        rec, log = self.rec, self.data.log
        s.set_frame(rec, t, DT)
        self._log_perception(t)
        self.renderer.render(log.ego_pose[t], self.scenes.scene(t), self._planes)
        s.log_planes(rec, s.BEV, s.VISIBILITY_MAP, self._planes)
        if ego_row >= 0:
            wp = self.data.samples.waypoints[ego_row]
            s.log_bev_waypoints(rec, s.BEV_WAYPOINTS, wp, self.bev, s.WAYPOINT_COLOR, self.config)
            s.log_ego_path(rec, wp)
        else:
            s.clear(rec, s.BEV_WAYPOINTS)
            s.clear(rec, s.EGO_PATH)
        s.log_speed(rec, float(log.ego_speed[t]), None)
        s.log_command(rec, int(log.ego_command[t]))
        self._log_watched(t, lbw_rows)

    def _log_perception(self, t: int) -> None:
        rec, log, vp = self.rec, self.data.log, self.vehicle
        s.log_ego_pose(rec, log.ego_pose[t])
        det = slice(int(log.det_offset[t]), int(log.det_offset[t + 1]))
        vehicles = log.det_kind[det] == HitKind.VEHICLE
        poses = np.c_[log.det_xy[det], log.det_yaw[det]][vehicles]
        s.log_boxes(rec, s.VEHICLES, poses, vp.length, vp.width, s.VEHICLE_COLOR)
        s.log_pedestrians(rec, log.det_xy[det][~vehicles], self.scenes.pedestrian_radius)
        s.log_light_states(rec, log.lights[t], self._light_owner)
        polygon = log.visibility_polygons(t)
        s.log_outline(rec, VISIBLE_OUTLINE, np.concatenate([polygon, polygon[:1]]), s.VISIBLE_OUTLINE_COLOR)

    def _log_watched(self, t: int, rows: np.ndarray) -> None:
        rec, samples = self.rec, self.data.samples
        by_track = {int(samples.track[r]): int(r) for r in rows}
        ego_xy = self.data.log.ego_pose[t, :2]
        dist = {k: float(np.linalg.norm(samples.pose[r, :2] - ego_xy)) for k, r in by_track.items()}
        new = assign_slots(self.slots, dist)
        observed = samples.waypoints[rows]
        s.log_boxes(
            rec, WATCHED_BOXES, samples.pose[rows], self.vehicle.length, self.vehicle.width, s.WATCHED_COLOR
        )
        paths = np.concatenate(
            [samples.pose[rows, None, :2], local_to_world(observed, samples.pose[rows])], 1
        )
        s.log_world_paths(rec, WATCHED_PATHS, paths, s.WATCHED_COLOR)
        slotted = [(k, track, by_track[track]) for k, track in enumerate(new) if track is not None]
        for k, track in enumerate(new):
            if track is None and self.slots[k] is not None:
                s.clear(rec, s.watched(k))
            elif track is not None and track != self.slots[k]:
                s.log_text(rec, s.watched_track(k), f"track {track}")
        self.slots = new
        if not slotted:
            return
        planes = np.stack(
            [self.renderer.render(samples.pose[r], self.scenes.sample(samples, r)) for _, _, r in slotted]
        )
        refurbished = self._refurbished(planes, np.array([r for _, _, r in slotted]))
        for j, (k, _, r) in enumerate(slotted):
            s.log_planes(rec, s.watched_bev(k), s.watched_visibility(k), planes[j])
            wp = s.watched_waypoints(k)
            cfg = self.config
            s.log_bev_waypoints(rec, f"{wp}/observed", samples.waypoints[r], self.bev, s.OBSERVED_COLOR, cfg)
            if refurbished is not None:
                s.log_bev_waypoints(
                    rec, f"{wp}/refurbished", refurbished[j], self.bev, s.REFURBISHED_COLOR, cfg
                )

    def _refurbished(self, planes: np.ndarray, rows: np.ndarray) -> np.ndarray | None:
        """``(n, K, 2)`` refurbished waypoints [m] of sample ``rows`` (None without an ego model)."""
        if self.agent is None:
            return None
        samples, beta = self.data.samples, self.config.refurbish_beta
        pred = self.agent.predict(planes, samples.speed[rows], samples.command[rows].astype(np.int64))
        return refurbish(samples.waypoints[rows], pred, beta)

    def close(self) -> Path:
        s.close_stream(self.rec)
        return self.path


def _ego_model(path: Path | str, bev: BevConfig, batch: int):  # -> LearnedAgent (imports torch)
    from lbw.control.agent import LearnedAgent

    agent = LearnedAgent(path, inference_batch=max(1, batch))
    if agent.bev != bev:
        raise ValueError(f"ego model {path} was trained on BEV {agent.bev}, the dataset renders {bev}")
    return agent


def record_drive(
    data: StoredDataset,
    path: Path,
    config: s.RecordConfig | None = None,
    *,
    ego_model: Path | str | None = None,
    on_progress: Progress | None = None,
) -> Path:
    """Record the first ``config.drive_seconds`` of ``data``'s drive to ``path``; with
    ``ego_model`` (an ego-variant checkpoint) also the refurbished waypoints."""
    recorder = DriveRecorder(data, path, config, ego_model)
    rows = sample_rows(data, recorder.config)
    empty = np.zeros(0, np.int64)
    for i, t in enumerate(rows.frames.tolist()):
        recorder.log_frame(t, rows.ego.get(t, -1), rows.lbw.get(t, empty))
        if on_progress is not None and (i + 1) % 100 == 0:
            on_progress((i + 1) / len(rows.frames), f"recording frame {i + 1}/{len(rows.frames)}")
    return recorder.close()
