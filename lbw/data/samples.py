"""LbW and ego samples from a drive (docs/design.md section 3), and how good the estimates are.

Ego samples: at every frame with ``K`` future waypoints in the same segment, the ego's true pose
is the viewer, its route command and speed are the conditions, its true future positions the
labels. LbW samples: for every confirmed vehicle track and every frame in its span, the viewer is
the track's smoothed pose, speed and command are read off the track, and the labels are the
track's smoothed future positions in the track's frame. A candidate whose future is not tracked
far enough, whose track has a long gap, or whose command the track does not show is dropped, and
the reason counted.

The BEV itself is not stored: a sample names its frame, viewer pose, which detection is the
viewer itself (not drawn), and LbW samples draw the ego's box (the watched car sees the ego).
:class:`PerceivedScenes` turns that into a :class:`lbw.bev.render.Scene`.

Every sample also says whether its label brakes and whether the ego perceived why
(:mod:`lbw.data.hidden`: the region ahead of the viewer, its perceived fraction, the perceived and
the true cause).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, fields, replace

import numpy as np

from lbw.bev.render import BevRenderer, Scene
from lbw.data.causes import CauseConfig, CauseMap
from lbw.data.commands import JunctionMap, infer_command
from lbw.data.corridor import future_path
from lbw.data.drive import DriveLog, DriveTruth
from lbw.data.hidden import label_causes
from lbw.data.sample_arrays import EGO, LBW, Samples
from lbw.data.tracks import TrackHistory, track_histories
from lbw.geometry import box_corners, world_to_local, wrap_angle
from lbw.perception.ego import EgoPerception
from lbw.perception.lidar import HitKind
from lbw.sim.town import Town
from lbw.sim.vehicles import VehicleParams
from lbw.sim.world_types import DT


@dataclass(frozen=True)
class SampleConfig:
    waypoints: int = 5  # K
    waypoint_step: int = 5  # [frames] between waypoints (0.5 s)
    min_track_hits: int = 5  # observations before a track is watched
    max_gap: int = 5  # [frames] longest unobserved stretch allowed in a watched stretch
    smoothing_window: int = 5  # [frames] half-width of the track smoother
    command_horizon: int = 300  # [frames] of a track's past and future the command inference reads
    causes: CauseConfig = CauseConfig()  # what explains a braking label (dataset v3)

    @property
    def horizon(self) -> int:
        return self.waypoints * self.waypoint_step


class PerceivedScenes:
    """What the ego perceived at each frame of a drive, as :class:`Scene` s: its detections, the
    lights it saw and its visibility polygon. Box corners and polygons are computed once for the
    whole drive (rendering BEVs while training is the hot path)."""

    def __init__(self, log: DriveLog, perception: EgoPerception | None = None):
        self.log = log
        self.perception = p = perception or EgoPerception()  # the size priors of lbw.perception.ego.scene
        self.pedestrian_radius = p.pedestrian_radius
        self._is_vehicle = log.det_kind == HitKind.VEHICLE
        self._corners = box_corners(np.c_[log.det_xy, log.det_yaw], p.box_length, p.box_width)  # (D, 4, 2)
        self._ego_corners = box_corners(log.ego_pose, p.box_length, p.box_width)  # (T, 4, 2)
        self._visibility = log.visibility_polygons()  # (T, R, 2)

    def scene(self, frame: int, exclude: int = -1, draw_ego: bool = False) -> Scene:
        """The scene at ``frame`` without detection row ``exclude`` (the viewer itself), with the
        ego's own box when ``draw_ego`` (a watched car sees the ego)."""
        log = self.log
        det = np.arange(int(log.det_offset[frame]), int(log.det_offset[frame + 1]))
        det = det[det != exclude]
        boxes = self._corners[det[self._is_vehicle[det]]]
        if draw_ego:
            boxes = np.concatenate([boxes, self._ego_corners[frame : frame + 1]])
        peds = log.det_xy[det[~self._is_vehicle[det]]].astype(np.float64)
        return Scene(boxes, peds, self.pedestrian_radius, log.lights[frame], self._visibility[frame])

    def sample(self, samples: Samples, row: int) -> Scene:
        """The scene of sample ``row``: the viewer's own detection left out, the ego's box drawn
        for LbW samples."""
        return self.scene(
            int(samples.frame[row]), int(samples.exclude[row]), bool(samples.source[row] == LBW)
        )


def _unmarked(n: int) -> dict[str, np.ndarray]:
    """The cause fields of ``n`` samples before :func:`mark_causes` fills them."""
    return {
        "brakes": np.zeros(n, bool),
        "ahead_perceived": np.full(n, np.nan, np.float16),
        "cause": np.zeros(n, np.int8),
        "hidden_cause": np.zeros(n, bool),
        "true_cause": np.zeros(n, np.int8),
    }


