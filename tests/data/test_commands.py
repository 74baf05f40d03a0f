"""Command inference from tracked motion: scripted left, right and straight passages through a
real junction agree with the planner's route commands."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString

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


# --- the rules of infer_command on synthetic paths and a band-shaped junction area ------------------


class _Band:
    """A junction area ``lo <= x <= hi`` (any y), standing in for a town's JunctionMap."""

    def __init__(self, lo: float, hi: float):
        self.lo, self.hi = lo, hi

    def inside(self, xy: np.ndarray) -> np.ndarray:
        x = np.asarray(xy)[..., 0]
        return (x >= self.lo) & (x <= self.hi)


def _east(n: int = 31) -> np.ndarray:
    return np.stack([np.arange(n, dtype=float), np.zeros(n)], -1)  # x = 0, 1, ..., n - 1


def _yaws(n: int, base: float, **at: float) -> np.ndarray:
    yaw = np.full(n, base)
    for k, v in at.items():
        yaw[int(k[1:])] = v
    return yaw


def test_the_turn_is_read_between_the_last_point_before_and_the_first_after_the_junction() -> None:
    band, xy = _Band(10, 20), _east()  # inside: x = 10..20 (indices 10..20); entry 10, exit 21
    # the true headings: 0 just before (index 9), +90 deg just after (index 21); decoys elsewhere
    yaw = _yaws(31, np.pi / 2, i9=0.0, i21=np.pi / 2, i22=0.0)
    assert infer_command(band, xy, yaw, now=12) == Movement.LEFT  # now inside: k_in from the past
    assert infer_command(band, xy, yaw, now=5) == Movement.LEFT  # now before: entry ahead
    yaw = _yaws(31, 0.0, i8=np.pi / 2, i10=np.pi / 2, i11=np.pi / 2, i1=np.pi / 2, i21=-np.pi / 2)
    assert infer_command(band, xy, yaw, now=12) == Movement.RIGHT
    assert infer_command(band, xy, yaw, now=5) == Movement.RIGHT


def test_the_command_switches_on_at_exactly_the_lead() -> None:
    band, xy, yaw = _Band(10, 20), _east(), _yaws(31, 0.0, i21=np.pi / 2)
    assert infer_command(band, xy, yaw, now=5, lead=5.0) == Movement.LEFT  # 5 m before: on
    assert infer_command(band, xy, yaw, now=4, lead=5.0) == Movement.FOLLOW  # 6 m before: not yet


def _backwards(n: int = 5) -> np.ndarray:
    """A track that ends where it is now (x = 0), having come from the west... or stood still: its
    future is no help, so the map ahead of its heading decides."""
    return np.stack([-0.5 * np.arange(n), np.zeros(n)], -1)


@pytest.mark.parametrize(
    ("band", "expected"),
    [
        ((3.3, 3.7), None),  # only a probe every 0.5 m sees it
        ((0.3, 0.7), None),  # the probe starts at the car
        ((8.7, 9.2), None),  # and reaches the lead (9 m)
        ((9.3, 9.7), Movement.FOLLOW),  # beyond the lead
    ],
)
def test_a_short_track_looks_ahead_on_the_map(band: tuple[float, float], expected) -> None:
    xy = _backwards()
    assert infer_command(_Band(*band), xy, np.zeros(len(xy)), now=0) == expected


def test_a_short_track_heading_away_from_any_junction_follows() -> None:
    xy = _backwards()
    assert infer_command(_Band(3, 4), xy, np.full(len(xy), np.pi), now=0) == Movement.FOLLOW


def test_a_track_that_reaches_the_lead_follows_even_with_a_junction_beside_it() -> None:
    # the track goes north for 9 m (the lead); a junction area lies east, where it heads
    xy = np.stack([np.zeros(10), np.arange(10.0)], -1)
    assert infer_command(_Band(5, 8), xy, np.zeros(10), now=0) == Movement.FOLLOW
    assert infer_command(_Band(5, 8), xy[:9], np.zeros(9), now=0) is None  # 8 m: the map decides


def test_junction_areas_are_one_lane_wide_strips(town) -> None:
    """The mask covers the connector and ring lanes of signalized junctions and roundabouts, one
    lane wide (the union of those strips, by shapely): every cell whose centre lies in a strip is
    in it, and no cell lies more than one cell beyond the strips."""
    strips = shapely.union_all(
        [
            LineString(lane.points).buffer(town.lane_width / 2, cap_style="flat")
            for lane in town.lanes
            if lane.kind != LaneKind.ROAD
            and lane.junction is not None
            and town.junctions[lane.junction].kind != JunctionKind.CORNER
        ]
    )
    mask = JunctionMap(town).mask > 0
    grid = town.grid
    rows, cols = np.indices(mask.shape)
    x, y = grid.origin[0] + (cols + 0.5) * grid.resolution, grid.origin[1] + (rows + 0.5) * grid.resolution
    assert mask[shapely.contains_xy(strips, x, y)].all()
    assert not mask[~shapely.contains_xy(strips.buffer(grid.resolution), x, y)].any()
