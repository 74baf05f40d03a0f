"""Make a town's route sets: the start/goal pairs the suites drive (``lbw routes``).

Each set gets ``per_set`` pairs drawn with the set's own seed, with route lengths in the town's
range (:func:`route_lengths`: from the size of its road network, not from its name), every one
checked drivable by the expert alone on the empty town. The held-out sets (``t3-nocrash``,
``t3-ob``) exist only for a town with held-out maneuvers (lbw.sim.maneuvers) and keep only routes
that pass one; Town01 also gets ``dev``, the development routes of the ``dev-*`` suites. Sets
already in the file are kept as they are unless ``redo``.

The file goes beside the town: ``lbw/sim/towns/<Town>.routes.json`` for an installed town,
``<stem>.routes.json`` next to a town file of one's own, and records the town file's SHA-256 so
that routes made for another version of the town are refused (:func:`lbw.bench.suites.load_routes`).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lbw.bench.suites import ROUTES_FORMAT, ROUTES_VERSION, SuiteError, routes_path, town_digest
from lbw.sim.maneuvers import adaptation_split
from lbw.sim.planner import NoRouteError, Route, RouteAnchor, plan_route
from lbw.sim.town import Lane, Town, load_town
from lbw.sim.world import World
from lbw.sim.world_types import COLLISIONS, Traffic, WorldConfig

NOCRASH_SETS = {"nocrash": 11, "ob": 22}  # every town
HELD_OUT_SETS = {"t3-nocrash": 33, "t3-ob": 44}  # towns with held-out maneuvers (Town03)
# development routes in the training town: controllers, defaults and model selection are chosen
# on these (docs/protocol.md), never on the test towns' suites
DEV_SETS = {"Town01": {"dev": 55}}
PER_SET = 25
TRIES_PER_ROUTE = 200  # candidate pairs drawn per route asked before giving up on a set
Progress = Callable[[str, int, int], None]  # (set, routes found, routes asked)


@dataclass(frozen=True)
class LengthRange:
    low: float  # [m]
    high: float  # [m]


def route_lengths(town: Town) -> LengthRange:
    """The route lengths of a town's suites, from the size of its roads: 0.8 and 2.05 times the
    mean side of the roads' bounding box, between 40 and 250 m and between twice that and 600 m,
    in steps of 10 m. Town02 (190 x 190 m of roads) gets 150-400 m, Town01 and Town03 250-600 m:
    NoCrash's lengths for CARLA's towns."""
    xy = np.concatenate([lane.points for lane in town.road_lanes()])
    side = float(np.mean(xy.max(axis=0) - xy.min(axis=0)))
    low = float(np.clip(0.8 * side, 40.0, 250.0))
    high = float(np.clip(2.05 * side, 2 * low, 600.0))
    return LengthRange(round(low, -1), round(high, -1))


def route_sets(town_name: str) -> dict[str, int]:
    """The sets a town's suites need (name -> seed)."""
    held, _ = adaptation_split(town_name)
    return {**NOCRASH_SETS, **(HELD_OUT_SETS if held else {}), **DEV_SETS.get(load_town(town_name).name, {})}


def drivable(town_name: str, route: Route) -> bool:
    """The expert, alone in the town, reaches the goal without a collision in NoCrash's time."""
    world = World(WorldConfig(town=town_name, traffic=Traffic.EMPTY, seed=0), ego_route=route)
    limit = route.length / (5 / 3.6) + 20.0
    while world.t < limit:
        events = world.step()
        if any(e.agent == 0 and e.type in COLLISIONS for e in events):
            return False
        if any(e.agent == 0 and e.type == "goal_reached" for e in events):
            return True
    return False


def _pose(lane: Lane, s: float) -> list[float]:
    return [round(float(v), 3) for v in (*lane.position(s), float(lane.heading_at(s)))]


def make_set(
    town_name: str,
    name: str,
    seed: int,
    per_set: int = PER_SET,
    progress: Progress | None = None,
) -> list[dict]:
    """``per_set`` drivable start/goal pairs of set ``name``, or a ``SuiteError`` saying why not."""
    town = load_town(town_name)
    lengths = route_lengths(town)
    lanes = [lane for lane in town.road_lanes() if lane.length > 20]
    if len(lanes) < 2:
        raise SuiteError(f"town {town.name!r} has fewer than two road lanes longer than 20 m: no routes")
    held = adaptation_split(town_name)[0] if name in HELD_OUT_SETS else frozenset()
    rng = np.random.default_rng(seed)
    chosen: list[dict] = []
    for _ in range(TRIES_PER_ROUTE * per_set):
        if len(chosen) == per_set:
            return chosen
        a, b = rng.choice(len(lanes), 2, replace=False)
        sa = float(rng.uniform(5, lanes[a].length - 5))
        sb = float(rng.uniform(5, lanes[b].length - 5))
        try:
            route = plan_route(town, RouteAnchor(lanes[a].id, sa), RouteAnchor(lanes[b].id, sb))
        except NoRouteError:
            continue
        if held and not set(route.lanes) & held:
            continue
        if not lengths.low <= route.length <= lengths.high or not drivable(town_name, route):
            continue
        start, goal = _pose(lanes[a], sa), _pose(lanes[b], sb)
        chosen.append({"start": start, "goal": goal, "length": round(route.length, 1)})
        if progress:
            progress(name, len(chosen), per_set)
    if len(chosen) == per_set:
        return chosen
    raise SuiteError(
        f"town {town.name!r}: found {len(chosen)} of {per_set} drivable routes of "
        f"{lengths.low:.0f}-{lengths.high:.0f} m for set {name!r} in {TRIES_PER_ROUTE * per_set} tries; "
        "the town's roads may be too short or too little connected for NoCrash-length routes"
    )


def make_routes(
    town_name: str,
    per_set: int = PER_SET,
    seed: int | None = None,
    redo: bool = False,
    progress: Progress | None = None,
) -> tuple[Path, dict]:
    """Write the town's routes file (keeping the sets it has unless ``redo``); its path and data.
    ``seed`` None: every set's own seed (the shipped files); else one derived from both."""
    path = routes_path(town_name)
    stored = {} if redo or not path.exists() else json.loads(path.read_text())
    kept, digest = stored.get("routes", {}), town_digest(town_name)
    if kept and stored.get("town_sha256", digest) != digest:
        raise SuiteError(f"{path} was made for another version of the town file: give --redo to remake it")
    routes = {}
    for name, set_seed in route_sets(town_name).items():
        if name in kept and len(kept[name]) >= per_set:
            routes[name] = kept[name]
            continue
        derived = (
            np.random.SeedSequence([seed, set_seed]).generate_state(1)[0] if seed is not None else set_seed
        )
        rng_seed = int(derived)
        routes[name] = make_set(town_name, name, rng_seed, per_set, progress)
    data = {
        "format": ROUTES_FORMAT,
        "version": ROUTES_VERSION,
        "town": load_town(town_name).name,
        "town_sha256": digest,
        "routes": routes,
    }
    path.write_text(routes_text(data))
    return path, data


def routes_text(data: dict) -> str:
    """The file's text: one route per line, so a diff shows which routes changed."""
    head = [f'  "{k}": {json.dumps(v)}' for k, v in data.items() if k != "routes"]
    sets = ",\n".join(
        f'    "{name}": [\n' + ",\n".join("      " + json.dumps(r) for r in routes) + "\n    ]"
        for name, routes in data["routes"].items()
    )
    return "{\n" + ",\n".join([*head, '  "routes": {\n' + sets + "\n  }"]) + "\n}\n"
