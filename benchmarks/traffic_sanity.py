"""Is background traffic sane? Collisions, deadlocks and where the time goes.

Runs a town with background traffic only (no ego) for some simulated minutes and reports
vehicle-vehicle collisions (per 10 simulated minutes), deadlock respawns, mean speed, and the share
of vehicle-time spent standing, split by what heads the queue (a red light, a pedestrian, a
junction without room, ...). Run:

    python benchmarks/traffic_sanity.py --town Town01 --traffic dense --minutes 10 --json
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter

from lbw.sim._expert_kernel import queue_heads
from lbw.sim.world import World
from lbw.sim.world_types import DT, EventType, WorldConfig

REASONS = ["free", "vehicle", "pedestrian", "light", "yield", "box", "route_end"]


def run(town: str, traffic: str, minutes: float, seed: int) -> dict:
    world = World(WorldConfig(town=town, traffic=traffic, seed=seed))
    steps = int(round(minutes * 60 / DT))
    pairs: set[tuple[int, int, int]] = set()
    standing: Counter[str] = Counter()
    speed_sum = 0.0
    for _ in range(steps):
        for e in world.step():
            if e.type == EventType.COLLISION_VEHICLE:
                pairs.add((min(e.agent, e.counterpart), max(e.agent, e.counterpart), e.step))
        heads = queue_heads(world.expert_leader)
        for r in world.expert_reason[heads[world.speed < 0.5]]:
            standing[REASONS[r]] += 1
        speed_sum += float(world.speed.mean())
    vehicle_steps = steps * world.n
    return {
        "town": town,
        "traffic": traffic,
        "seed": seed,
        "vehicles": world.n,
        "pedestrians": world.peds.count,
        "sim_minutes": minutes,
        "collisions_vehicle_vehicle": len(pairs),
        "collisions_per_10_min": round(len(pairs) * 10 / minutes, 2),
        "deadlock_respawns": world.respawns,
        "mean_speed": round(speed_sum / steps, 2),
        "standing_share_by_queue_head": {k: round(v / vehicle_steps, 3) for k, v in standing.most_common()},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--town", default="Town01")
    ap.add_argument("--traffic", default="dense")
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    result = run(args.town, args.traffic, args.minutes, args.seed)
    for k, v in result.items():
        print(f"{k:>30}: {v}", file=sys.stderr)
    if args.json:
        print(json.dumps(result))


if __name__ == "__main__":
    main()
