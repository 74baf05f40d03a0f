"""Traffic lights: each signalized junction cycles through its phases (opposite approaches share
one, the others get one each; left turns of a shared phase yield to the opposite approach).

Cycle per phase: green, yellow, then all-red clearance before the next phase. The state of
every light group is a pure function of simulated time, so it costs a few vector operations.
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


@dataclass(frozen=True)
class LightConfig:
    green: float = 8.0  # [s]
    yellow: float = 2.5  # [s]
    all_red: float = 1.5  # [s]


class TrafficLights:
    """Light states of a town's groups over time; ``offsets`` [s] desynchronise junctions."""

    def __init__(self, town: Town, config: LightConfig, rng: np.random.Generator):
        self.config = config
        slot = config.green + config.yellow + config.all_red
        groups = town.light_groups
        # a junction's phases: its groups' distinct orders (opposite approaches share one)
        junction_size: dict[str, int] = {}
        for g in groups:
            junction_size[g.junction] = max(junction_size.get(g.junction, 0), g.order + 1)
        self.order = np.array([g.order for g in groups], dtype=np.float64)
        self.cycle = np.array([junction_size[g.junction] * slot for g in groups], dtype=np.float64)
        junction_offset = {j: float(rng.uniform(0, n * slot)) for j, n in junction_size.items()}
        self.offset = np.array([junction_offset[g.junction] for g in groups], dtype=np.float64)
        self.slot = slot

    def states(self, t: float) -> np.ndarray:
        """``(G,)`` int8 :class:`LightState` of every group at time ``t`` [s]."""
        if self.order.size == 0:
            return np.zeros(0, np.int8)
        phase = (t + self.offset) % self.cycle - self.order * self.slot
        state = np.full(self.order.shape, LightState.RED, np.int8)
        state[(phase >= 0) & (phase < self.config.green)] = LightState.GREEN
        state[(phase >= self.config.green) & (phase < self.config.green + self.config.yellow)] = (
            LightState.YELLOW
        )
        return state
