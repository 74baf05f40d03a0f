"""Every vehicle's route in one padded table, so look-ahead is array indexing over vehicles.

Row ``i`` holds vehicle ``i``'s route points (``ROUTE_SPACING`` apart) from where it was last
rebased; ``progress[i]`` is its position along that row in points (fractional). Background
routes grow at the end (a new random goal) and drop their driven prefix when the row fills.
"""

from __future__ import annotations

import numpy as np

from lbw.sim._expert_kernel import project_progress
from lbw.sim.planner import COMMAND_LEAD, ROUTE_SPACING, Route

CAPACITY = 1536  # route points per vehicle row


class RouteTable:
    def __init__(self, n: int, capacity: int = CAPACITY):
        self.capacity = capacity
        self.xy = np.zeros((n, capacity, 2))
        self.yaw = np.zeros((n, capacity))
        self.curvature = np.zeros((n, capacity))
        self.command = np.zeros((n, capacity), np.int8)
        self.stop_group = np.full((n, capacity), -1, np.int32)
        self.yield_zone = np.full((n, capacity), -1, np.int32)
        self.junction = np.zeros((n, capacity), bool)
        self.lane = np.zeros((n, capacity), np.int32)
        self.size = np.zeros(n, np.int64)  # valid points per row
        self.progress = np.zeros(n)  # [points]
        self.last_lane = np.zeros(n, np.int64)  # lane id at the row's end (to extend from)

    def set(self, i: int, route: Route, progress: float = 0.0) -> None:
        n = min(len(route), self.capacity)
        self._write(i, 0, route, n)
        self.size[i] = n
        self.progress[i] = progress
        self.last_lane[i] = route.lanes[-1]

    def extend(self, i: int, route: Route) -> None:
        """Append ``route`` (which starts where row ``i`` ends) to row ``i``."""
        start = int(self.size[i]) - 1  # the shared point is overwritten
        need = start + len(route)
        if need > self.capacity:
            drop = max(int(self.progress[i]) - 4, 0)
            self._shift(i, drop)
            start -= drop
        n = min(len(route), self.capacity - start)
        self._write(i, start, route, n)
        self._carry_command_back(i, start, route)
        self.size[i] = start + n
        self.last_lane[i] = route.lanes[-1]

    def _carry_command_back(self, i: int, start: int, route: Route) -> None:
        """A route that begins just before a junction passage gives its command to the
        ``COMMAND_LEAD`` metres before the passage, and those lie on the row's earlier part."""
        passage = np.nonzero(route.junction)[0]
        if not len(passage) or route.command[passage[0]] == 0:
            return
        back = int(round(COMMAND_LEAD / ROUTE_SPACING)) - int(passage[0])
        if back > 0:
            seg = self.command[i, max(start - back, 0) : start]
            seg[seg == 0] = route.command[passage[0]]

    def _write(self, i: int, at: int, route: Route, n: int) -> None:
        sl = slice(at, at + n)
        self.xy[i, sl] = route.xy[:n]
        self.yaw[i, sl] = route.yaw[:n]
        self.curvature[i, sl] = route.curvature[:n]
        self.command[i, sl] = route.command[:n]
        self.stop_group[i, sl] = route.stop_group[:n]
        self.yield_zone[i, sl] = route.yield_zone[:n]
        self.junction[i, sl] = route.junction[:n]
        self.lane[i, sl] = route.lane[:n]

    def _shift(self, i: int, drop: int) -> None:
        if drop <= 0:
            return
        m = int(self.size[i]) - drop
        for arr in (
            self.xy,
            self.yaw,
            self.curvature,
            self.command,
            self.stop_group,
            self.yield_zone,
            self.junction,
            self.lane,
        ):
            arr[i, :m] = arr[i, drop : drop + m].copy()
        self.size[i] = m
        self.progress[i] -= drop

    def remaining(self) -> np.ndarray:
        """Route left ahead of each vehicle [points]."""
        return self.size - 1 - self.progress

    def update_progress(self, xy: np.ndarray, back: int = 2, ahead: int = 8) -> np.ndarray:
        """Project every vehicle's position ``(N, 2)`` onto its route near its last progress;
        returns the lateral distance [m] to the route."""
        return project_progress(np.ascontiguousarray(xy), self.xy, self.progress, self.size, back, ahead)
