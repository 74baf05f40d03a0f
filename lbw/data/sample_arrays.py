"""The arrays of a collection's training samples (:class:`Samples`) and their sources: what
:mod:`lbw.data.samples` extracts, :mod:`lbw.data.hidden` labels and :mod:`lbw.data.store` keeps."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

EGO, LBW = 0, 1  # a sample's source: the ego's own, or a watched vehicle's


@dataclass(frozen=True)
class Samples:
    """Arrays over samples ``(S, ...)``. ``true_*`` are the simulator's truth, for evaluation."""

    frame: np.ndarray  # (S,) int32
    source: np.ndarray  # (S,) int8 EGO or LBW
    pose: np.ndarray  # (S, 3) viewer pose the BEV is drawn from [m, m, rad]
    exclude: np.ndarray  # (S,) int64 detection row of the viewer itself (not drawn), -1 if none
    speed: np.ndarray  # (S,) float32 [m/s]
    command: np.ndarray  # (S,) int8
    waypoints: np.ndarray  # (S, K, 2) float32 [m], viewer frame
    track: np.ndarray  # (S,) int32 track id, -1 for ego samples
    true_index: np.ndarray  # (S,) int32 vehicle index
    true_pose: np.ndarray  # (S, 3)
    true_speed: np.ndarray  # (S,) float32
    true_command: np.ndarray  # (S,) int8
    true_waypoints: np.ndarray  # (S, K, 2) float32, in the vehicle's true frame
    truth_valid: np.ndarray  # (S,) bool: the true vehicle was not respawned within the horizon
    # why the label brakes (lbw.data.hidden); perceived = what the ego perceived at ``frame``
    brakes: np.ndarray  # (S,) bool: the label slows down or stands
    ahead_perceived: np.ndarray  # (S,) float16 fraction of the region ahead the ego perceived
    cause: np.ndarray  # (S,) int8 hidden.Cause: the nearest perceived cause in the region ahead
    hidden_cause: np.ndarray  # (S,) bool: brakes, and no perceived cause
    true_cause: np.ndarray  # (S,) int8 hidden.Cause in the true region ahead (simulator truth)

    def __len__(self) -> int:
        return len(self.frame)

    @staticmethod
    def concat(parts: list[Samples]) -> Samples:
        return Samples(*(np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(Samples)))
