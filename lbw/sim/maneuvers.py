"""The Town03 adaptation split (docs/protocol.md): maneuvers held out of the ego's own driving.

A maneuver is a junction passage, i.e. a connector lane. Held out: every turn at the five-way
junction, the roundabout's exits onto its north and east arms, and every turn onto or off a
diagonal road. (Holding out every exit would keep the ego out of the town's centre: 28 of 100
road lanes would stay drivable; with the west and south exits kept, 82 are.) The adaptation
drive's ego may only use the largest strongly connected part of the lane graph that is left, so
its routes can always go on; other vehicles drive everywhere and so perform the held-out
maneuvers in the ego's view. The adaptation test routes are made of held-out maneuvers.
"""

from __future__ import annotations

from functools import cache

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from lbw.sim.town import JunctionKind, Lane, LaneKind, Movement, Town, load_town

DIAGONAL = np.radians(20.0)  # a road more than this off both axes is diagonal
TURNS = (Movement.LEFT, Movement.RIGHT)


def _heads_north_or_east(lane: Lane) -> bool:
    d = lane.points[-1] - lane.points[0]
    return bool(-np.pi / 4 < np.arctan2(d[1], d[0]) <= 3 * np.pi / 4)


def _is_diagonal(lane: Lane) -> bool:
    d = lane.points[-1] - lane.points[0]
    off_axis = abs(np.arctan2(d[1], d[0])) % (np.pi / 2)
    return bool(DIAGONAL < off_axis < np.pi / 2 - DIAGONAL)


def _five_way(town: Town) -> set[str]:
    """Junctions where five or more roads meet."""
    roads: dict[str, set[str]] = {}
    for lane in town.lanes:
        if lane.kind == LaneKind.CONNECTOR and lane.junction is not None:
            for near in (*lane.predecessors, *lane.successors):
                road = town.lanes[near].road
                if road is not None:
                    roads.setdefault(lane.junction, set()).add(road)
    return {j for j, r in roads.items() if len(r) >= 5}


def held_out_lanes(town: Town) -> frozenset[int]:
    """Connector lanes of the held-out maneuvers."""
    five_way = _five_way(town)
    out = set()
    for lane in town.lanes:
        if lane.kind != LaneKind.CONNECTOR or lane.junction is None:
            continue
        junction = town.junctions[lane.junction]
        ends = [town.lanes[i] for i in (*lane.predecessors, *lane.successors)]
        turn = lane.movement in TURNS
        if junction.kind == JunctionKind.ROUNDABOUT:
            exit_ = any(town.lanes[p].kind == LaneKind.RING for p in lane.predecessors)
            if exit_ and any(_heads_north_or_east(e) for e in ends if e.kind == LaneKind.ROAD):
                out.add(lane.id)
        elif turn and (
            lane.junction in five_way or any(_is_diagonal(e) for e in ends if e.kind == LaneKind.ROAD)
        ):
            out.add(lane.id)  # a turn at the five-way junction, or onto or off a diagonal road
    return frozenset(out)


def allowed_lanes(town: Town, held_out: frozenset[int] | None = None) -> frozenset[int]:
    """The largest strongly connected set of lanes without the held-out ones: routes that stay in
    it can always go on."""
    banned = held_out_lanes(town) if held_out is None else held_out
    rows, cols = [], []
    for lane in town.lanes:
        if lane.id in banned:
            continue
        for nxt in lane.successors:
            if nxt not in banned:
                rows.append(lane.id)
                cols.append(nxt)
    n = len(town.lanes)
    graph = csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    _, label = connected_components(graph, directed=True, connection="strong")
    label = np.where(np.isin(np.arange(n), list(banned)), -1, label)
    biggest = np.bincount(label[label >= 0]).argmax()
    return frozenset(int(i) for i in np.flatnonzero(label == biggest))


@cache
def adaptation_split(town_name: str) -> tuple[frozenset[int], frozenset[int]]:
    """``(held_out, allowed)`` lane ids of a town (cached per town)."""
    town = load_town(town_name)
    held = held_out_lanes(town)
    return held, allowed_lanes(town, held)
