"""Traffic lights: per-junction cycles of green, yellow, all-red; one phase served at a time
(opposite approaches share a phase)."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest

from lbw.sim.lights import LightConfig, LightState, TrafficLights
from lbw.sim.town import JunctionKind, load_town


@pytest.fixture(scope="module")
def town():
    return load_town("Town02")


def _phases(town, gids: list[int]) -> int:
    return max(town.light_groups[g].order for g in gids) + 1


def _groups_by_junction(town) -> dict[str, list[int]]:
    out: dict[str, list[int]] = defaultdict(list)
    for g in town.light_groups:
        out[g.junction].append(g.id)
    return out


CONFIGS = [LightConfig(), LightConfig(green=7.0, yellow=2.0, all_red=1.0)]


def test_town02_has_signalized_junctions(town) -> None:
    signalized = [j for j in town.junctions.values() if j.kind == JunctionKind.SIGNALIZED]
    assert signalized
    for j in signalized:
        assert len(j.light_groups) >= 3
        orders = [town.light_groups[g].order for g in j.light_groups]
        assert sorted(set(orders)) == list(range(max(orders) + 1))
        assert 2 <= max(orders) + 1 <= len(j.light_groups)  # a T junction: through pair + stem
        assert all(town.light_groups[g].junction == j.id for g in j.light_groups)
    for j in town.junctions.values():
        if j.kind != JunctionKind.SIGNALIZED:
            assert j.light_groups == []


@pytest.mark.parametrize("config", CONFIGS)
def test_at_most_one_phase_non_red_per_junction(town, config: LightConfig) -> None:
    lights = TrafficLights(town, config, np.random.default_rng(5))
    by_j = _groups_by_junction(town)
    slot = config.green + config.yellow + config.all_red
    times = np.arange(0.0, 2 * 3 * slot, 0.05)
    for t in times:
        st = lights.states(float(t))
        assert st.dtype == np.int8 and st.shape == (len(town.light_groups),)
        for gids in by_j.values():
            live = {town.light_groups[g].order for g in gids if st[g] != LightState.RED}
            assert len(live) <= 1, (t, st[gids])
            for a in gids:  # a phase's groups always agree
                for b in gids:
                    if town.light_groups[a].order == town.light_groups[b].order:
                        assert st[a] == st[b]


@pytest.mark.parametrize("config", CONFIGS)
def test_cycle_green_yellow_red_per_group(town, config: LightConfig) -> None:
    lights = TrafficLights(town, config, np.random.default_rng(11))
    by_j = _groups_by_junction(town)
    slot = config.green + config.yellow + config.all_red
    dt = 0.05
    longest = max(_phases(town, g) for g in by_j.values()) * slot
    all_states = np.array([lights.states(float(t)) for t in np.arange(0.0, 3 * longest, dt)])  # (T, G)
    for gids in by_j.values():
        n = len(gids)
        phases = _phases(town, gids)
        period = phases * slot
        assert lights.cycle[gids] == pytest.approx(np.full(n, period))
        states = all_states[: int(round(3 * period / dt)), gids]  # three whole periods, (T, n)
        for k in range(n):
            seq = states[:, k]
            # transitions only green -> yellow -> red -> green
            change = np.nonzero(seq[1:] != seq[:-1])[0]
            allowed = {
                (LightState.GREEN, LightState.YELLOW),
                (LightState.YELLOW, LightState.RED),
                (LightState.RED, LightState.GREEN),
            }
            for c in change:
                assert (LightState(seq[c]), LightState(seq[c + 1])) in allowed
            # time shares per cycle
            assert np.mean(seq == LightState.GREEN) == pytest.approx(
                config.green / period, abs=2 * dt / period
            )
            assert np.mean(seq == LightState.YELLOW) == pytest.approx(
                config.yellow / period, abs=2 * dt / period
            )
            # one green phase per period
            greens = sum(1 for c in change if seq[c + 1] == LightState.GREEN)
            assert greens in (2, 3)
        # within a junction: all-red clearance between approaches, served in `order`
        anyone = (states != LightState.RED).any(1)
        assert np.mean(~anyone) == pytest.approx(config.all_red / slot, abs=2 * dt / period)
        order = [town.light_groups[g].order for g in gids]
        served = [
            order[int(np.argmax(row == LightState.GREEN))]
            for row in states
            if (row == LightState.GREEN).any()
        ]
        runs = [served[0]] + [b for a, b in zip(served, served[1:], strict=False) if b != a]
        for a, b in zip(runs, runs[1:], strict=False):
            assert b == (a + 1) % phases


@pytest.mark.parametrize("config", CONFIGS)
def test_period(town, config: LightConfig) -> None:
    lights = TrafficLights(town, config, np.random.default_rng(2))
    slot = config.green + config.yellow + config.all_red
    sizes = {j.id: _phases(town, j.light_groups) for j in town.junctions.values() if j.light_groups}
    period = np.array([sizes[g.junction] * slot for g in town.light_groups])
    for t in np.arange(0.3, 60.0, 0.7):  # avoid exact phase boundaries
        now = lights.states(float(t))
        # one period later every group is in the same state (each junction its own period)
        later = np.array([lights.states(float(t + p))[k] for k, p in enumerate(period)])
        np.testing.assert_array_equal(now, later)
    # and not periodic with one slot less (the cycle is not shorter)
    diffs = sum(
        int(lights.states(float(t))[k] != lights.states(float(t + period[k] - slot))[k])
        for t in np.arange(0.3, 60.0, 0.7)
        for k in range(len(period))
    )
    assert diffs > 0


def test_deterministic_given_rng(town) -> None:
    a = TrafficLights(town, LightConfig(), np.random.default_rng(9))
    b = TrafficLights(town, LightConfig(), np.random.default_rng(9))
    c = TrafficLights(town, LightConfig(), np.random.default_rng(10))
    ts = np.arange(0.0, 45.0, 0.5)
    assert all(np.array_equal(a.states(t), b.states(t)) for t in ts)
    assert any(not np.array_equal(a.states(t), c.states(t)) for t in ts)


def test_offsets_shared_within_junction(town) -> None:
    lights = TrafficLights(town, LightConfig(), np.random.default_rng(4))
    for gids in _groups_by_junction(town).values():
        assert np.ptp(lights.offset[gids]) == 0.0


def test_town_without_lights_has_empty_state() -> None:
    town = load_town("Town02")

    class NoLights:
        light_groups: list = []
        junctions = {k: type("J", (), {"id": k, "light_groups": []})() for k in town.junctions}

    lights = TrafficLights(NoLights(), LightConfig(), np.random.default_rng(0))  # type: ignore[arg-type]
    assert lights.states(3.0).shape == (0,)
