"""Traffic lights: actuated signals over conflict-free phases.

A signal (light group) controls one movement of one approach. The town builder groups a
junction's signals into phases whose paths never cross or merge, so the expert needs no yielding
inside signalized junctions. The controller is *actuated*, like most real urban signals: a phase
keeps the green for at least ``min_green``, then until none of its signals has a vehicle coming
(gap-out) or ``max_green`` has passed, while another phase would serve someone waiting; then the
signals that the next phase does not keep turn yellow, an all-red clearance follows, and the next
phase with demand (in cyclic order) gets the green. With no demand the green rests. A pedestrian
waiting to cross an approach whose signals are green calls the phase off like a waiting vehicle.
States depend only on the seed and the traffic, so runs stay deterministic.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from lbw.sim.town import Town


class LightState(enum.IntEnum):
    GREEN = 0
    YELLOW = 1
    RED = 2


class _Stage(enum.IntEnum):
    GREEN = 0
    YELLOW = 1
    ALL_RED = 2


@dataclass(frozen=True)
class LightConfig:
    min_green: float = 4.0  # [s]
    max_green: float = 10.0  # [s] once another phase waits (measured: longer jams Town02 dense)
    yellow: float = 2.5  # [s]
    all_red: float = 1.5  # [s]


class TrafficLights:
    """Light states of a town's groups; call :meth:`update` once per step with the demand."""

    def __init__(self, town: Town, config: LightConfig, rng: np.random.Generator):
        self.config = config
        self.phases = [[np.array(p, np.int64) for p in j.phases] for j in town.junctions.values() if j.phases]
        self.num_groups = len(town.light_groups)
        self.active = [int(rng.integers(len(p))) for p in self.phases]  # a random start
        self.next = list(self.active)
        self.stage = [_Stage.GREEN] * len(self.phases)
        self.timer = [float(rng.uniform(0, config.min_green)) for _ in self.phases]
        self._states = np.full(self.num_groups, LightState.RED, np.int8)
        self._refresh()

    def states(self) -> np.ndarray:
        """``(G,)`` int8 :class:`LightState` of every group."""
        return self._states

    def _refresh(self) -> None:
        self._states[:] = LightState.RED
        for phases, k, q, stage in zip(self.phases, self.active, self.next, self.stage, strict=True):
            if stage == _Stage.GREEN:
                self._states[phases[k]] = LightState.GREEN
                continue
            kept = np.intersect1d(phases[k], phases[q])
            if stage == _Stage.YELLOW:
                self._states[phases[k]] = LightState.YELLOW
            self._states[kept] = LightState.GREEN

    def update(self, dt: float, demand: np.ndarray, ped_call: np.ndarray) -> np.ndarray:
        """Advance by ``dt`` [s]. ``demand`` ``(G,)`` bool: a vehicle approaches the group's stop
        line; ``ped_call`` ``(G,)`` bool: a pedestrian waits to cross that group's approach (which
        needs it red). Returns the new states."""
        c = self.config
        for j, phases in enumerate(self.phases):
            self.timer[j] += dt
            t, k, stage = self.timer[j], self.active[j], self.stage[j]
            if stage == _Stage.GREEN:
                if t < c.min_green:
                    continue
                current = phases[k]
                n = len(phases)
                called = current[ped_call[current]]  # green signals a pedestrian waits to see red
                waiting = [
                    (k + step) % n
                    for step in range(1, n)
                    if demand[np.setdiff1d(phases[(k + step) % n], current)].any()
                    or np.setdiff1d(called, phases[(k + step) % n]).size
                ]
                if waiting and (not demand[current].any() or t >= c.max_green):
                    self.next[j] = waiting[0]
                    self.stage[j], self.timer[j] = _Stage.YELLOW, 0.0
            elif stage == _Stage.YELLOW and t >= c.yellow:
                self.stage[j], self.timer[j] = _Stage.ALL_RED, 0.0
            elif stage == _Stage.ALL_RED and t >= c.all_red:
                self.active[j] = self.next[j]
                self.stage[j], self.timer[j] = _Stage.GREEN, 0.0
        self._refresh()
        return self._states
