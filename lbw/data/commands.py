"""High-level commands of watched vehicles, inferred from their tracked motion and the map.

The planner gives a route the command of its next junction passage from ``COMMAND_LEAD`` metres
before the passage until it leaves it (``lbw.sim.planner``). For a watched vehicle we know no
route, only its tracked path, so we read the same thing off the path: where it enters and leaves
the next junction area (the connector and ring lanes of signalized junctions and roundabouts;
corners carry no command) and how much it turned in between.
"""

from __future__ import annotations

import cv2
import numpy as np

from lbw.geometry import offset_polyline
from lbw.sim.planner import COMMAND_LEAD, movement_for_turn
from lbw.sim.town import JunctionKind, LaneKind, Movement, Town


class JunctionMap:
    """Raster of the town's command-bearing junction areas (the strips of their connector and
    ring lanes, one lane wide)."""

    def __init__(self, town: Town, resolution: float = 0.25):
        x0, y0, x1, y1 = town.bounds
        self.origin = np.array([x0, y0])
        self.resolution = resolution
        h, w = int(np.ceil((y1 - y0) / resolution)), int(np.ceil((x1 - x0) / resolution))
        self.mask = np.zeros((h, w), np.uint8)
        polys = []
        for lane in town.lanes:
            if lane.kind == LaneKind.ROAD or lane.junction is None:
                continue
            if town.junctions[lane.junction].kind == JunctionKind.CORNER:
                continue
            half = town.lane_width / 2
            strip = np.concatenate(
                [offset_polyline(lane.points, half), offset_polyline(lane.points, -half)[::-1]]
            )
            polys.append(np.round(((strip - self.origin) / resolution - 0.5) * 4).astype(np.int32))
        if polys:
            for p in polys:  # one by one: strips overlap, and fillPoly of a list uses even-odd
                cv2.fillPoly(self.mask, [p], 1, cv2.LINE_8, 2)

    def inside(self, xy: np.ndarray) -> np.ndarray:
        """``(...)`` bool: the points ``(..., 2)`` lie in a junction area."""
        ij = np.floor((np.asarray(xy) - self.origin) / self.resolution).astype(np.int64)
        h, w = self.mask.shape
        ok = (ij[..., 0] >= 0) & (ij[..., 0] < w) & (ij[..., 1] >= 0) & (ij[..., 1] < h)
        out = np.zeros(ij.shape[:-1], bool)
        out[ok] = self.mask[ij[..., 1][ok], ij[..., 0][ok]] > 0
        return out


def infer_command(
    junctions: JunctionMap,
    xy: np.ndarray,
    yaw: np.ndarray,
    now: int,
    lead: float = COMMAND_LEAD,
    probe_step: float = 0.5,
) -> int | None:
    """The command at index ``now`` of a tracked path ``xy`` ``(n, 2)`` with headings ``yaw``
    ``(n,)`` (past and future, one entry per frame), or ``None`` when the path does not show it
    (it starts inside a junction, or stops before leaving the junction it is about to enter)."""
    inside = junctions.inside(xy)
    # distances as the crow flies: a stopped car's jitter would add up along the path, and the
    # last metres before a junction are straight
    dist = np.linalg.norm(xy - xy[now], axis=1)
    if inside[now]:
        before = np.nonzero(~inside[:now])[0]
        if not len(before):
            return None
        k_in, entry = int(before[-1]), now
    else:
        ahead = np.nonzero(inside[now:])[0]
        if not len(ahead):
            # no junction on the tracked path; the map says whether one lies within the lead
            probe = xy[now] + np.arange(0.0, lead + probe_step, probe_step)[:, None] * np.array(
                [np.cos(yaw[now]), np.sin(yaw[now])]
            )
            if dist[now:].max() >= lead or not junctions.inside(probe).any():
                return int(Movement.FOLLOW)
            return None
        entry = now + int(ahead[0])
        if dist[entry] > lead:
            return int(Movement.FOLLOW)
        k_in = entry - 1
    after = np.nonzero(~inside[entry:])[0]
    if not len(after):
        return None
    k_out = entry + int(after[0])
    return int(movement_for_turn(float(yaw[k_out] - yaw[k_in])))
