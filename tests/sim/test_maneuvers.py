"""The Town03 adaptation split: what is held out, and that the adaptation ego never drives it."""

from __future__ import annotations

import numpy as np
import pytest

from lbw.data.drive import DriveConfig, drive
from lbw.sim.maneuvers import adaptation_split
from lbw.sim.town import LaneKind, Movement, load_town
from lbw.sim.world import World
from lbw.sim.world_types import Traffic, WorldConfig


def test_held_out_maneuvers_of_town03() -> None:
    town = load_town("Town03")
    held, allowed = adaptation_split("Town03")
    by_junction: dict[str, list[int]] = {}
    for i in held:
        lane = town.lanes[i]
        assert lane.kind == LaneKind.CONNECTOR
        by_junction.setdefault(str(lane.junction), []).append(i)
    five_way_turns = [
        lane.id
        for lane in town.lanes
        if lane.junction == "F" and lane.movement in (Movement.LEFT, Movement.RIGHT)
    ]
    assert sorted(by_junction["F"]) == sorted(five_way_turns) and len(five_way_turns) == 16
    assert len(by_junction["RB"]) == 4  # exits onto the north and east arms
    assert set(by_junction) == {"F", "RB", "D", "NE", "E1"}  # D-E1 and F-NE are the diagonals
    assert not held & allowed
    road = [lane.id for lane in town.lanes if lane.kind == LaneKind.ROAD]
    assert np.mean([r in allowed for r in road]) > 0.75
    for lane_id in allowed:  # every allowed lane can go on within the allowed set
        assert any(s in allowed for s in town.lanes[lane_id].successors)
    assert adaptation_split("Town01") == (frozenset(), adaptation_split("Town01")[1])


def test_adaptation_ego_never_drives_a_held_out_maneuver() -> None:
    held, allowed = adaptation_split("Town03")
    world = World(WorldConfig(town="Town03", traffic=Traffic.REGULAR, seed=5))
    world.confine(0, allowed)
    others_held = 0
    for step in range(800):
        if step % 100 == 99:
            assert world.respawn(0)
        world.step()
        r = world.routes
        assert not set(r.lane[0, : r.size[0]].tolist()) & held
        k = np.minimum(np.floor(r.progress).astype(int), r.size - 1)
        others_held += int(np.isin(r.lane[np.arange(1, world.n), k[1:]], list(held)).sum())
    assert others_held > 0  # the other vehicles do drive them, in view of the ego


def test_held_out_drive_needs_a_split() -> None:
    with pytest.raises(ValueError, match="no held-out maneuvers"):
        drive(DriveConfig(town="Town02", minutes=0.05, held_out=True))


def test_adaptation_test_routes_pass_held_out_maneuvers() -> None:
    from lbw.bench.suites import get_suite, load_routes, route_for

    town = load_town("Town03")
    held, _ = adaptation_split("Town03")
    for suite in ("t3-nc-regular", "t3-ob"):
        routes = load_routes("Town03", get_suite(suite).route_set)
        assert len(routes) == 25
        for spec in routes:
            assert set(route_for(town, spec).lanes) & held, (suite, spec.index)
