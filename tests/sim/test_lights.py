"""Traffic lights: conflict-free phases, actuated cycling, green -> yellow -> red, bounded waits."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import LineString

from lbw.sim.lights import LightConfig, LightState, TrafficLights
from lbw.sim.signal_phases import CONFLICT_DISTANCE
from lbw.sim.town import JunctionKind, load_town

DT = 0.1
CFG = LightConfig()


@pytest.fixture(scope="module", params=["Town02", "Town03"])
def town(request):
    return load_town(request.param)


def _conflict(town, g: int, h: int) -> bool:
    a, b = town.light_groups[g], town.light_groups[h]
    if a.approach == b.approach:
        return False
    exits_a = {town.lanes[c].successors[0] for c in a.connectors}
    exits_b = {town.lanes[c].successors[0] for c in b.connectors}
    if exits_a & exits_b:
        return True
    return any(
        LineString(town.lanes[x].points).distance(LineString(town.lanes[y].points)) < CONFLICT_DISTANCE
        for x in a.connectors
        for y in b.connectors
    )


def _run(town, steps: int, demand_fn, seed: int = 0, ped_call=None) -> np.ndarray:
    lights = TrafficLights(town, CFG, np.random.default_rng(seed))
    g = len(town.light_groups)
    calls = np.zeros(g, bool) if ped_call is None else ped_call
    out = []
    for k in range(steps):
        out.append(lights.update(DT, demand_fn(k, g), calls).copy())
    return np.array(out)  # (T, G)


def test_every_signal_is_in_a_phase_and_phases_are_conflict_free(town) -> None:
    signalized = [j for j in town.junctions.values() if j.kind == JunctionKind.SIGNALIZED]
    assert signalized
    for j in signalized:
        assert sorted({g for p in j.phases for g in p}) == sorted(j.light_groups)
        for phase in j.phases:
            for a in phase:
                for b in phase:
                    assert not _conflict(town, a, b), (j.id, a, b)
    for j in town.junctions.values():
        if j.kind != JunctionKind.SIGNALIZED:
            assert j.light_groups == [] and j.phases == []


def test_simultaneous_greens_never_conflict(town) -> None:
    rng = np.random.default_rng(1)
    states = _run(town, 3000, lambda k, g: rng.uniform(size=g) < 0.5)
    pairs = [(a, b) for j in town.junctions.values() for a in j.light_groups for b in j.light_groups if a < b]
    conflicting = [(a, b) for a, b in pairs if _conflict(town, a, b)]
    assert conflicting
    live = states != LightState.RED
    for a, b in conflicting:
        assert not (live[:, a] & live[:, b]).any(), (a, b)


def test_transitions_green_yellow_red_and_clearance(town) -> None:
    rng = np.random.default_rng(2)
    states = _run(town, 3000, lambda k, g: rng.uniform(size=g) < 0.5)
    allowed = {
        (LightState.GREEN, LightState.YELLOW),
        (LightState.YELLOW, LightState.RED),
        (LightState.RED, LightState.GREEN),
    }
    for g in range(states.shape[1]):
        seq = states[:, g]
        for c in np.nonzero(seq[1:] != seq[:-1])[0]:
            assert (LightState(seq[c]), LightState(seq[c + 1])) in allowed
        # a yellow lasts the configured time (the very first may be cut by the start of the run)
        yellow_runs = np.diff(np.flatnonzero(np.diff(np.r_[0, seq == LightState.YELLOW, 0])))[::2]
        if len(yellow_runs) > 1:
            assert np.all(np.abs(yellow_runs[1:-1] * DT - CFG.yellow) < 1.5 * DT)


def test_with_demand_everywhere_every_signal_is_served_in_bounded_time(town) -> None:
    states = _run(town, 4000, lambda k, g: np.ones(g, bool))
    longest_phases = max(len(j.phases) for j in town.junctions.values() if j.phases)
    bound = longest_phases * (CFG.max_green + CFG.yellow + CFG.all_red) + CFG.max_green
    window = int(bound / DT)
    green = states == LightState.GREEN
    for start in range(0, len(states) - window, window // 2):
        assert green[start : start + window].any(0).all()


def test_green_rests_without_demand_and_moves_to_demand(town) -> None:
    quiet = _run(town, 600, lambda k, g: np.zeros(g, bool))
    assert np.array_equal(quiet[-1], quiet[100])  # nothing changes without demand
    j = next(j for j in town.junctions.values() if j.phases)
    target = j.phases[-1][0]

    def only_target(k: int, g: int) -> np.ndarray:
        d = np.zeros(g, bool)
        d[target] = True
        return d

    states = _run(town, 600, only_target)
    assert states[-1, target] == LightState.GREEN


def test_pedestrian_calls_turn_every_approach_red_in_turn(town) -> None:
    j = next(j for j in town.junctions.values() if j.phases)
    calls = np.zeros(len(town.light_groups), bool)
    calls[j.light_groups] = True  # someone waits at every crosswalk of the junction
    states = _run(town, 1200, lambda k, g: np.zeros(g, bool), ped_call=calls)
    for approach in {town.light_groups[g].approach for g in j.light_groups}:
        members = [g for g in j.light_groups if town.light_groups[g].approach == approach]
        assert (states[:, members] == LightState.RED).all(1).any(), approach


def test_deterministic_per_seed(town) -> None:
    rng_a, rng_b = np.random.default_rng(9), np.random.default_rng(9)
    a = _run(town, 800, lambda k, g: rng_a.uniform(size=g) < 0.3, seed=4)
    b = _run(town, 800, lambda k, g: rng_b.uniform(size=g) < 0.3, seed=4)
    assert np.array_equal(a, b)
