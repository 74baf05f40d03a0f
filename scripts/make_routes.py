"""Generate the suites' route files (lbw/sim/towns/<Town>.routes.json).

Each route set gets 25 start/goal pairs drawn with a fixed seed, with route lengths in the town's
range, every one checked drivable by the expert alone on an empty town. The Town03 adaptation
sets (``t3-nocrash``, ``t3-ob``) keep only routes that pass at least one held-out maneuver
(lbw.sim.maneuvers). Town01 also gets ``dev``, the development set of the ``dev-*`` suites.
Sets already in a file are kept as they are unless ``--redo`` is given. Run:

    python scripts/make_routes.py Town01 Town02 Town03 [--redo]
"""

from __future__ import annotations

import json
import sys

import numpy as np

from lbw.bench.suites import ROUTES_FORMAT, ROUTES_VERSION, routes_path
from lbw.sim.maneuvers import adaptation_split
from lbw.sim.planner import NoRouteError, RouteAnchor, plan_route
from lbw.sim.town import load_town
from lbw.sim.world import World
from lbw.sim.world_types import COLLISIONS, WorldConfig

LENGTHS = {"Town01": (250.0, 600.0), "Town02": (150.0, 400.0), "Town03": (250.0, 600.0)}
SET_SEEDS = {"nocrash": 11, "ob": 22}
HELD_OUT_SETS = {"t3-nocrash": 33, "t3-ob": 44}  # Town03 only
# development routes in the training town: controllers, defaults and model selection are chosen
# on these (PROTOCOL.md), never on the test towns' suites
DEV_SETS = {"Town01": {"dev": 55}}
PER_SET = 25


def drivable(town_name: str, route) -> bool:
    world = World(WorldConfig(town=town_name, traffic="empty", seed=0), ego_route=route)
    limit = route.length / (5 / 3.6) + 20.0
    while world.t < limit:
        events = world.step()
        if any(e.agent == 0 and e.type in COLLISIONS for e in events):
            return False
        if any(e.agent == 0 and e.type == "goal_reached" for e in events):
            return True
    return False


def _pose(lane, s: float) -> list[float]:
    return [round(float(v), 3) for v in (*lane.position(s), float(lane.heading_at(s)))]


def make(town_name: str, keep: dict[str, list]) -> dict:
    town = load_town(town_name)
    lo, hi = LENGTHS.get(town_name, (250.0, 600.0))
    lanes = [lane for lane in town.road_lanes() if lane.length > 20]
    held, _ = adaptation_split(town_name)
    sets = {**SET_SEEDS, **(HELD_OUT_SETS if held else {}), **DEV_SETS.get(town_name, {})}
    out: dict[str, list] = {}
    for name, seed in sets.items():
        if name in keep:
            out[name] = keep[name]
            continue
        rng = np.random.default_rng(seed)
        chosen: list[dict] = []
        while len(chosen) < PER_SET:
            a, b = rng.choice(len(lanes), 2, replace=False)
            sa = float(rng.uniform(5, lanes[a].length - 5))
            sb = float(rng.uniform(5, lanes[b].length - 5))
            try:
                route = plan_route(town, RouteAnchor(lanes[a].id, sa), RouteAnchor(lanes[b].id, sb))
            except NoRouteError:
                continue
            if name in HELD_OUT_SETS and not set(route.lanes) & held:
                continue
            if not lo <= route.length <= hi or not drivable(town_name, route):
                continue
            chosen.append(
                {"start": _pose(lanes[a], sa), "goal": _pose(lanes[b], sb), "length": round(route.length, 1)}
            )
            print(f"{town_name} {name} {len(chosen)}/{PER_SET}: {route.length:.0f} m", file=sys.stderr)
        out[name] = chosen
    return {"format": ROUTES_FORMAT, "version": ROUTES_VERSION, "town": town_name, "routes": out}


if __name__ == "__main__":
    redo = "--redo" in sys.argv
    for name in [a for a in sys.argv[1:] if a != "--redo"] or ["Town01", "Town02", "Town03"]:
        path = routes_path(name)
        keep = {} if redo or not path.exists() else json.loads(path.read_text())["routes"]
        data = make(name, keep)
        text = (
            "{\n"
            + ",\n".join(
                [f'  "format": "{data["format"]}"', f'  "version": {data["version"]}', f'  "town": "{name}"']
                + [
                    '  "routes": {\n'
                    + ",\n".join(
                        f'    "{k}": [\n' + ",\n".join("      " + json.dumps(r) for r in v) + "\n    ]"
                        for k, v in data["routes"].items()
                    )
                    + "\n  }"
                ]
            )
            + "\n}\n"
        )
        routes_path(name).write_text(text)
