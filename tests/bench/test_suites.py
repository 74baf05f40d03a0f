"""Suites and their route files: 25 routes per set and town, plannable, drivable by the expert."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest

from lbw.bench.episode import Outcome, run_episode
from lbw.bench.suites import (
    SUITES,
    EpisodeSpec,
    RouteSpec,
    SuiteError,
    get_suite,
    is_town_file,
    load_routes,
    route_for,
    routes_path,
    suite_episodes,
    town_digest,
    town_identity,
    town_label,
)
from lbw.sim.town import load_town
from lbw.sim.town_spec import TOWNS_DIR

TOWNS = ["Town01", "Town02", "Town03"]


@pytest.mark.parametrize(
    "town, route_set", [(t, s) for t in TOWNS for s in ("nocrash", "ob")] + [("Town01", "dev")]
)
def test_route_sets_have_25_plannable_routes(town: str, route_set: str) -> None:
    t = load_town(town)
    routes = load_routes(town, route_set)
    assert len(routes) == 25
    stored = json.loads(routes_path(town).read_text())["routes"][route_set]
    for spec, raw in zip(routes, stored, strict=True):
        route = route_for(t, spec)
        assert abs(route.length - raw["length"]) < 2.0  # the stored length is what we plan today
        assert 100.0 < route.length < 1200.0


def test_dev_suites_are_town01_and_disjoint_from_every_test_suite() -> None:
    """Development happens on Town01's own routes under traffic seeds no test suite uses, so no
    dev episode is a test episode (docs/protocol.md: never tune on the test towns)."""
    dev = [s for s in SUITES.values() if s.name.startswith("dev-")]
    assert {s.name for s in dev} == {"dev-nc-empty", "dev-nc-regular", "dev-nc-dense"}
    test_towns = {s.default_town for s in SUITES.values() if not s.name.startswith("dev-")}
    test_seeds = {seed for s in SUITES.values() if not s.name.startswith("dev-") for seed in s.traffic_seeds}
    for s in dev:
        assert s.default_town == "Town01" and s.default_town not in test_towns
        assert not set(s.traffic_seeds) & test_seeds and s.end_on_collision
        assert len(load_routes("Town01", s.route_set)) == 25
        assert len(suite_episodes(s, s.default_town)) == 50
    dev_routes = {tuple(r.start) for r in load_routes("Town01", "dev")}
    for route_set in ("nocrash", "ob"):
        assert not dev_routes & {tuple(r.start) for r in load_routes("Town01", route_set)}


def test_suite_rules() -> None:
    t3 = {"t3-nc-regular", "t3-nc-dense", "t3-ob"}
    dev = {"dev-nc-empty", "dev-nc-regular", "dev-nc-dense"}
    assert set(SUITES) == {"nc-empty", "nc-regular", "nc-dense", "ob"} | t3 | dev
    for name in ("nc-empty", "nc-regular", "nc-dense", "t3-nc-regular", "t3-nc-dense"):
        s = get_suite(name)
        assert s.end_on_collision and s.route_set == ("t3-nocrash" if name in t3 else "nocrash")
        assert s.timeout(360.0) == pytest.approx(360.0 / (5 / 3.6) + 20.0)
    for name in ("ob", "t3-ob"):
        ob = get_suite(name)
        assert not ob.end_on_collision and ob.timeout(360.0) == pytest.approx(360.0 / (10 / 3.6) + 10.0)
        assert len(suite_episodes(ob, ob.default_town)) == 50
    assert all(get_suite(n).default_town == "Town03" for n in t3)


def test_unknown_suite_and_missing_routes() -> None:
    with pytest.raises(SuiteError, match="unknown suite 'nc-x'"):
        get_suite("nc-x")
    with pytest.raises(SuiteError, match="no route set 'mystery'"):
        load_routes("Town02", "mystery")


def test_one_episode_end_to_end() -> None:
    result = run_episode(EpisodeSpec("nc-empty", "Town02", 0, 0))
    assert result.outcome == Outcome.SUCCESS, result.reason
    assert result.route_completion > 0.95 and result.km_driven > 0.1


@pytest.mark.slow
@pytest.mark.parametrize("town", TOWNS)
@pytest.mark.parametrize("suite", ["nc-empty", "ob"])
def test_every_route_is_drivable_by_the_expert(town: str, suite: str) -> None:
    s = get_suite(suite)
    failures = [
        (spec.route, r.reason)
        for spec in suite_episodes(s, town)
        if spec.traffic_seed == 0 and (r := run_episode(spec)).outcome != Outcome.SUCCESS
    ]
    assert failures == [] if suite == "nc-empty" else len(failures) <= 1, failures


def test_route_file_errors_name_the_file_and_what_is_wrong(tmp_path, monkeypatch) -> None:
    path = tmp_path / "Mine.routes.json"
    monkeypatch.setattr("lbw.bench.suites.routes_path", lambda town: path)
    missing = f"no routes file for town 'Mine' \\(expected {path}; make it with `lbw routes --town Mine`\\)"
    with pytest.raises(SuiteError, match=missing):
        load_routes("Mine", "nocrash")
    path.write_text("{not json")
    with pytest.raises(SuiteError, match=f"{path}: not valid JSON"):
        load_routes("Mine", "nocrash")
    for header, message in (
        ({"format": "lbw-routes", "version": 2}, "unsupported route file version 2 \\(this build reads 1\\)"),
        ({"format": "other", "version": 1}, "format must be 'lbw-routes', got 'other'"),
        ([], "a route file is a JSON object"),
    ):
        path.write_text(json.dumps(header))
        with pytest.raises(SuiteError, match=f"{path}: {message}"):
            load_routes("Mine", "nocrash")
    path.write_text(json.dumps({"format": "lbw-routes", "version": 1}))
    with pytest.raises(SuiteError, match=r"no route set 'nocrash' \(has \)"):
        load_routes("Mine", "nocrash")
    routes = {
        "a": [{"start": [1, 2, 0.5], "goal": [3, 4, 1.5]}, {"start": [5, 6, 0], "goal": [7, 8, 0]}],
        "b": [],
    }
    path.write_text(json.dumps({"format": "lbw-routes", "version": 1, "routes": routes}))
    with pytest.raises(SuiteError, match=r"no route set 'c' \(has a, b\)"):
        load_routes("Mine", "c")
    specs = load_routes("Mine", "a")
    assert [(r.index, r.start, r.goal) for r in specs] == [
        (0, (1, 2, 0.5), (3, 4, 1.5)),
        (1, (5, 6, 0), (7, 8, 0)),
    ]


def test_an_unknown_suite_lists_the_suites() -> None:
    with pytest.raises(SuiteError) as err:
        get_suite("nc-x")
    assert str(err.value).endswith("available: " + ", ".join(SUITES))


def test_a_suites_episodes_are_route_major_under_its_traffic_seeds() -> None:
    suite = get_suite("nc-regular")
    episodes = suite_episodes(suite, "Town01")
    seeds = list(suite.traffic_seeds)
    assert len(episodes) == 25 * len(seeds)
    assert episodes[: len(seeds) + 1] == [EpisodeSpec("nc-regular", "Town01", 0, s) for s in seeds] + [
        EpisodeSpec("nc-regular", "Town01", 1, seeds[0])
    ]


def test_a_stored_heading_picks_the_lane_of_a_two_way_road() -> None:
    """On the centre line of a two-way road both lanes are as near: the stored yaw decides, for the
    start and for the goal."""
    town = load_town("Town01")
    spec = load_routes("Town01", "nocrash")[0]

    def on_centre(pose: tuple[float, float, float], heading: float) -> tuple[float, float, float]:
        x, y, yaw = pose
        half = town.lane_width / 2  # towards the oncoming lane (left of the heading)
        return (x - np.sin(yaw) * half, y + np.cos(yaw) * half, heading)

    def agrees(a: float, b: float) -> bool:
        return abs((a - b + np.pi) % (2 * np.pi) - np.pi) < np.pi / 3

    for flip in (0.0, np.pi):
        start = on_centre(spec.start, spec.start[2] + flip)
        assert agrees(float(route_for(town, RouteSpec(0, start, spec.goal)).yaw[0]), start[2])
        goal = on_centre(spec.goal, spec.goal[2] + flip)
        assert agrees(float(route_for(town, RouteSpec(0, spec.start, goal)).yaw[-1]), goal[2])


# --- towns of one's own: where their routes live, what names them -------------------------------


def test_a_town_file_is_told_from_an_installed_town_and_named_by_its_stem() -> None:
    assert is_town_file("my/Ringwood.json") and is_town_file("Ringwood.json")
    assert not is_town_file("Town02") and not is_town_file("my/Ringwood.json.bak")
    assert town_label("my/Ringwood.json") == "Ringwood" and town_label("Town02") == "Town02"
    assert routes_path("my/Ringwood.json") == Path("my/Ringwood.routes.json")
    assert routes_path("Town02") == TOWNS_DIR / "Town02.routes.json"
    spec = EpisodeSpec("nc-regular", "my/Ringwood.json", 3, 1)
    assert spec.id == "nc-regular-Ringwood-r03-s1"


def test_a_town_file_is_named_by_the_content_of_its_town_and_routes(tmp_path) -> None:
    town = tmp_path / "Mine.json"
    town.write_text("town v1")
    assert town_digest(str(town)) == hashlib.sha256(b"town v1").hexdigest()
    assert town_identity("Town02") == "Town02"  # installed towns: their name, as always
    without_routes = town_identity(str(town))
    routes = tmp_path / "Mine.routes.json"
    routes.write_text("routes v1")
    with_routes = town_identity(str(town))
    label, digest = with_routes.split("@")
    expected = hashlib.sha256(
        (hashlib.sha256(b"town v1").hexdigest() + hashlib.sha256(b"routes v1").hexdigest()).encode()
    )
    assert label == "Mine" and digest == expected.hexdigest()[:16] and with_routes != without_routes
    routes.write_text("routes v2")
    os.utime(routes, ns=(routes.stat().st_atime_ns, routes.stat().st_mtime_ns + 10**9))
    assert town_identity(str(town)) != with_routes  # remade routes: other results
    town.write_text("town v2")
    os.utime(town, ns=(town.stat().st_atime_ns, town.stat().st_mtime_ns + 10**9))
    assert town_digest(str(town)) == hashlib.sha256(b"town v2").hexdigest()  # the cache follows the file


def test_routes_made_for_another_version_of_the_town_are_refused(tmp_path) -> None:
    town = tmp_path / "Mine.json"
    town.write_text("town v1")
    routes = {"nocrash": [{"start": [1, 2, 0.5], "goal": [3, 4, 1.5]}]}
    header = {"format": "lbw-routes", "version": 1, "routes": routes}
    routes_path(str(town)).write_text(json.dumps({**header, "town_sha256": town_digest(str(town))}))
    assert [r.start for r in load_routes(str(town), "nocrash")] == [(1, 2, 0.5)]
    routes_path(str(town)).write_text(json.dumps({**header, "town_sha256": "0" * 64}))
    with pytest.raises(SuiteError, match=r"Mine.routes.json was made for another version of the town file: "):
        load_routes(str(town), "nocrash")
    with pytest.raises(SuiteError, match=rf"`lbw routes --town {town} --redo`"):
        load_routes(str(town), "nocrash")
    routes_path(str(town)).write_text(json.dumps(header))  # no digest recorded (the shipped files)
    assert len(load_routes(str(town), "nocrash")) == 1