def mark_causes(
    samples: Samples,
    future: np.ndarray,
    true_future: np.ndarray,
    log: DriveLog,
    truth: DriveTruth,
    town: Town,
    cfg: SampleConfig,
) -> Samples:
    """``samples`` with their cause fields (:func:`lbw.data.hidden.label_causes`); ``future``
    and ``true_future`` ``(S, V, 2)``: where each viewer drives next, tracked and true."""
    causes = label_causes(
        samples,
        future,
        true_future,
        log,
        truth,
        CauseMap.of(town, cfg.causes),
        dt=cfg.waypoint_step * DT,
        half_length=VehicleParams().length / 2,
        cfg=cfg.causes,
    )
    return replace(samples, **{f.name: getattr(causes, f.name) for f in fields(causes)})


def ego_samples(log: DriveLog, truth: DriveTruth, town: Town, cfg: SampleConfig) -> Samples:
    h, k = cfg.horizon, np.arange(1, cfg.waypoints + 1) * cfg.waypoint_step
    t = np.arange(log.frames - h)
    t = t[log.segment[t + h] == log.segment[t]]
    fut = log.ego_pose[t[:, None] + k[None, :], :2]  # (S, K, 2)
    wp = world_to_local(fut, log.ego_pose[t]).astype(np.float32)
    n = len(t)
    samples = Samples(
        t.astype(np.int32),
        np.full(n, EGO, np.int8),
        log.ego_pose[t],
        np.full(n, -1, np.int64),
        log.ego_speed[t].astype(np.float32),
        log.ego_command[t],
        wp,
        np.full(n, -1, np.int32),
        np.zeros(n, np.int32),
        log.ego_pose[t],
        log.ego_speed[t].astype(np.float32),
        log.ego_command[t],
        wp,
        np.ones(n, bool),
        **_unmarked(n),
    )
    restart = np.r_[False, np.diff(log.segment) != 0]  # the ego was moved: its path breaks
    path = future_path(log.ego_pose[:, :2], restart, 0, t, cfg.causes)
    return mark_causes(samples, path, path, log, truth, town, cfg)


def _track_samples(
    track: TrackHistory,
    log: DriveLog,
    truth: DriveTruth,
    junctions: JunctionMap,
    cfg: SampleConfig,
    drops: Counter,
) -> tuple[Samples, np.ndarray, np.ndarray] | None:
    """The samples of one track, and where the watched car drives next (tracked, true)."""
    h = cfg.horizon
    first, last = int(track.frames[0]), int(track.frames[-1])
    span = np.arange(first, last + 1)  # every frame of the track: the candidates
    xy, speed, yaw = track.smooth(span, cfg.smoothing_window)
    keep, commands = [], []
    for t in span:
        if t + h > last:
            drops["future_not_tracked"] += 1
            continue
        if log.segment[t + h] != log.segment[t]:
            drops["ego_respawned"] += 1
            continue
        if track.max_gap(int(t), int(t + h)) > cfg.max_gap:
            drops["track_gap"] += 1
            continue
        now = int(t - span[0])
        lo, hi = max(now - cfg.command_horizon, 0), min(now + cfg.command_horizon, len(span) - 1)
        cmd = infer_command(junctions, xy[lo : hi + 1], yaw[lo : hi + 1], now - lo)
        if cmd is None:
            drops["command_unknown"] += 1
            continue
        keep.append(int(t))
        commands.append(cmd)
    if not keep:
        return None
    frames = np.array(keep)
    i = frames - span[0]
    steps = np.arange(1, cfg.waypoints + 1) * cfg.waypoint_step
    pose = np.c_[xy[i], yaw[i]]
    wp = world_to_local(xy[i[:, None] + steps[None, :]], pose).astype(np.float32)
    # the viewer's own detection at t (if it was observed then) is not drawn
    obs = {int(f): int(r) for f, r in zip(track.frames, track.detection, strict=True)}
    exclude = np.array([obs.get(int(f), -1) for f in frames], np.int64)
    # truth: the vehicle behind most of the track's observations
    vals, counts = np.unique(track.truth, return_counts=True)
    v = int(vals[np.argmax(counts)])
    true_pose = truth.pose[frames, v].astype(np.float64)
    true_future = truth.pose[frames[:, None] + steps[None, :], v, :2].astype(np.float64)
    true_wp = world_to_local(true_future, true_pose).astype(np.float32)
    window = frames[:, None] + np.arange(1, h + 1)[None, :]
    valid = ~truth.jumped[window, v].any(axis=1)
    n = len(frames)
    # the track's path past the label: smoothed positions, broken where it went unobserved long
    gap = np.zeros(len(span), bool)
    for k in np.flatnonzero(np.diff(track.frames) > cfg.max_gap + 1):
        gap[track.frames[k] + 1 - first : track.frames[k + 1] - first] = True
    path = future_path(xy, gap, first, frames, cfg.causes)
    true_path = future_path(truth.pose[:, v, :2], truth.jumped[:, v], 0, frames, cfg.causes)
    samples = Samples(
        frames.astype(np.int32),
        np.full(n, LBW, np.int8),
        pose,
        exclude,
        speed[i].astype(np.float32),
        np.array(commands, np.int8),
        wp,
        np.full(n, track.id, np.int32),
        np.full(n, v, np.int32),
        true_pose,
        truth.speed[frames, v],
        truth.command[frames, v],
        true_wp,
        valid,
        **_unmarked(n),
    )
    return samples, path, true_path


