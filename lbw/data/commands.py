"""High-level commands of watched vehicles, inferred from their tracked motion and the map.

The planner gives a route the command of its next junction passage from ``COMMAND_LEAD`` metres
before the passage until it leaves it (``lbw.sim.planner``). For a watched vehicle we know no
route, only its tracked path, so we read the same thing off the path: where it enters and leaves
the next junction area (the connector and ring lanes of signalized junctions and roundabouts;
corners carry no command) and how much it turned in between.
"""

from __future__ import annotations

import numpy as np

from lbw.bev.render import fill_polygons
from lbw.geometry import offset_polyline
from lbw.sim.planner import COMMAND_LEAD, movement_for_turn
from lbw.sim.town import JunctionKind, LaneKind, Movement, Town


class JunctionMap:
    """Raster of the town's command-bearing junction areas (the strips of their connector and
    ring lanes, one lane wide), on the town's look-up grid."""

    def __init__(self, town: Town):
        self.grid = grid = town.grid
        self.mask = np.zeros(grid.drivable.shape, np.uint8)
        for lane in town.lanes:
            if lane.kind == LaneKind.ROAD or lane.junction is None:
                continue
            if town.junctions[lane.junction].kind == JunctionKind.CORNER:
                continue
            half = town.lane_width / 2
            strip = np.concatenate(
                [offset_polyline(lane.points, half), offset_polyline(lane.points, -half)[::-1]]
            )
            # one by one: the strips overlap, and one call over a list would leave overlaps empty
            fill_polygons(self.mask, [strip], grid.origin, grid.resolution, 1)

    def inside(self, xy: np.ndarray) -> np.ndarray:
        """``(...)`` bool: the points ``(..., 2)`` lie in a junction area."""
        rows, cols = self.grid.cells(xy)
        return self.mask[rows, cols] > 0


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
