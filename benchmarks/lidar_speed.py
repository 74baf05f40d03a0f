"""The compiled LiDAR against pymunk's ray casts, in one run on the same scenes (docs/benchmarks.md).

Steps a dense-traffic world of each town and scans from the ego and from a random vehicle after
every step, with both casters on the same scene: the median time per scan of each (one thread)
and their ratio, and how often they disagree (ranges further apart than 1e-6 m; another object
named at an equal range, which happens only at exact ties such as two touching buildings or two
pedestrians waiting on the same spot):

    python benchmarks/lidar_speed.py --json
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from lbw.perception.lidar import scan, scan_pymunk
from lbw.sim.world import World
from lbw.sim.world_types import WorldConfig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--towns", nargs="+", default=["Town01", "Town02", "Town03"])
    ap.add_argument("--steps", type=int, default=100, help="world steps per town")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    fast_s: list[float] = []
    slow_s: list[float] = []
    rays = far = ties = 0
    worst = 0.0
    for k, town in enumerate(args.towns):
        world = World(WorldConfig(town=town, traffic="dense", seed=args.seed + k))
        rng = np.random.default_rng(args.seed + k)
        scan(world, 0)  # compiles (or loads the cached kernel) outside the timing
        for _ in range(args.steps):
            world.step()
            for vehicle in (0, int(rng.integers(world.n))):
                t0 = time.perf_counter()
                fast = scan(world, vehicle)
                t1 = time.perf_counter()
                slow = scan_pymunk(world, vehicle)
                t2 = time.perf_counter()
                fast_s.append(t1 - t0)
                slow_s.append(t2 - t1)
                gap = np.abs(fast.ranges - slow.ranges)
                worst = max(worst, float(gap.max()))
                far += int((gap > 1e-6).sum())
                ties += int((((fast.kind != slow.kind) | (fast.index != slow.index)) & (gap <= 1e-6)).sum())
                rays += len(gap)
    fast_ms, slow_ms = 1e3 * float(np.median(fast_s)), 1e3 * float(np.median(slow_s))
    out = {
        "scans": len(fast_s),
        "rays": rays,
        "compiled_ms_per_scan": round(fast_ms, 4),
        "pymunk_ms_per_scan": round(slow_ms, 4),
        "ratio": round(slow_ms / fast_ms, 2),
        "rays_further_than_1e-6_m": far,
        "max_range_difference_m": worst,
        "rays_naming_another_object_at_a_tie": ties,
    }
    if args.json:
        print(json.dumps(out))
    else:
        for key, value in out.items():
            print(f"{key:>36}: {value}")


if __name__ == "__main__":
    main()
