"""Pedestrians: walk the sidewalk rings, cross at crosswalks on their light, a few cross elsewhere.

Each pedestrian is on a closed sidewalk ring (walking or waiting at a crossing) or on a crossing.
Walking is vectorised; decisions happen only when someone reaches a crossing's end (rare).
Crosswalks open for pedestrians while their approach's vehicle light is red; unsignalled and
mid-block crossings need a gap: no vehicle within ``gap_radius`` of the crossing.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from lbw.sim import _ped_kernel
from lbw.sim._ped_kernel import advance, crossing_points, may_cross, ring_positions
from lbw.sim.town import Town


class PedMode(enum.IntEnum):
    WALK = _ped_kernel.WALK
    WAIT = _ped_kernel.WAIT
    CROSS = _ped_kernel.CROSS


@dataclass(frozen=True)
class PedestrianConfig:
    speed_range: tuple[float, float] = (1.0, 1.6)  # [m/s]
    cross_probability: float = 0.5  # at each marked crosswalk end
    jaywalker_fraction: float = 0.1  # these also use unmarked mid-block crossings
    jaywalk_probability: float = 0.5
    gap_radius: float = 25.0  # [m] no vehicle this close to the crossing before crossing without a light
    signal_gap_radius: float = 6.0  # [m] even on their light, no vehicle this close to the crossing
    radius: float = 0.3  # [m] body radius
    clearance_ahead: float = 3.0  # [m] a crossing pedestrian stops for a vehicle point this close ahead
    clearance_side: float = 1.5  # [m] ... and this close sideways


class Pedestrians:
    """Vectorised pedestrian state. ``xy`` ``(P, 2)`` [m] and ``yaw`` ``(P,)`` are updated by
    :meth:`step`."""

    def __init__(self, town: Town, count: int, config: PedestrianConfig, rng: np.random.Generator):
        self.town, self.config, self.rng = town, config, rng
        rings = town.sidewalk_rings
        self.ring_n = np.array([len(r) for r in rings], np.int64)
        self.ring_offset = np.concatenate([[0], np.cumsum(self.ring_n)[:-1]]).astype(np.int64)
        self.ring_len = np.array([np.linalg.norm(r - np.roll(r, -1, axis=0), axis=1).sum() for r in rings])
        self.ring_step = self.ring_len / np.maximum(self.ring_n, 1)  # [m] between ring points
        self.ring_pts = np.vstack(rings) if rings else np.zeros((0, 2))
        # crossing ends per ring, sorted by s: (s, crossing id, which end)
        self.ends: list[np.ndarray] = []
        for k in range(len(rings)):
            rows = [(c.ring_s[e], c.id, e) for c in town.crossings for e in (0, 1) if c.rings[e] == k]
            self.ends.append(np.array(sorted(rows), dtype=np.float64).reshape(-1, 3))
        self._cross_a = np.array([c.points[0] for c in town.crossings]).reshape(-1, 2)
        self._cross_b = np.array([c.points[1] for c in town.crossings]).reshape(-1, 2)
        # the light groups gating each crossing, padded with -1: (C, max groups)
        width = max([len(c.light_groups) for c in town.crossings] + [1])
        self._cross_groups = np.full((len(town.crossings), width), -1, np.int64)
        for c in town.crossings:
            self._cross_groups[c.id, : len(c.light_groups)] = c.light_groups
        n = count if rings else 0
        weights = self.ring_len / self.ring_len.sum() if rings else None
        self.ring = rng.choice(len(rings), size=n, p=weights) if n else np.zeros(0, np.int64)
        self.s = rng.uniform(0, 1, n) * self.ring_len[self.ring] if n else np.zeros(0)
        self.dir = rng.choice([-1.0, 1.0], size=n)
        self.speed = rng.uniform(*config.speed_range, n)
        self.jaywalker = rng.uniform(size=n) < config.jaywalker_fraction
        self.mode = np.zeros(n, np.int64)
        self.crossing = np.full(n, -1, np.int64)
        self.cross_t = np.zeros(n)  # [m] along the crossing
        self.cross_from = np.zeros(n, np.int64)  # which end of the crossing they started from
        self.target = np.zeros(n)  # s of the next crossing end in the walking direction
        self.xy = np.zeros((n, 2))
        self.yaw = np.zeros(n)
        for i in range(n):
            self._retarget(i)
        self._update_xy()

    @property
    def count(self) -> int:
        return len(self.s)

    def _retarget(self, i: int) -> None:
        """Set the next crossing end ahead of pedestrian ``i`` on its ring (or a full lap)."""
        ends = self.ends[self.ring[i]]
        length = self.ring_len[self.ring[i]]
        s = self.s[i]
        if len(ends) == 0:
            self.target[i] = s + self.dir[i] * length
            return
        if self.dir[i] > 0:
            k = np.searchsorted(ends[:, 0], s + 0.6, side="left")
            self.target[i] = ends[k, 0] if k < len(ends) else ends[0, 0] + length
        else:
            k = np.searchsorted(ends[:, 0], s - 0.6, side="right") - 1
            self.target[i] = ends[k, 0] if k >= 0 else ends[-1, 0] - length

    def _update_xy(self) -> None:
        ring_positions(
            self.mode,
            self.ring,
            self.s,
            self.dir,
            self.ring_offset,
            self.ring_n,
            self.ring_step,
            self.ring_len,
            self.ring_pts,
            self.xy,
            self.yaw,
        )

    def step(self, dt: float, light_states: np.ndarray, vehicle_points: np.ndarray) -> None:
        """Advance by ``dt`` [s]. ``vehicle_points`` ``(K, 2)``: points along every vehicle's
        centre line (front, centre, rear), which pedestrians keep clear of."""
        if self.count == 0:
            return
        c = self.config
        vehicle_points = np.ascontiguousarray(vehicle_points, dtype=np.float64).reshape(-1, 2)
        arrived, finished = advance(
            dt,
            self.mode,
            self.s,
            self.dir,
            self.speed,
            self.target,
            self.cross_t,
            self.crossing,
            self.cross_from,
            self._cross_a,
            self._cross_b,
            self.xy,
            self.yaw,
            vehicle_points,
            c.clearance_ahead,
            c.clearance_side,
        )
        for i in np.nonzero(finished)[0]:
            self._finish_crossing(int(i))
        for i in np.nonzero(arrived)[0]:
            self._arrive(int(i))
        lights = light_states.astype(np.int64) if light_states.size else np.full(1, 2, np.int64)
        go = may_cross(
            self.mode,
            self.crossing,
            self._cross_a,
            self._cross_b,
            self._cross_groups,
            lights,
            vehicle_points,
            c.signal_gap_radius,
            c.gap_radius,
        )
        self.mode[go] = PedMode.CROSS
        self.cross_t[go] = 0.0
        self._update_xy()

    def _arrive(self, i: int) -> None:
        ring = self.ring[i]
        length = self.ring_len[ring]
        self.s[i] = self.target[i] % length
        ends = self.ends[ring]
        if len(ends) == 0:
            self._retarget(i)
            return
        k = int(np.argmin(np.abs((ends[:, 0] - self.s[i] + length / 2) % length - length / 2)))
        crossing = self.town.crossings[int(ends[k, 1])]
        p = (
            self.config.cross_probability
            if crossing.marked
            else (self.config.jaywalk_probability if self.jaywalker[i] else 0.0)
        )
        if self.rng.uniform() < p:
            self.mode[i] = PedMode.WAIT
            self.crossing[i] = crossing.id
            self.cross_from[i] = int(ends[k, 2])
        else:
            self._retarget(i)

    def crossing_calls(self, num_groups: int) -> np.ndarray:
        """``(G,)`` bool: someone waits at a crosswalk gated by that light group."""
        calls = np.zeros(num_groups, bool)
        groups = self._cross_groups[self.crossing[self.mode == PedMode.WAIT]].ravel()
        calls[groups[groups >= 0]] = True
        return calls

    def obstacle_points(self) -> tuple[np.ndarray, np.ndarray]:
        """Points drivers must keep out of, with the pedestrian each belongs to: every
        pedestrian's position, plus the whole crossing of those on one (a driver stops before an
        occupied crosswalk, not on it)."""
        return crossing_points(self.mode, self.crossing, self._cross_a, self._cross_b, self.xy)

    def _finish_crossing(self, i: int) -> None:
        crossing = self.town.crossings[self.crossing[i]]
        end = 1 - self.cross_from[i]
        self.ring[i] = crossing.rings[end]
        self.s[i] = crossing.ring_s[end]
        self.dir[i] = self.rng.choice([-1.0, 1.0])
        self.mode[i] = PedMode.WALK
        self.crossing[i] = -1
        self._retarget(i)