def extract_samples(
    log: DriveLog, truth: DriveTruth, town: Town, cfg: SampleConfig
) -> tuple[Samples, Counter]:
    """The ego samples of a drive followed by its LbW samples, and the dropped LbW candidates by
    reason."""
    ego = ego_samples(log, truth, town, cfg)
    watched, drops = lbw_samples(log, truth, town, cfg)
    return Samples.concat([ego] + ([watched] if watched is not None else [])), drops


def lbw_samples(
    log: DriveLog, truth: DriveTruth, town: Town, cfg: SampleConfig
) -> tuple[Samples | None, Counter]:
    """LbW samples of every watched vehicle, and the counts of dropped candidates by reason."""
    junctions = JunctionMap(town)
    drops: Counter = Counter()
    parts = []
    for track in track_histories(log):
        if len(track.frames) < cfg.min_track_hits:
            drops["short_track"] += int(track.frames[-1] - track.frames[0] + 1)
            continue
        part = _track_samples(track, log, truth, junctions, cfg, drops)
        if part is not None:
            parts.append(part)
    if not parts:
        return None, drops
    samples = Samples.concat([p[0] for p in parts])
    path, true_path = (np.concatenate([p[k] for p in parts]) for k in (1, 2))
    return mark_causes(samples, path, true_path, log, truth, town, cfg), drops


def estimation_metrics(samples: Samples) -> dict[str, float]:
    """How good the LbW estimates are against the truth (valid samples only)."""
    m = (samples.source == LBW) & samples.truth_valid
    if not m.any():
        return {
            "command_accuracy": float("nan"),
            "speed_mae": float("nan"),
            "waypoint_ade": float("nan"),
            "waypoint_fde": float("nan"),
            "pose_error": float("nan"),
            "heading_error_deg": float("nan"),
        }
    err = np.linalg.norm(samples.waypoints[m] - samples.true_waypoints[m], axis=-1)  # (S, K)
    return {
        "command_accuracy": float((samples.command[m] == samples.true_command[m]).mean()),
        "speed_mae": float(np.abs(samples.speed[m] - samples.true_speed[m]).mean()),
        "waypoint_ade": float(err.mean()),
        "waypoint_fde": float(err[:, -1].mean()),
        "pose_error": float(np.linalg.norm(samples.pose[m, :2] - samples.true_pose[m, :2], axis=1).mean()),
        "heading_error_deg": float(
            np.degrees(np.abs(wrap_angle(samples.pose[m, 2] - samples.true_pose[m, 2]))).mean()
        ),
    }


def bev_iou(
    samples: Samples, scenes: PerceivedScenes, truth: DriveTruth, renderer: BevRenderer
) -> dict[str, float]:
    """Vehicle-channel IoU of the estimated BEV of each watched vehicle (in its tracked frame)
    against its true BEV (every other vehicle, ego included, from its true pose), pooled over
    samples, inside and outside the part of the grid the ego perceived."""
    idx = np.nonzero((samples.source == LBW) & samples.truth_valid)[0]
    n = renderer.config.size
    est, true = np.zeros((n, n), np.uint8), np.zeros((n, n), np.uint8)
    vis = np.zeros((n, n), np.uint8)
    inter = np.zeros(2)
    union = np.zeros(2)
    for s in idx:
        f, v = int(samples.frame[s]), int(samples.true_index[s])
        scene = scenes.sample(samples, int(s))
        est.fill(0)
        vis.fill(0)
        true.fill(0)
        a = renderer.affine(samples.pose[s])
        renderer.render_boxes(a, scene.boxes, est)
        if scene.visibility is not None:
            renderer.render_visibility(a, scene.visibility, vis)
        others = np.delete(truth.pose[f].astype(np.float64), v, axis=0)
        p = scenes.perception
        renderer.render_boxes(
            renderer.affine(samples.true_pose[s]), box_corners(others, p.box_length, p.box_width), true
        )
        for k, region in enumerate((vis > 0, vis == 0)):
            e, g = est[region] > 0, true[region] > 0
            inter[k] += (e & g).sum()
            union[k] += (e | g).sum()
    iou = np.where(union > 0, inter / np.maximum(union, 1), np.nan)
    return {
        "bev_iou_visible": float(iou[0]),
        "bev_iou_occluded": float(iou[1]),
        "bev_iou_samples": int(len(idx)),
    }
