"""What explains a braking label (:class:`Cause`), the constants of the region ahead of a viewer
and of what counts in it (:class:`CauseConfig`), and a town's signals and crossings as the labelling
reads them (:class:`CauseMap`). :mod:`lbw.data.hidden` labels samples with them."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import cv2
import numpy as np

from lbw.sim.town import Town, TownGrid


class Cause(enum.IntEnum):
    """What explains a braking label: the nearest of these in the corridor ahead."""

    NONE = 0
    VEHICLE = 1
    PEDESTRIAN = 2
    LIGHT = 3
    BEND = 4  # the path ahead bends too sharply for the current speed (the map shows it)


@dataclass(frozen=True)
class CauseConfig:
    # the region ahead: reach(v) = margin + v * headway + v^2 / (2 * decel) beyond the front bumper
    decel: float = 2.5  # [m/s^2] about the IDM's braking deceleration sqrt(accel * comfort_decel)
    headway: float = 1.5  # [s] the expert's 1 s headway and 0.5 s: IDM brakes before the gap is due
    margin: float = 4.0  # [m] at rest: the expert's 2 m standstill gap, and as much again
    path_step: int = 5  # [frames] between the future positions the corridor follows
    path_horizon: int = 400  # [frames] of future followed (40 s: through a wait at a red light)
    min_chord: float = 1.0  # [m] shortest chord that sets the direction beyond the last position
    path_spacing: float = 2.0  # [m] between the corridor path's vertices
    # what is in it (the expert's own corridor widths, ExpertConfig)
    vehicle_reach: float = 2.2  # [m] a vehicle's front, centre or rear point this close to the path
    pedestrian_reach: float = 2.6  # [m] a pedestrian, or a point of an occupied crossing
    on_crossing: float = 1.0  # [m] a pedestrian this close to a crossing's road part occupies it
    behind: float = 0.5  # [m] objects this far behind the front bumper still count
    stop_line_slack: float = 0.5  # [m] a path passing this close beyond a stop line's end crosses it
    light_heading: float = math.radians(60.0)  # [rad] path vs the signal's approach heading
    bend_lat_accel: float = 2.0  # [m/s^2] a bend explains braking when its speed at this lateral
    # acceleration (ExpertConfig.max_lat_accel) is ``slow_by`` below the current speed
    # how much of it the ego perceived
    step: float = 1.0  # [m] between the corridor's sample points along its path
    lateral: float = 1.0  # [m] side lines of sample points (the lane is 3.5 m wide)
    mostly_hidden: float = 0.5  # a corridor perceived less than this is "mostly not perceived"
    # the label
    slow_by: float = 1.5  # [m/s] it brakes when its final speed is this far below the speed ...
    standing: float = 0.5  # [m/s] ... or below this


@dataclass(frozen=True)
class CauseMap:
    """What of the town can explain a stop: signals (arrays over light groups ``(G, ...)``) and
    pedestrian crossings (``(C, ...)``), with a raster of the crossings' road parts (a pedestrian
    there occupies the crossing; the expert then stops for all of it)."""

    stop_a: np.ndarray  # (G, 2) [m] one end of each signal's stop line
    stop_b: np.ndarray  # (G, 2) [m] the other end
    stop_heading: np.ndarray  # (G,) [rad] direction of travel of the approach
    stop_movement: np.ndarray  # (G,) int8 Movement the signal controls
    cross_points: np.ndarray  # (C, K, 2) [m] points every metre or less along each crossing
    cross_valid: np.ndarray  # (C, K) bool (crossings differ in length)
    grid: TownGrid  # the town's raster geometry (origin, resolution)
    crossing_cells: np.ndarray  # (H, W) int16 crossing whose road part is within ``on_crossing``
    # of the cell, -1 none

    @staticmethod
    def of(town: Town, cfg: CauseConfig) -> CauseMap:
        g = town.light_groups
        return CauseMap.build(
            np.array([x.stop_line for x in g], np.float64).reshape(-1, 2, 2),
            np.array([x.heading for x in g], np.float64),
            np.array([int(x.movement) for x in g], np.int8),
            np.array([c.points for c in town.crossings], np.float64).reshape(-1, 2, 2),
            town.grid,
            town.sidewalk_width,
            cfg,
        )

    @staticmethod
    def build(
        stop_lines: np.ndarray,
        stop_heading: np.ndarray,
        stop_movement: np.ndarray,
        crossings: np.ndarray,
        grid: TownGrid,
        sidewalk_width: float,
        cfg: CauseConfig,
    ) -> CauseMap:
        """From stop lines ``(G, 2, 2)`` [m] with their approach headings and movements ``(G,)``
        and crossings ``(C, 2, 2)`` [m] (sidewalk to sidewalk, ``sidewalk_width`` [m] wide)."""
        cross = crossings
        length = np.hypot(*(cross[:, 1] - cross[:, 0]).T)
        k = int(np.ceil(length.max(initial=0.0))) + 1  # like the expert's obstacle points
        f = np.minimum(np.arange(k)[None, :] / np.maximum(np.ceil(length), 1.0)[:, None], 1.0)  # (C, K)
        points = cross[:, :1] + f[..., None] * (cross[:, 1:] - cross[:, :1])
        valid = np.arange(k)[None, :] <= np.ceil(length)[:, None]
        # occupancy is read on the road part only: a crossing ends mid-sidewalk, where walkers pass
        u = (cross[:, 1] - cross[:, 0]) / np.maximum(length, 1e-9)[:, None]
        trim = np.minimum(sidewalk_width / 2, length / 2)[:, None]
        road = np.stack([cross[:, 0] + trim * u, cross[:, 1] - trim * u], 1)
        cells = np.full(grid.drivable.shape, -1, np.int16)
        ends = np.round((road - grid.origin) / grid.resolution - 0.5).astype(np.int32)  # cell centres
        thickness = max(int(round(2 * cfg.on_crossing / grid.resolution)), 1)
        for c, (a, b) in enumerate(ends):  # OpenCV points are (col, row) = (x, y) cells
            cv2.line(cells, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), c, thickness)
        return CauseMap(
            stop_lines[:, 0],
            stop_lines[:, 1],
            np.asarray(stop_heading, np.float64),
            np.asarray(stop_movement, np.int8),
            points,
            valid,
            grid,
            cells,
        )
