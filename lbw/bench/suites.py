"""Benchmark suites (docs/protocol.md): routes, traffic, success and time-out rules.

Routes are data files ``lbw/sim/towns/<Town>.routes.json``, or ``<stem>.routes.json`` beside a
town file of one's own (format ``lbw-routes`` version 1, made by ``lbw routes``, lbw.bench.routes):
25 start/goal pairs per route set, stored as world poses so they survive builder changes. The
three NoCrash suites share the ``nocrash`` set (as in NoCrash); ``ob`` has its own; the Town03
adaptation suites use ``t3-nocrash`` and ``t3-ob``, whose every route passes a held-out maneuver.
Each route runs under two traffic seeds, so a suite has 50 episodes.

The ``dev-*`` suites are for development, not for reporting: NoCrash's rules on Town01's own
``dev`` routes (the training town) under traffic seeds of their own (10, 11), disjoint from
every test suite's routes and seeds. Controllers, defaults and model choices are made on them
(docs/protocol.md); the Town02 and Town03 suites only produce the reported numbers.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from lbw.sim.planner import Route, anchor_at, plan_route
from lbw.sim.town import Town
from lbw.sim.town_spec import TOWNS_DIR, town_path
from lbw.sim.world_types import Traffic
from lbw.versioned_json import read_versioned

ROUTES_FORMAT = "lbw-routes"
ROUTES_VERSION = 1
TRAFFIC_SEEDS = (0, 1)
DEV_TRAFFIC_SEEDS = (10, 11)


class SuiteError(ValueError):
    """Unknown suite, or a routes file that is missing or malformed."""


@dataclass(frozen=True)
class Suite:
    name: str
    route_set: str
    traffic: Traffic
    end_on_collision: bool  # NoCrash: any collision fails the episode; OB: counted only
    timeout_speed: float  # [m/s] time-out = route length / this + timeout_extra
    timeout_extra: float  # [s]
    default_town: str
    success_radius: float = 5.0  # [m] the episode's world ends it within this of the goal
    traffic_seeds: tuple[int, ...] = TRAFFIC_SEEDS  # each route runs once under each

    def timeout(self, route_length: float) -> float:
        return route_length / self.timeout_speed + self.timeout_extra


SUITES: dict[str, Suite] = {
    s.name: s
    for s in [
        Suite("nc-empty", "nocrash", Traffic.EMPTY, True, 5 / 3.6, 20.0, "Town02"),
        Suite("nc-regular", "nocrash", Traffic.REGULAR, True, 5 / 3.6, 20.0, "Town02"),
        Suite("nc-dense", "nocrash", Traffic.DENSE, True, 5 / 3.6, 20.0, "Town02"),
        Suite("ob", "ob", Traffic.REGULAR, False, 10 / 3.6, 10.0, "Town02"),
        # Town03 adaptation: routes through held-out maneuvers (lbw.sim.maneuvers)
        Suite("t3-nc-regular", "t3-nocrash", Traffic.REGULAR, True, 5 / 3.6, 20.0, "Town03"),
        Suite("t3-nc-dense", "t3-nocrash", Traffic.DENSE, True, 5 / 3.6, 20.0, "Town03"),
        Suite("t3-ob", "t3-ob", Traffic.REGULAR, False, 10 / 3.6, 10.0, "Town03"),
        # development: Town01's own routes and traffic seeds (never reported as results)
        Suite(
            "dev-nc-empty",
            "dev",
            Traffic.EMPTY,
            True,
            5 / 3.6,
            20.0,
            "Town01",
            traffic_seeds=DEV_TRAFFIC_SEEDS,
        ),
        Suite(
            "dev-nc-regular",
            "dev",
            Traffic.REGULAR,
            True,
            5 / 3.6,
            20.0,
            "Town01",
            traffic_seeds=DEV_TRAFFIC_SEEDS,
        ),
        Suite(
            "dev-nc-dense",
            "dev",
            Traffic.DENSE,
            True,
            5 / 3.6,
            20.0,
            "Town01",
            traffic_seeds=DEV_TRAFFIC_SEEDS,
        ),
    ]
}


def get_suite(name: str) -> Suite:
    try:
        return SUITES[name]
    except KeyError:
        raise SuiteError(f"unknown suite {name!r}; available: {', '.join(SUITES)}") from None


@dataclass(frozen=True)
class RouteSpec:
    index: int
    start: tuple[float, float, float]  # x [m], y [m], yaw [rad]
    goal: tuple[float, float, float]


def is_town_file(town: str) -> bool:
    """``town`` names a town file (``path/MyTown.json``) rather than an installed town."""
    return Path(town).suffix == ".json"


def town_label(town: str) -> str:
    """The name episodes and tables use: an installed town's name, a town file's stem."""
    return Path(town).stem if is_town_file(town) else town


def routes_path(town: str) -> Path:
    """``lbw/sim/towns/<Town>.routes.json``, or ``<stem>.routes.json`` beside a town file."""
    if is_town_file(town):
        return Path(town).with_name(f"{Path(town).stem}.routes.json")
    return TOWNS_DIR / f"{town}.routes.json"


def load_routes(town: str, route_set: str) -> list[RouteSpec]:
    path = routes_path(town)
    if not path.exists():
        make = f"lbw routes --town {town}"
        raise SuiteError(f"no routes file for town {town!r} (expected {path}; make it with `{make}`)")
    data = read_versioned(path, ROUTES_FORMAT, ROUTES_VERSION, SuiteError, "route file")
    recorded = data.get("town_sha256")
    if recorded is not None and recorded != town_digest(town):
        raise SuiteError(
            f"{path} was made for another version of the town file: "
            f"remake it with `lbw routes --town {town} --redo`"
        )
    sets = data.get("routes", {})
    if route_set not in sets:
        raise SuiteError(f"{path}: no route set {route_set!r} (has {', '.join(sets)})")
    return [RouteSpec(i, tuple(r["start"]), tuple(r["goal"])) for i, r in enumerate(sets[route_set])]  # type: ignore[arg-type]


def town_identity(town: str) -> str:
    """What names the town in a benchmark's key: an installed town's name; for a town file, its
    stem and the SHA-256 of the town and routes files, so that results follow the files' content
    (a moved file keeps them, an edited town or remade routes does not)."""
    if not is_town_file(town):
        return town
    routes = routes_path(town)
    routes_digest = _file_digest(str(routes.resolve()), routes.stat().st_mtime_ns) if routes.exists() else ""
    both = hashlib.sha256((town_digest(town) + routes_digest).encode()).hexdigest()
    return f"{town_label(town)}@{both[:16]}"


@lru_cache(maxsize=16)
def _file_digest(path: str, mtime_ns: int) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def town_digest(town: str) -> str:
    """SHA-256 of the town file's bytes (cached while the file is unchanged)."""
    path = town_path(town).resolve()
    return _file_digest(str(path), path.stat().st_mtime_ns)


def route_for(town: Town, spec: RouteSpec) -> Route:
    """Plan the dense route of a stored start/goal pair."""
    start = anchor_at(town, np.array(spec.start[:2]), spec.start[2])
    goal = anchor_at(town, np.array(spec.goal[:2]), spec.goal[2])
    return plan_route(town, start, goal)


@dataclass(frozen=True)
class EpisodeSpec:
    suite: str
    town: str
    route: int
    traffic_seed: int

    @property
    def id(self) -> str:
        return f"{self.suite}-{town_label(self.town)}-r{self.route:02d}-s{self.traffic_seed}"


def suite_episodes(suite: Suite, town: str) -> list[EpisodeSpec]:
    """The suite's episodes in order: every route under each traffic seed (route-major)."""
    routes = load_routes(town, suite.route_set)
    return [EpisodeSpec(suite.name, town, r.index, seed) for r in routes for seed in suite.traffic_seeds]
