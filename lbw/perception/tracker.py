"""Multi-object tracking of per-frame detections (vehicles and pedestrians).

Each track carries a constant-velocity Kalman filter on ``(x, y, vx, vy)`` [m, m/s] with
piecewise-constant white-acceleration process noise (std ``accel_noise``) and position
measurements (std ``position_noise`` per axis). Vehicle headings are filtered apart, on the unit
circle: ``yaw += a * wrap(measured - yaw)`` with ``a = heading_smoothing``. Pedestrian detections
carry no heading, so a pedestrian's yaw is the direction of its filtered velocity while it moves
faster than ``PEDESTRIAN_MOVING`` and otherwise keeps its last value.

Per frame: every track is predicted ``dt`` ahead; the cost of a (track, detection) pair is the
Euclidean distance between the predicted position and the detection, infeasible when the kinds
differ or the distance exceeds ``gate``; ``linear_sum_assignment`` gives the optimal one-to-one
assignment, of which only the feasible pairs are kept. Matched tracks get a Kalman update
(``gap = 0``); unmatched tracks coast on their prediction (``gap += 1``) and are deleted once
``gap > max_coast``; each unmatched detection starts a track at velocity 0 with std
``init_velocity_std``. Its birth counts as its first hit; a track is confirmed at ``confirm_hits``.
Ids are consecutive from 0 and never reused. New tracks of one frame are created in the canonical
order (kind, x, y) of their detections, so that the result does not depend on detection order (up
to exact ties). Nothing is random, and ``Detections.truth`` is never read.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from lbw.geometry import wrap_angle
from lbw.perception.detection import Detections
from lbw.perception.lidar import HitKind

PEDESTRIAN_MOVING = 0.3  # [m/s] above this a pedestrian's yaw follows its velocity
_INFEASIBLE = 1e6  # cost of a pair that may not be matched (far above any gated distance)


@dataclass(frozen=True)
class TrackerConfig:
    dt: float = 0.1  # [s] frame period
    gate: float = 3.0  # [m] max distance between a predicted track position and its detection
    max_coast: int = 10  # [frames] an unmatched track is deleted when its gap exceeds this
    confirm_hits: int = 2  # matches (birth included) after which a track is confirmed
    position_noise: float = 0.15  # [m] measurement std per axis
    accel_noise: float = 3.0  # [m/s^2] white-acceleration process noise std
    heading_smoothing: float = 0.5  # weight of a new heading measurement
    init_velocity_std: float = 5.0  # [m/s] velocity std of a new track (velocity 0)


@dataclass(frozen=True)
class Tracks:
    """Live tracks after an update, sorted by id; arrays ``(M, ...)``."""

    id: np.ndarray  # (M,) int64
    kind: np.ndarray  # (M,) int64 HitKind
    xy: np.ndarray  # (M, 2) filtered position, world [m]
    velocity: np.ndarray  # (M, 2) world [m/s]
    speed: np.ndarray  # (M,) [m/s]
    yaw: np.ndarray  # (M,) [rad]
    gap: np.ndarray  # (M,) int64 frames since the last matched detection (0: matched now)
    hits: np.ndarray  # (M,) int64 matched detections, birth included
    age: np.ndarray  # (M,) int64 frames since birth
    detection: np.ndarray  # (M,) int64 index into this frame's detections, -1 when coasting
    confirmed: np.ndarray  # (M,) bool

    def __len__(self) -> int:
        return len(self.id)


@dataclass(frozen=True)
class _Bank:
    """Internal state of the live tracks; arrays ``(N, ...)`` sorted by id."""

    id: np.ndarray  # (N,) int64
    kind: np.ndarray  # (N,) int64
    x: np.ndarray  # (N, 4) (x, y, vx, vy) [m, m/s]
    cov: np.ndarray  # (N, 4, 4) covariance of x
    yaw: np.ndarray  # (N,) [rad]
    gap: np.ndarray  # (N,) int64 [frames]
    hits: np.ndarray  # (N,) int64
    age: np.ndarray  # (N,) int64 [frames]

    def select(self, mask: np.ndarray) -> _Bank:
        return _Bank(*(getattr(self, f.name)[mask] for f in fields(self)))

    def extend(self, other: _Bank) -> _Bank:
        return _Bank(*(np.concatenate([getattr(self, f.name), getattr(other, f.name)]) for f in fields(self)))

    @staticmethod
    def empty() -> _Bank:
        i = np.zeros(0, np.int64)
        return _Bank(i, i, np.zeros((0, 4)), np.zeros((0, 4, 4)), np.zeros(0), i, i, i)


def cv_model(dt: float, accel_noise: float) -> tuple[np.ndarray, np.ndarray]:
    """Transition ``F`` (4, 4) and process noise ``Q`` (4, 4) of the constant-velocity model."""
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt
    g = np.array([[dt**2 / 2, 0.0], [0.0, dt**2 / 2], [dt, 0.0], [0.0, dt]])  # acceleration -> state
    return f, accel_noise**2 * g @ g.T


def kf_update(x: np.ndarray, cov: np.ndarray, z: np.ndarray, noise: float) -> tuple[np.ndarray, np.ndarray]:
    """Kalman update of states ``(N, 4)``, covariances ``(N, 4, 4)`` with positions ``z`` (N, 2) [m]."""
    s = cov[:, :2, :2] + noise**2 * np.eye(2)  # (N, 2, 2) innovation covariance
    gain = np.linalg.solve(s, cov[:, :2, :]).transpose(0, 2, 1)  # (N, 4, 2) = P H^T S^-1
    x = x + np.einsum("nij,nj->ni", gain, z - x[:, :2])
    cov = cov - gain @ cov[:, :2, :]
    return x, 0.5 * (cov + cov.transpose(0, 2, 1))


def associate(
    track_xy: np.ndarray, track_kind: np.ndarray, det_xy: np.ndarray, det_kind: np.ndarray, gate: float
) -> tuple[np.ndarray, np.ndarray]:
    """Optimal one-to-one (track, detection) index pairs ``(P,), (P,)`` of the same kind, at most
    ``gate`` [m] apart, minimising total distance."""
    if len(track_xy) == 0 or len(det_xy) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    dist = np.linalg.norm(track_xy[:, None, :] - det_xy[None, :, :], axis=-1)  # (N, D) [m]
    feasible = (dist <= gate) & (track_kind[:, None] == det_kind[None, :])
    rows, cols = linear_sum_assignment(np.where(feasible, dist, _INFEASIBLE))
    ok = feasible[rows, cols]
    return rows[ok].astype(np.int64), cols[ok].astype(np.int64)


class Tracker:
    """Tracks detections frame after frame; see the module docstring."""

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config or TrackerConfig()
        self._f, self._q = cv_model(self.config.dt, self.config.accel_noise)
        self._next_id = 0
        self.reset()

    def reset(self) -> None:
        """Forget every track. Ids keep counting: they are unique over the tracker's life, so a
        drive's segments never share one."""
        self._bank = _Bank.empty()

    def update(self, detections: Detections) -> Tracks:
        cfg, b = self.config, self._bank
        det_kind = np.asarray(detections.kind, np.int64)
        x = b.x @ self._f.T
        cov = self._f @ b.cov @ self._f.T + self._q
        rows, cols = associate(x[:, :2], b.kind, detections.xy, det_kind, cfg.gate)
        x[rows], cov[rows] = kf_update(x[rows], cov[rows], detections.xy[cols], cfg.position_noise)
        yaw = b.yaw.copy()
        headed = b.kind[rows] != HitKind.PEDESTRIAN  # pedestrian detections carry no heading
        r, c = rows[headed], cols[headed]
        yaw[r] = wrap_angle(yaw[r] + cfg.heading_smoothing * wrap_angle(detections.yaw[c] - yaw[r]))
        matched = np.zeros(len(b.id), bool)
        matched[rows] = True
        detection = np.full(len(b.id), -1, np.int64)
        detection[rows] = cols
        gap = np.where(matched, 0, b.gap + 1)
        keep = gap <= cfg.max_coast
        bank = _Bank(b.id, b.kind, x, cov, yaw, gap, b.hits + matched, b.age + 1).select(keep)
        born = np.setdiff1d(np.arange(len(detections)), cols)
        born = born[np.lexsort((detections.xy[born, 1], detections.xy[born, 0], det_kind[born]))]
        self._bank = _pedestrian_yaw(bank.extend(self._birth(detections, det_kind, born)))
        return self._snapshot(np.concatenate([detection[keep], born]))

    def _birth(self, detections: Detections, det_kind: np.ndarray, idx: np.ndarray) -> _Bank:
        """New tracks ``(B, ...)`` at detections ``idx`` (B,), in that order."""
        cfg, n = self.config, len(idx)
        ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._next_id += n
        x = np.concatenate([detections.xy[idx], np.zeros((n, 2))], axis=1)
        var = np.array([cfg.position_noise**2] * 2 + [cfg.init_velocity_std**2] * 2)
        cov = np.broadcast_to(np.diag(var), (n, 4, 4)).copy()
        yaw = np.asarray(wrap_angle(detections.yaw[idx]), np.float64)
        zero = np.zeros(n, np.int64)
        return _Bank(ids, det_kind[idx], x, cov, yaw, zero, zero + 1, zero)

    def _snapshot(self, detection: np.ndarray) -> Tracks:
        b = self._bank
        velocity = b.x[:, 2:].copy()
        return Tracks(
            id=b.id.copy(),
            kind=b.kind.copy(),
            xy=b.x[:, :2].copy(),
            velocity=velocity,
            speed=np.linalg.norm(velocity, axis=1),
            yaw=b.yaw.copy(),
            gap=b.gap.copy(),
            hits=b.hits.copy(),
            age=b.age.copy(),
            detection=detection,
            confirmed=b.hits >= self.config.confirm_hits,
        )


def _pedestrian_yaw(bank: _Bank) -> _Bank:
    """Point moving pedestrians' yaw along their filtered velocity."""
    v = bank.x[:, 2:]
    moving = (bank.kind == HitKind.PEDESTRIAN) & (np.linalg.norm(v, axis=1) > PEDESTRIAN_MOVING)
    yaw = np.where(moving, np.arctan2(v[:, 1], v[:, 0]), bank.yaw)
    return replace(bank, yaw=yaw)
