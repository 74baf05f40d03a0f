"""One ego drive as the ego perceived it, frame by frame, plus the truth kept for evaluation.

The expert drives vehicle 0 (the ego) on random routes that grow as it drives, among expert
traffic. Every frame (10 Hz) the ego casts its LiDAR, detects vehicles and pedestrians, reads
the lights it can see and updates its tracker. Detections are stored flat, with ``det_offset``
pointing at each frame's rows. When the ego is respawned out of a deadlock the drive starts a new
``segment`` and the tracker starts afresh. The ego is also moved to a random free spot every
``relocate_every`` seconds: one car's random routes revisit the same loops, and a drive that
starts afresh in many places covers the town's bends and junctions in both directions (a single
60-minute Town01 drive had one left bend under follow-lane against 294 right ones).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from lbw.artifacts import OMIT_DEFAULT
from lbw.perception.detection import DetectionConfig
from lbw.perception.ego import EgoPerception, perceive
from lbw.perception.lidar import LidarConfig
from lbw.perception.tracker import Tracker, TrackerConfig
from lbw.sim.maneuvers import adaptation_split
from lbw.sim.world import World
from lbw.sim.world_types import DT, Traffic, WorldConfig

RESPAWN_JUMP = 3.0  # [m] a vehicle moving this far in one step was respawned


@dataclass(frozen=True)
class DriveConfig:
    town: str = "Town01"
    minutes: float = 10.0  # simulated
    seed: int = 0
    traffic: Traffic = Traffic.DENSE
    relocate_every: float = 120.0  # [s] simulated; the ego restarts somewhere random (0 = never)
    # the ego keeps off the town's held-out maneuvers (lbw.sim.maneuvers: Town03 adaptation data)
    held_out: bool = field(default=False, metadata=OMIT_DEFAULT)
    lidar: LidarConfig = LidarConfig()
    detection: DetectionConfig = DetectionConfig()
    tracker: TrackerConfig = TrackerConfig()

    @property
    def frames(self) -> int:
        return int(round(self.minutes * 60.0 / DT))

    @property
    def perception(self) -> EgoPerception:
        """How the ego perceives in this drive (its LiDAR and detection configs, the default
        size priors): what models trained on the drive perceive with (their checkpoints)."""
        return EgoPerception(lidar=self.lidar, detection=self.detection)


@dataclass(frozen=True)
class DriveLog:
    """Arrays over frames ``(T, ...)`` and over detections ``(D, ...)``."""

    ego_pose: np.ndarray  # (T, 3) [m, m, rad]
    ego_speed: np.ndarray  # (T,) [m/s]
    ego_command: np.ndarray  # (T,) int8 route command
    segment: np.ndarray  # (T,) int32 continuous-drive index
    lidar_ranges: np.ndarray  # (T, R) float16 [m], ray r at yaw ego_yaw + 2 pi r / R
    lights: np.ndarray  # (T, G) int8 perceived light states, -1 = not seen
    det_offset: np.ndarray  # (T + 1,) int64: frame t's detections are rows det_offset[t]:det_offset[t+1]
    det_xy: np.ndarray  # (D, 2) [m]
    det_yaw: np.ndarray  # (D,) [rad]
    det_kind: np.ndarray  # (D,) int8 HitKind
    det_track: np.ndarray  # (D,) int32 track id, -1 for detections the tracker did not match
    det_truth: np.ndarray  # (D,) int32 true object index (evaluation only)

    @property
    def frames(self) -> int:
        return len(self.ego_pose)

    def det_frame(self) -> np.ndarray:
        """``(D,)`` the frame of every detection."""
        return np.repeat(np.arange(self.frames), np.diff(self.det_offset))

    def visibility_polygons(self, frames: int | np.ndarray | slice = slice(None)) -> np.ndarray:
        """``(..., R, 2)`` the ego's visibility polygons at ``frames`` (a frame gives ``(R, 2)``),
        world [m]: the LiDAR's ray end points in ray order."""
        pose = self.ego_pose[frames]
        r = self.lidar_ranges[frames].astype(np.float64)
        yaw = pose[..., 2:3] + np.arange(r.shape[-1]) * (2 * np.pi / r.shape[-1])
        return pose[..., None, :2] + r[..., None] * np.stack([np.cos(yaw), np.sin(yaw)], -1)


