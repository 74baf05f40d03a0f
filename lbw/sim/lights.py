"""Traffic lights: actuated signals over conflict-free phases.

A signal (light group) controls one movement of one approach. The town builder groups a
junction's signals into phases whose paths never cross or merge, so the expert needs no yielding
inside signalized junctions. The controller is *actuated*, like most real urban signals: a phase
keeps the green for at least ``min_green``, then until none of its signals has a vehicle coming
(gap-out) or ``max_green`` has passed, while another phase would serve someone waiting; then the
signals that the next phase does not keep turn yellow, an all-red clearance follows (extended until
the vehicles that entered on them have left the junction), and the next phase with demand (in
cyclic order) gets the green. With no demand the green rests. A pedestrian
waiting to cross an approach whose signals are green calls the phase off like a waiting vehicle.
States depend only on the seed and the traffic, so runs stay deterministic.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numba import njit

from lbw.sim.town import Town


class LightState(enum.IntEnum):
    GREEN = 0
    YELLOW = 1
    RED = 2


GREEN, YELLOW, RED = int(LightState.GREEN), int(LightState.YELLOW), int(LightState.RED)  # for kernels


@dataclass(frozen=True)
class LightConfig:
    min_green: float = 4.0  # [s]
    max_green: float = 10.0  # [s] once another phase waits (measured: longer jams Town02 dense)
    yellow: float = 2.5  # [s]
    all_red: float = 1.5  # [s] at least; extended while the junction is not clear
    max_clearance: float = 6.0  # [s] longest all-red extension


class TrafficLights:
    """Light states of a town's groups; call :meth:`update` once per step with the demand."""

    def __init__(self, town: Town, config: LightConfig, rng: np.random.Generator):
        self.config = config
        junctions = [j for j in town.junctions.values() if j.phases]
        self.num_groups = len(town.light_groups)
        phases = [p for j in junctions for p in j.phases]
        # member[p, g]: phase p (all junctions' phases, concatenated) gives group g the green
        self.member = np.zeros((len(phases), max(self.num_groups, 1)), np.bool_)
        for k, p in enumerate(phases):
            self.member[k, p] = True
        self.conflict = np.zeros((max(self.num_groups, 1),) * 2, np.bool_)  # paths cross or merge
        for j in junctions:
            for g, h in j.conflicts:
                self.conflict[g, h] = self.conflict[h, g] = True
        counts = np.array([len(j.phases) for j in junctions], np.int64)
        self.first_phase = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        self.num_phases = counts
        self.active = np.array([int(rng.integers(n)) for n in counts], np.int64)  # a random start
        self.next = self.active.copy()
        self.stage = np.zeros(len(junctions), np.int64)  # per junction: 0 green, 1 yellow, 2 all-red
        self.timer = np.array([float(rng.uniform(0, config.min_green)) for _ in junctions])
        self._states = np.full(self.num_groups, LightState.RED, np.int8)
        self._params = np.array(
            [config.min_green, config.max_green, config.yellow, config.all_red, config.max_clearance]
        )
        _refresh(self.member, self.first_phase, self.active, self.next, self.stage, self._states)

    def states(self) -> np.ndarray:
        """``(G,)`` int8 :class:`LightState` of every group."""
        return self._states

    def update(
        self, dt: float, demand: np.ndarray, ped_call: np.ndarray, occupied: np.ndarray | None = None
    ) -> np.ndarray:
        """Advance by ``dt`` [s]. ``demand`` ``(G,)`` bool: a vehicle approaches the group's stop
        line; ``ped_call`` ``(G,)`` bool: a pedestrian waits to cross that group's approach (which
        needs it red); ``occupied`` ``(G,)`` bool: a vehicle is still inside the junction on one of
        the group's paths (the all-red clearance lasts until those of the signals just turned red
        are clear, up to ``max_clearance``). Returns the new states."""
        if occupied is None:
            occupied = np.zeros(self.num_groups, np.bool_)
        if len(self.stage):
            _advance(
                dt,
                demand,
                ped_call,
                occupied,
                self.conflict,
                self.member,
                self.first_phase,
                self.num_phases,
                self.active,
                self.next,
                self.stage,
                self.timer,
                self._params,
            )
            _refresh(self.member, self.first_phase, self.active, self.next, self.stage, self._states)
        return self._states


@njit(cache=True)
def _advance(
    dt,
    demand,
    ped_call,
    occupied,
    conflict,
    member,
    first_phase,
    num_phases,
    active,
    nxt,
    stage,
    timer,
    params,
):  # noqa: ANN001
    """The actuated controller of every junction (see the module docstring)."""
    min_green, max_green, yellow, all_red, max_clearance = (
        params[0],
        params[1],
        params[2],
        params[3],
        params[4],
    )
    G = member.shape[1]
    for j in range(len(stage)):
        timer[j] += dt
        t = timer[j]
        if stage[j] == 0:  # green
            if t < min_green:
                continue
            cur = first_phase[j] + active[j]
            busy = False
            for g in range(G):
                if member[cur, g] and demand[g]:
                    busy = True
                    break
            if busy and t < max_green:
                continue
            n = num_phases[j]
            for step in range(1, n):
                q = first_phase[j] + (active[j] + step) % n
                serves = False
                for g in range(G):
                    if member[q, g] and not member[cur, g] and demand[g]:
                        serves = True  # a waiting vehicle the current phase does not serve
                        break
                    if member[cur, g] and not member[q, g] and ped_call[g]:
                        serves = True  # a pedestrian waits for this green signal to turn red
                        break
                if serves:
                    nxt[j] = (active[j] + step) % n
                    stage[j] = 1
                    timer[j] = 0.0
                    break
        elif stage[j] == 1 and t >= yellow:
            stage[j] = 2
            timer[j] = 0.0
        elif stage[j] == 2 and t >= all_red:
            cur = first_phase[j] + active[j]
            q = first_phase[j] + nxt[j]
            clearing = False
            for g in range(G):
                if member[cur, g] and not member[q, g] and occupied[g]:
                    for h in range(G):
                        if member[q, h] and not member[cur, h] and conflict[g, h]:
                            clearing = True  # still inside, on a path the next phase crosses
                            break
                    if clearing:
                        break
            if clearing and t < max_clearance:
                continue
            active[j] = nxt[j]
            stage[j] = 0
            timer[j] = 0.0


@njit(cache=True)
def _refresh(member, first_phase, active, nxt, stage, states):  # noqa: ANN001
    states[:] = RED
    for j in range(len(stage)):
        cur = first_phase[j] + active[j]
        q = first_phase[j] + nxt[j]
        for g in range(states.shape[0]):
            if not member[cur, g]:
                continue
            if stage[j] == 0 or member[q, g]:
                states[g] = GREEN  # kept through the change when the next phase has it too
            elif stage[j] == 1:
                states[g] = YELLOW
