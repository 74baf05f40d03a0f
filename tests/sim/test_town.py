"""Shipped towns build and look right; lane coordinates round trip; town files are validated."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Polygon
from shapely.ops import unary_union

from lbw.sim.town import JunctionKind, LaneKind, Movement, load_town
from lbw.sim.town_builder import build_town
from lbw.sim.town_spec import (
    TOWN_FORMAT,
    TOWN_VERSION,
    TownFileError,
    available_towns,
    load_town_spec,
    parse_town,
)

TOWNS = ["Town01", "Town02", "Town03"]
# road-network extent (bounding box of all lane points) [m]
EXTENT = {"Town01": (400.0, 330.0), "Town02": (200.0, 200.0), "Town03": (400.0, 400.0)}


@pytest.fixture(scope="module", params=TOWNS)
def town(request):
    return load_town(request.param)


def _drivable_area(town) -> Polygon:
    area = unary_union([Polygon(p) for p in town.drivable])
    if town.drivable_holes:
        area = area.difference(unary_union([Polygon(h) for h in town.drivable_holes]))
    return area


# -- shipped towns ---------------------------------------------------------------------------


def test_shipped_towns_available() -> None:
    assert set(TOWNS) <= set(available_towns())


def test_load_town_is_cached() -> None:
    assert load_town("Town02") is load_town("Town02")


def test_town_builds_with_content(town) -> None:
    assert town.lanes and town.junctions and town.buildings and town.sidewalk_rings and town.crossings
    assert town.speed_limit == pytest.approx(30 / 3.6)
    assert [lane.id for lane in town.lanes] == list(range(len(town.lanes)))
    assert any(j.kind == JunctionKind.SIGNALIZED for j in town.junctions.values())
    assert town.light_groups


def test_network_extent(town) -> None:
    pts = np.vstack([lane.points for lane in town.lanes])
    size = pts.max(0) - pts.min(0)
    want = np.array(EXTENT[town.name])
    np.testing.assert_allclose(size, want, atol=0.05 * want.max())
    x0, y0, x1, y1 = town.bounds
    assert np.all(pts.min(0) > (x0, y0)) and np.all(pts.max(0) < (x1, y1))


def test_town03_features() -> None:
    town = load_town("Town03")
    rb = [j for j in town.junctions.values() if j.kind == JunctionKind.ROUNDABOUT]
    assert len(rb) == 1
    rb = rb[0]
    assert rb.radius > 0 and rb.light_groups == []
    ring = [lane for lane in town.lanes if lane.kind == LaneKind.RING and lane.junction == rb.id]
    assert len(ring) >= 6
    # ring lanes lie on the circle, counter-clockwise
    for lane in ring:
        np.testing.assert_allclose(np.linalg.norm(lane.points - rb.center, axis=1), rb.radius, atol=1e-6)
        rel = lane.points - rb.center
        cross = rel[:-1, 0] * rel[1:, 1] - rel[:-1, 1] * rel[1:, 0]
        assert np.all(cross > 0)
    # entries into the ring yield, with a non-empty zone to watch
    entries = [
        lane
        for lane in town.lanes
        if lane.kind == LaneKind.CONNECTOR
        and lane.junction == rb.id
        and town.lanes[lane.successors[0]].kind == LaneKind.RING
    ]
    assert entries and all(
        lane.yield_zone >= 0 and len(town.yield_zones[lane.yield_zone]) > 0 for lane in entries
    )
    # junction degrees: one with five roads
    roads_at: dict[str, set[str]] = defaultdict(set)
    for lane in town.lanes:
        if lane.kind == LaneKind.CONNECTOR:
            for p in lane.predecessors:
                if town.lanes[p].kind == LaneKind.ROAD:
                    roads_at[lane.junction].add(town.lanes[p].road)
    five = [j for j, roads in roads_at.items() if len(roads) == 5]
    assert five, {j: len(r) for j, r in roads_at.items()}
    assert any(
        town.junctions[j].kind == JunctionKind.SIGNALIZED
        and len({town.light_groups[g].road for g in town.junctions[j].light_groups}) == 5
        for j in five
    )
    # two lanes each way somewhere
    two = {lane.road for lane in town.road_lanes() if lane.index == 1}
    assert two
    for road in two:
        idx = sorted(lane.index for lane in town.road_lanes() if lane.road == road)
        assert idx == [0, 0, 1, 1]


def test_spec_degrees_match_junctions(town) -> None:
    spec = load_town_spec(town.name)
    degree: dict[str, int] = defaultdict(int)
    for r in spec.roads:
        degree[r.start] += 1
        degree[r.end] += 1
    for node in spec.nodes:
        j = town.junctions[node.id]
        if node.roundabout_radius is not None:
            assert j.kind == JunctionKind.ROUNDABOUT
        elif degree[node.id] == 2:
            assert j.kind == JunctionKind.CORNER
        else:
            assert j.kind == JunctionKind.SIGNALIZED
            # one signal per (approach, movement): each approach has at least one movement
            approaches = {town.light_groups[g].road for g in j.light_groups}
            assert len(approaches) == degree[node.id] and len(j.light_groups) >= degree[node.id]


def test_lane_graph(town) -> None:
    for lane in town.lanes:
        assert lane.successors, lane.id
        assert lane.predecessors, lane.id
        for nxt in lane.successors:
            assert lane.id in town.lanes[nxt].predecessors
            # consecutive lanes join up
            np.testing.assert_allclose(lane.points[-1], town.lanes[nxt].points[0], atol=1e-6)
        if lane.kind == LaneKind.ROAD:
            assert lane.road is not None and lane.junction is None
            assert all(town.lanes[n].kind == LaneKind.CONNECTOR for n in lane.successors)
        else:
            assert lane.junction in town.junctions
        if lane.kind == LaneKind.CONNECTOR and town.junctions[lane.junction].kind == JunctionKind.SIGNALIZED:
            assert lane.movement in (Movement.LEFT, Movement.RIGHT, Movement.STRAIGHT)
        # ~0.5 m sampling
        assert np.all(np.diff(lane.s) > 0) and np.diff(lane.s).max() < 0.6


def test_lane_coordinates_round_trip(town) -> None:
    rng = np.random.default_rng(0)
    for lane in town.lanes:
        mids = 0.5 * (lane.s[:-1] + lane.s[1:])
        for s in mids[:: max(1, len(mids) // 4)]:
            for r in (-1.5, 0.0, 1.2):
                xy = lane.position(s, r)
                s2, r2 = lane.local_coordinates(xy)
                assert s2 == pytest.approx(s, abs=1e-9)
                assert r2 == pytest.approx(r, abs=1e-9)
        for s in rng.uniform(0.0, lane.length, 2):
            s2, r2 = lane.local_coordinates(lane.position(s))
            assert s2 == pytest.approx(s, abs=1e-9) and abs(r2) < 1e-9
        # position(s) at the lane's samples are the samples; r is to the left
        np.testing.assert_allclose(lane.position(lane.s), lane.points, atol=1e-9)
        yaw = float(lane.heading_at(lane.length / 2))
        left = lane.position(lane.length / 2, 1.0) - lane.position(lane.length / 2)
        np.testing.assert_allclose(left, [-np.sin(yaw), np.cos(yaw)], atol=1e-9)


def test_lane_centres_drivable_with_heading(town) -> None:
    for lane in town.lanes:
        assert town.grid.is_drivable(lane.points).all(), lane.id
        if lane.kind == LaneKind.ROAD:
            mid = lane.points[len(lane.points) // 2]
            h = float(town.grid.heading(mid))
            assert np.isfinite(h)
            assert abs((h - float(lane.heading_at(lane.length / 2)) + np.pi) % (2 * np.pi) - np.pi) < 0.2


def test_buildings_off_the_drivable_area(town) -> None:
    drivable = _drivable_area(town)
    grid = town.grid
    for k, b in enumerate(town.buildings):
        poly = Polygon(b)
        assert poly.is_valid and poly.area > 25.0
        assert not grid.is_drivable(b).any(), k
        inside = np.array(poly.representative_point().coords[0])
        centroid = np.array(poly.centroid.coords[0])
        assert not grid.is_drivable(inside) and grid.building[grid.cells(inside)]
        if poly.contains(poly.centroid):
            assert not grid.is_drivable(centroid)
        # exact: no overlap, and at least sidewalk + setback away from the road
        assert poly.distance(drivable) >= town.sidewalk_width - 1e-6, k


def test_buildings_do_not_overlap_each_other(town) -> None:
    polys = [Polygon(b) for b in town.buildings]
    total = sum(p.area for p in polys)
    assert unary_union(polys).area == pytest.approx(total, rel=1e-9)


# -- bad input ---------------------------------------------------------------------------------


def test_unknown_town_name() -> None:
    with pytest.raises(TownFileError, match="NoSuchTown"):
        load_town("NoSuchTown")
    with pytest.raises(TownFileError, match="Town01"):  # lists the available ones
        load_town_spec("NoSuchTown")


def _square(size: float = 100.0) -> dict:
    return {
        "format": TOWN_FORMAT,
        "version": TOWN_VERSION,
        "name": "Square",
        "bounds": [-20, -20, size + 20, size + 20],
        "nodes": [
            {"id": "A", "xy": [0, 0]},
            {"id": "B", "xy": [size, 0]},
            {"id": "C", "xy": [size, size]},
            {"id": "D", "xy": [0, size]},
        ],
        "roads": [
            {"from": "A", "to": "B"},
            {"from": "B", "to": "C"},
            {"from": "C", "to": "D"},
            {"from": "D", "to": "A"},
        ],
    }


def _write(tmp_path: Path, data: object, name: str = "town.json") -> Path:
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else json.dumps(data))
    return p


def _junction_town() -> dict:
    """A 120 m square; N on its south side joins M inside, which joins corners C and D."""
    data = _square(120.0)
    data["name"] = "Tees"
    data["nodes"] += [{"id": "M", "xy": [60, 60]}, {"id": "N", "xy": [60, 0]}]
    data["roads"] = [
        {"from": "A", "to": "N"},
        {"from": "N", "to": "B", "via": [[90, -5]]},
        {"from": "B", "to": "C"},
        {"from": "C", "to": "D"},
        {"from": "D", "to": "A"},
        {"from": "N", "to": "M"},
        {"from": "M", "to": "C"},
        {"from": "M", "to": "D", "lanes": 2},
    ]
    return data


def test_town_file_loads_from_path(tmp_path: Path) -> None:
    town = load_town(_write(tmp_path, _junction_town()))
    assert town.name == "Tees"
    kinds = {j.id: j.kind for j in town.junctions.values()}
    assert {kinds[k] for k in "CDMN"} == {JunctionKind.SIGNALIZED}
    assert kinds["A"] == kinds["B"] == JunctionKind.CORNER
    assert all(len({town.light_groups[g].road for g in town.junctions[k].light_groups}) == 3 for k in "CDMN")
    assert sorted(lane.index for lane in town.road_lanes() if lane.road == "M-D") == [0, 0, 1, 1]
    assert all(lane.successors for lane in town.lanes)
    assert town.buildings


def test_loop_without_junctions_is_rejected() -> None:
    # a ring of corners has no way to turn around: each direction is a trap
    with pytest.raises(TownFileError, match="not strongly connected"):
        build_town(parse_town(_square()))


def _mutate(change):
    data = _square()
    change(data)
    return data


BAD = {
    "wrong format": (_mutate(lambda d: d.update(format="osm")), r"format must be 'lbw-town', got 'osm'"),
    "missing format": (_mutate(lambda d: d.pop("format")), r"format must be 'lbw-town', got None"),
    "unknown version": (_mutate(lambda d: d.update(version=2)), r"unsupported town file version 2 "),
    "unknown node": (
        _mutate(lambda d: d["roads"].append({"from": "A", "to": "Z"})),
        r"roads\[4\]: unknown node 'Z'",
    ),
    "dead end": (
        _mutate(
            lambda d: (
                d["nodes"].append({"id": "E", "xy": [50, 50]}),
                d["roads"].append({"from": "A", "to": "E"}),
            )
        ),
        r"node 'E' is a dead end",
    ),
    "isolated node": (
        _mutate(lambda d: d["nodes"].append({"id": "E", "xy": [50, 50]})),
        r"node 'E' has no road",
    ),
    "duplicate node": (
        _mutate(lambda d: d["nodes"].append({"id": "A", "xy": [5, 5]})),
        r"duplicate node id 'A'",
    ),
    "self loop": (_mutate(lambda d: d["roads"].append({"from": "A", "to": "A"})), r"same node 'A'"),
    "second road": (
        _mutate(lambda d: d["roads"].append({"from": "B", "to": "A"})),
        r"second road between 'B' and 'A'",
    ),
    "too many lanes": (
        _mutate(lambda d: d["roads"][0].update(lanes=4)),
        r"lanes must be 1, 2 or 3 per direction, got 4",
    ),
    "missing name": (_mutate(lambda d: d.pop("name")), r"missing field 'name'"),
    "missing roads": (_mutate(lambda d: d.pop("roads")), r"missing field 'roads'"),
    "bad bounds": (_mutate(lambda d: d.update(bounds=[0, 0, -1, 5])), r"xmax > xmin"),
    "bad point": (
        _mutate(lambda d: d["nodes"][0].update(xy=[1, 2, 3])),
        r"nodes\[0\]\.xy: expected \[x, y\]",
    ),
    "non-number": (
        _mutate(lambda d: d.update(lane_width="wide")),
        r"lane_width: expected a number, got 'wide'",
    ),
    "negative width": (_mutate(lambda d: d.update(lane_width=-3)), r"lane_width: must be > 0"),
    "roundabout of two roads": (
        _mutate(lambda d: d["nodes"][0].update(roundabout={"radius": 10})),
        r"roundabout 'A' needs >= 3 roads",
    ),
    "not an object": ([1, 2, 3], r"a town file is a JSON object"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_malformed_town_is_rejected(tmp_path: Path, case: str) -> None:
    data, message = BAD[case]
    with pytest.raises(TownFileError, match=message):
        parse_town(data)
    path = _write(tmp_path, data)
    with pytest.raises(TownFileError, match=message) as exc:
        load_town_spec(path)
    assert str(path) in str(exc.value)  # names the file
    with pytest.raises(TownFileError, match=message):
        load_town(path)


def test_invalid_json_text(tmp_path: Path) -> None:
    path = _write(tmp_path, '{"format": "lbw-town", "version": 1, "nodes": [')
    with pytest.raises(TownFileError, match="not valid JSON") as exc:
        load_town(path)
    assert str(path) in str(exc.value)
    with pytest.raises(TownFileError, match="not valid JSON"):
        load_town_spec(path)


def test_road_too_short_for_its_junctions(tmp_path: Path) -> None:
    data = _junction_town()
    data["nodes"][-2]["xy"] = [60, 110]  # M 10 m from C-D: sharp arms at C and D need long trims
    with pytest.raises(TownFileError, match="too short"):
        load_town(_write(tmp_path, data))


def test_road_too_short_message_names_file_and_road(tmp_path: Path) -> None:
    data = _junction_town()
    data["nodes"][-2]["xy"] = [60, 110]
    path = _write(tmp_path, data)
    with pytest.raises(TownFileError, match="too short") as exc:
        load_town(path)
    assert str(path) in str(exc.value) and "C-D" in str(exc.value)


def test_town_error_is_value_error() -> None:
    assert issubclass(TownFileError, ValueError)


def test_a_lanes_centre_point_is_its_position_on_the_centre_line() -> None:
    from lbw.sim.town import load_town

    for lane in load_town("Town03").lanes[:40]:
        for s in (-1.0, 0.0, lane.length / 3, lane.length, lane.length + 2.0):
            np.testing.assert_array_equal(lane.centre(s), lane.position(s))
