"""A town of one's own gets route sets (``lbw routes``) and is benchmarked with no code change;
the route maker reproduces the shipped route files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from lbw.bench.routes import make_routes, make_set, route_lengths, route_sets
from lbw.bench.runner import BenchConfig
from lbw.bench.suites import SuiteError, get_suite, load_routes, routes_path, suite_episodes
from lbw.cli import app
from lbw.sim.town import load_town
from lbw.sim.town_spec import TOWNS_DIR

runner = CliRunner()

# never seen by the project: a loop with one through road and one T off it, 230 x 150 m of roads
USER_TOWN = {
    "format": "lbw-town",
    "version": 1,
    "name": "Ringwood",
    "bounds": [-20, -20, 250, 170],
    "lane_width": 3.5,
    "sidewalk_width": 3.0,
    "speed_limit_kmh": 30,
    "nodes": [
        {"id": "A", "xy": [0, 0]},
        {"id": "B", "xy": [110, 0]},
        {"id": "C", "xy": [230, 0]},
        {"id": "D", "xy": [0, 150]},
        {"id": "E", "xy": [110, 150]},
        {"id": "F", "xy": [230, 150]},
        {"id": "G", "xy": [110, 70]},
        {"id": "H", "xy": [230, 70]},
    ],
    "roads": [
        {"from": a, "to": b, "lanes": 1}
        for a, b in ["AB", "BC", "AD", "DE", "EF", "CH", "HF", "BG", "GE", "GH"]
    ],
}


def _user_town(folder: Path, **changes) -> Path:
    path = folder / "Ringwood.json"
    path.write_text(json.dumps(USER_TOWN | changes))
    return path


def test_lengths_follow_the_size_of_the_roads() -> None:
    """NoCrash's lengths for the shipped towns come out of the rule, with no table of names."""
    assert (route_lengths(load_town("Town02")).low, route_lengths(load_town("Town02")).high) == (150, 400)
    for town in ("Town01", "Town03"):
        lengths = route_lengths(load_town(town))
        assert (lengths.low, lengths.high) == (250, 600)


def test_the_route_maker_reproduces_the_shipped_files() -> None:
    for town, name, seed in [("Town02", "nocrash", 11), ("Town03", "t3-ob", 44), ("Town01", "dev", 55)]:
        shipped = json.loads((TOWNS_DIR / f"{town}.routes.json").read_text())["routes"][name]
        assert make_set(town, name, seed, per_set=2) == shipped[:2], (town, name)
    assert set(route_sets("Town03")) == {"nocrash", "ob", "t3-nocrash", "t3-ob"}
    assert set(route_sets("Town01")) == {"nocrash", "ob", "dev"}


def test_a_user_town_gets_routes_beside_its_file(tmp_path: Path) -> None:
    town = str(_user_town(tmp_path))
    path, data = make_routes(town, per_set=3)
    assert path == tmp_path / "Ringwood.routes.json" and routes_path(town) == path
    assert set(data["routes"]) == {"nocrash", "ob"}  # no held-out maneuvers, not the training town
    lengths = route_lengths(load_town(town))
    for routes in data["routes"].values():
        assert len(routes) == 3
        assert all(lengths.low <= r["length"] <= lengths.high for r in routes)
    episodes = suite_episodes(get_suite("nc-regular"), town)
    assert len(episodes) == 6 and episodes[0].id == "nc-regular-Ringwood-r00-s0"
    # a second call keeps what is there; more routes per set remake the short sets only
    assert make_routes(town, per_set=3)[1]["routes"] == data["routes"]


def test_routes_of_an_edited_town_are_refused_and_results_move(tmp_path: Path) -> None:
    town = str(_user_town(tmp_path))
    make_routes(town, per_set=2)
    key = BenchConfig(model="expert", suite="nc-empty", town=town).key()
    _user_town(tmp_path, speed_limit_kmh=40)  # the user edits the town after making routes
    with pytest.raises(SuiteError, match="another version of the town file.*--redo"):
        load_routes(town, "nocrash")
    with pytest.raises(SuiteError, match="--redo"):
        make_routes(town, per_set=2)
    make_routes(town, per_set=2, redo=True)
    assert BenchConfig(model="expert", suite="nc-empty", town=town).key() != key


def test_a_moved_town_keeps_its_benchmark_key(tmp_path: Path) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    first = str(_user_town(tmp_path / "a"))
    make_routes(first, per_set=2)
    second = str(_user_town(tmp_path / "b"))
    routes_path(second).write_text(routes_path(first).read_text())
    assert BenchConfig(model="expert", suite="nc-empty", town=first).key() == (
        BenchConfig(model="expert", suite="nc-empty", town=second).key()
    )
    # installed towns keep the keys they always had: the name, not a digest
    assert (
        BenchConfig(model="expert", suite="nc-empty").key()
        == BenchConfig(model="expert", suite="nc-empty", town="Town02").key()
    )


def test_a_town_without_routes_of_its_lengths_says_so(tmp_path: Path, monkeypatch) -> None:
    import lbw.bench.routes as routes

    town = str(_user_town(tmp_path))
    monkeypatch.setattr(routes, "route_lengths", lambda _: routes.LengthRange(5000.0, 6000.0))
    monkeypatch.setattr(routes, "TRIES_PER_ROUTE", 4)
    with pytest.raises(SuiteError, match=r"'Ringwood': found 0 of 2 drivable routes of 5000-6000 m"):
        make_routes(town, per_set=2)
    assert not routes_path(town).exists()  # nothing half-written


def test_cli_routes_then_expert_and_bench_on_a_user_town(tmp_path: Path) -> None:
    town = str(_user_town(tmp_path))
    missing = runner.invoke(app, ["expert", "--town", town, "--suite", "nc-empty", "--episodes", "1"])
    assert missing.exit_code == 2 and f"lbw routes --town {town}" in missing.output
    made = runner.invoke(app, ["routes", "--town", town, "--per-set", "2", "--json"])
    assert made.exit_code == 0, made.output
    out = json.loads(made.stdout.strip().splitlines()[-1])
    assert out["sets"] == {"nocrash": 2, "ob": 2} and out["lengths_m"] == [150.0, 400.0]
    suite = ["--town", town, "--suite", "nc-empty", "--episodes", "1", "--json"]
    expert = runner.invoke(app, ["expert", *suite])
    assert expert.exit_code == 0, expert.output
    assert json.loads(expert.stdout.strip().splitlines()[-1])["success_rate"] == 1.0
    bench = runner.invoke(app, ["bench", "--model", "oracle", *suite])
    assert bench.exit_code == 0, bench.output
    assert json.loads(bench.stdout.strip().splitlines()[-1])["episodes"] == 1


def test_cli_routes_refuses_bad_input(tmp_path: Path) -> None:
    unknown = runner.invoke(app, ["routes", "--town", str(tmp_path / "Nowhere.json")])
    assert unknown.exit_code == 2 and "unknown town" in unknown.output
    bad = runner.invoke(app, ["routes", "--town", str(_user_town(tmp_path)), "--per-set", "0"])
    assert bad.exit_code == 2 and "--per-set" in bad.output