@dataclass(frozen=True)
class DriveTruth:
    """What the simulator knows, for evaluation: every vehicle at every frame."""

    pose: np.ndarray  # (T, N, 3) float32
    speed: np.ndarray  # (T, N) float32
    command: np.ndarray  # (T, N) int8 route command at the vehicle's position
    jumped: np.ndarray  # (T, N) bool: respawned into this frame
    ped_xy: np.ndarray  # (T, P, 2) float32 pedestrian positions [m]
    lights: np.ndarray  # (T, G) int8 true light states


def drive(
    config: DriveConfig, on_progress: Callable[[float, str], None] | None = None
) -> tuple[DriveLog, DriveTruth]:
    """Run the drive; ``on_progress(fraction, message)`` is called every 100 frames."""
    cfg = config
    town_world = WorldConfig(town=cfg.town, traffic=cfg.traffic, seed=cfg.seed)
    world = World(town_world)  # no separate ego: vehicle 0 is one of the expert's cars
    if world.n < 1:
        raise ValueError(f"{cfg.town} with {cfg.traffic} traffic has no vehicle to drive")
    if cfg.held_out:
        held, allowed = adaptation_split(world.town.name)
        if not held:
            raise ValueError(f"{cfg.town} has no held-out maneuvers (only Town03 has an adaptation split)")
        world.confine(0, allowed)
    rng = np.random.default_rng([cfg.seed, 17])
    tracker = Tracker(cfg.tracker)
    n_frames, n = cfg.frames, world.n
    g = len(world.town.light_groups)
    ego_pose = np.zeros((n_frames, 3))
    ego_speed = np.zeros(n_frames)
    ego_command = np.zeros(n_frames, np.int8)
    segment = np.zeros(n_frames, np.int32)
    ranges = np.zeros((n_frames, cfg.lidar.rays), np.float16)  # 3 cm steps at 40 m
    lights = np.zeros((n_frames, g), np.int8)
    det_offset = np.zeros(n_frames + 1, np.int64)
    parts: list[tuple[np.ndarray, ...]] = []
    truth_pose = np.zeros((n_frames, n, 3), np.float32)
    truth_speed = np.zeros((n_frames, n), np.float32)
    truth_command = np.zeros((n_frames, n), np.int8)
    jumped = np.zeros((n_frames, n), bool)
    ped_xy = np.zeros((n_frames, world.peds.count, 2), np.float32)
    true_lights = np.zeros((n_frames, g), np.int8)
    prev = world.pose[:, :2].copy()
    seg = 0
    relocate = int(round(cfg.relocate_every / DT)) if cfg.relocate_every > 0 else 0
    perception = cfg.perception
    for t in range(n_frames):
        relocated = bool(relocate and t > 0 and t % relocate == 0 and world.respawn(0))
        world.step()
        moved = np.linalg.norm(world.pose[:, :2] - prev, axis=1) > RESPAWN_JUMP
        moved[0] |= relocated
        prev = world.pose[:, :2].copy()
        if moved[0]:
            seg += 1
            tracker.reset()
        seen = perceive(world, rng, perception)
        lidar, det = seen.lidar, seen.detections
        tracks = tracker.update(det)
        track_of = np.full(len(det), -1, np.int32)
        matched = tracks.detection >= 0
        track_of[tracks.detection[matched]] = tracks.id[matched]
        parts.append((det.xy, det.yaw, det.kind, track_of, det.truth))
        det_offset[t + 1] = det_offset[t] + len(det)
        ego_pose[t] = world.pose[0]
        ego_speed[t] = world.speed[0]
        cmd = world.route_commands()
        ego_command[t] = cmd[0]
        segment[t] = seg
        ranges[t] = lidar.ranges
        lights[t] = seen.lights
        truth_pose[t] = world.pose
        truth_speed[t] = world.speed
        truth_command[t] = cmd
        jumped[t] = moved
        ped_xy[t] = world.peds.xy
        true_lights[t] = world.light_states
        if on_progress is not None and (t + 1) % 100 == 0:
            on_progress((t + 1) / n_frames, f"driving {t + 1}/{n_frames} frames")
    cat = [np.concatenate([p[i] for p in parts]) for i in range(5)]  # frames >= 1: parts is not empty
    log = DriveLog(
        ego_pose,
        ego_speed,
        ego_command,
        segment,
        ranges,
        lights,
        det_offset,
        cat[0].reshape(-1, 2),
        cat[1],
        cat[2].astype(np.int8),
        cat[3].astype(np.int32),
        cat[4].astype(np.int32),
    )
    return log, DriveTruth(truth_pose, truth_speed, truth_command, jumped, ped_xy, true_lights)
