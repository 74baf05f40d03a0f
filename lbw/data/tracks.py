"""Track histories of one drive and their offline smoothing.

Collection is offline: when samples are extracted, each track's whole history is known. A track's
state at any frame is a local linear fit of its observed positions within ``window`` frames
(tricube weights; gaps are bridged by the same fit), its speed the fit's slope, its heading the
weighted circular mean of the detected headings. This is the "constant-velocity smoothing" of the
paper's tracking, run forwards and backwards.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lbw.data.drive import DriveLog
from lbw.perception.lidar import HitKind
from lbw.sim.world_types import DT


@dataclass(frozen=True)
class TrackHistory:
    """One track's observations, sorted by frame."""

    id: int
    frames: np.ndarray  # (n,) int frame indices
    xy: np.ndarray  # (n, 2) detected positions [m]
    yaw: np.ndarray  # (n,) detected headings [rad]
    detection: np.ndarray  # (n,) global detection row of each observation
    truth: np.ndarray  # (n,) true vehicle index of each observation (evaluation only)

    def max_gap(self, start: int, stop: int) -> int:
        """Longest run of frames without an observation in ``[start, stop]``."""
        f = self.frames[(self.frames >= start) & (self.frames <= stop)]
        if not len(f):
            return stop - start + 1
        edges = np.concatenate([[start - 1], f, [stop + 1]])
        return int(np.diff(edges).max() - 1)

    def smooth(self, query: np.ndarray, window: int = 5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions ``(Q, 2)`` [m], speeds ``(Q,)`` [m/s] and headings ``(Q,)`` [rad] at frames
        ``query`` ``(Q,)``."""
        d = self.frames[None, :].astype(np.float64) - np.asarray(query, dtype=np.float64)[:, None]  # (Q, n)
        u = np.abs(d) / (window + 1.0)
        w = np.where(u < 1.0, (1.0 - u**3) ** 3, 0.0)
        s0, s1, s2 = w.sum(1), (w * d).sum(1), (w * d * d).sum(1)
        t0, t1 = w @ self.xy, (w * d) @ self.xy  # (Q, 2)
        det = s0 * s2 - s1 * s1
        ok = det > 1e-9
        slope = np.where(
            ok[:, None], (s0[:, None] * t1 - s1[:, None] * t0) / np.where(ok, det, 1.0)[:, None], 0.0
        )
        pos = (t0 - slope * s1[:, None]) / np.maximum(s0, 1e-12)[:, None]
        speed = np.linalg.norm(slope, axis=1) / DT
        heading = np.arctan2(w @ np.sin(self.yaw), w @ np.cos(self.yaw))
        return pos, speed, heading


def track_histories(log: DriveLog, kind: HitKind = HitKind.VEHICLE) -> list[TrackHistory]:
    """The tracked detections of ``kind`` in a drive, grouped by track id."""
    frame = log.det_frame()
    rows = np.nonzero((log.det_kind == kind) & (log.det_track >= 0))[0]
    order = rows[np.lexsort((frame[rows], log.det_track[rows]))]
    if not len(order):  # nothing of that kind was tracked in the whole drive
        return []
    ids, starts = np.unique(log.det_track[order], return_index=True)
    return [
        TrackHistory(int(tid), frame[sel], log.det_xy[sel], log.det_yaw[sel], sel, log.det_truth[sel])
        for tid, sel in zip(ids, np.split(order, starts[1:]), strict=True)
    ]
