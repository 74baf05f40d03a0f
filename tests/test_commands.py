"""Command inference from tracked motion: scripted left, right and straight passages through a
real junction agree with the planner's route commands."""

from __future__ import annotations

import numpy as np
import pytest

from lbw.data.commands import JunctionMap, infer_command
from lbw.sim.planner import build_route
from lbw.sim.town import JunctionKind, LaneKind, Movement, load_town


@pytest.fixture(scope="module")
def town():
    return load_town("Town01")


def _maneuvers(town) -> dict[Movement, list[int]]:
    """One (road, connector, road) lane triple per movement at a signalized junction."""
    out: dict[Movement, list[int]] = {}
    for lane in town.lanes:
        if lane.kind != LaneKind.CONNECTOR or lane.junction is None:
            continue
        if town.junctions[lane.junction].kind != JunctionKind.SIGNALIZED or lane.movement in out:
            continue
        before, after = town.lanes[lane.predecessors[0]], town.lanes[lane.successors[0]]
        if before.length > 30 and after.length > 30:
            out[lane.movement] = [before.id, lane.id, after.id]
    return out


def _track(route, speed: float, noise: float, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions, headings and route indices of a car driving ``route`` at ``speed``, one per frame."""
    s = np.arange(0.0, len(route) - 1, speed * 0.1)  # route points are 1 m apart
    xy = np.stack([np.interp(s, np.arange(len(route)), route.xy[:, k]) for k in range(2)], -1)
    yaw = np.interp(s, np.arange(len(route)), np.unwrap(route.yaw))
    return xy + rng.normal(0, noise, xy.shape), yaw + rng.normal(0, 0.01, yaw.shape), np.floor(s).astype(int)


@pytest.mark.parametrize("movement", [Movement.LEFT, Movement.RIGHT, Movement.STRAIGHT])
def test_scripted_maneuvers(town, movement: Movement) -> None:
    lanes = _maneuvers(town)[movement]
    route = build_route(town, lanes, town.lanes[lanes[0]].length - 30.0, 25.0)
    assert movement in set(route.command.tolist())
    jm = JunctionMap(town)
    xy, yaw, k = _track(route, 6.0, 0.05, np.random.default_rng(int(movement)))
    got = np.array([infer_command(jm, xy, yaw, now) for now in range(len(xy))], dtype=object)
    want = route.command[k]
    known = got != None  # noqa: E711 (elementwise)
    assert known[: len(xy) // 2].all()  # before and in the junction the track shows the command
    assert (got[known] == want[known]).mean() >= 0.95
    first = int(np.argmax(want == movement))
    assert got[first + 3] == movement and got[max(first - 10, 0)] == Movement.FOLLOW


def test_unknown_when_the_track_stops_inside_the_junction(town) -> None:
    lanes = _maneuvers(town)[Movement.LEFT]
    route = build_route(town, lanes, town.lanes[lanes[0]].length - 30.0, 25.0)
    xy, yaw, k = _track(route, 6.0, 0.0, np.random.default_rng(0))
    jm = JunctionMap(town)
    inside = jm.inside(xy)
    cut = int(np.argmax(inside)) + 3  # the track ends three frames into the junction
    assert infer_command(jm, xy[:cut], yaw[:cut], cut - 5) is None
    # a car that waits before the junction and is then lost: the map says a junction is near
    stop = int(np.argmax(inside)) - 5
    assert infer_command(jm, xy[: stop + 1], yaw[: stop + 1], stop) is None
