"""Simulation speed: LbW Lab's ``World`` against highway-env's ``intersection-v0``.

What is measured, in one run, on one CPU core each (single process, no rendering):

* ours: steps/s of ``World(WorldConfig(town="Town01", traffic="regular"))`` (20 expert-driven
  vehicles and 50 pedestrians, dt = 0.1 s), calling ``world.step()`` with no arguments. Each repeat
  builds a world with its own seed, runs 50 warm-up steps (numba compiles its kernels on the first
  steps) and then times ``--steps`` steps.
* highway-env: env steps/s of ``intersection-v0`` at a 10 Hz policy frequency (the same 0.1 s per
  step as ours) with about 15 IDM vehicles, stepping the ego with the fixed IDLE action. Episodes
  that end are reset; reset time is not counted.

highway-env is the comparison because it is the closest widely used tool: a 2D, pure-Python,
multi-agent simulator of vehicles at a junction that driving-policy (RL/imitation) researchers
train on. Each figure is the median over ``--repeats`` seeds; ``ratio`` is ours / highway-env.

    pip install -e '.[bench]'
    python benchmarks/sim_speed.py --json
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import statistics
import sys
import time
import warnings

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # pygame (imported by highway-env) must not open a window
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

WARMUP = 50  # [steps] ours, before timing
HW_WARMUP = 10  # [steps] highway-env, before timing
IDLE = 1  # DiscreteMetaAction index of IDLE in intersection-v0
HW_CONFIG = {
    "policy_frequency": 10,  # [Hz] one env step = 0.1 s, as ours
    # [Hz] one physics sub-step of 0.1 s per env step; the default 15 (15 // 10 = 1 sub-step) would
    # advance the world only 1/15 s per 0.1 s env step
    "simulation_frequency": 10,
    "initial_vehicle_count": 20,  # with the spawn rate, keeps about 15 vehicles on the road
    "spawn_probability": 0.8,
    "duration": 10_000,  # [s] no time-limit truncation; episodes end when the ego arrives or crashes
    "offscreen_rendering": True,
}


def bench_ours(steps: int, repeats: int) -> tuple[float, int, int]:
    """Median steps/s, and the (vehicles, pedestrians) simulated."""
    from lbw.sim.world import World
    from lbw.sim.world_types import WorldConfig

    rates = []
    for seed in range(repeats):
        world = World(WorldConfig(town="Town01", traffic="regular", seed=seed))
        for _ in range(WARMUP):
            world.step()
        t0 = time.perf_counter()
        for _ in range(steps):
            world.step()
        rates.append(steps / (time.perf_counter() - t0))
    return statistics.median(rates), world.n, world.peds.count


def bench_highway_env(steps: int, repeats: int) -> tuple[float, float]:
    """Median env steps/s, and the mean number of vehicles on the road over the timed steps."""
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers the environments)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "intersection-v0 is out of date"
        env = gym.make("intersection-v0", config=HW_CONFIG, render_mode=None)
    rates, counts = [], []
    for seed in range(repeats):
        env.reset(seed=seed)
        for _ in range(HW_WARMUP):
            _, _, terminated, truncated, _ = env.step(IDLE)
            if terminated or truncated:
                env.reset()
        elapsed = 0.0
        for _ in range(steps):
            t0 = time.perf_counter()
            _, _, terminated, truncated, _ = env.step(IDLE)
            elapsed += time.perf_counter() - t0
            counts.append(len(env.unwrapped.road.vehicles))
            if terminated or truncated:
                env.reset()
        rates.append(steps / elapsed)
    env.close()
    return statistics.median(rates), statistics.fmean(counts)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="timed steps of ours per repeat")
    parser.add_argument("--hw-steps", type=int, default=500, help="timed steps of highway-env per repeat")
    parser.add_argument("--repeats", type=int, default=5, help="repeats (seeds); the median is reported")
    parser.add_argument("--json", action="store_true", help="JSON results as the last stdout line")
    args = parser.parse_args()
    if importlib.util.find_spec("highway_env") is None:
        print("highway-env is not installed: pip install -e '.[bench]'", file=sys.stderr)
        return 2
    from importlib.metadata import version

    ours, n_vehicles, n_peds = bench_ours(args.steps, args.repeats)
    hw, hw_vehicles = bench_highway_env(args.hw_steps, args.repeats)
    result = {
        "ours_steps_per_s": round(ours, 1),
        "highway_env_steps_per_s": round(hw, 1),
        "ratio": round(ours / hw, 2),
        "ours_vehicles": n_vehicles,
        "ours_pedestrians": n_peds,
        "highway_env_vehicles": round(hw_vehicles, 1),
        "repeats": args.repeats,
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
    }
    hw_label = f"highway-env {version('highway-env')} intersection-v0"
    print(
        f"ours (Town01 regular, {n_vehicles} vehicles + {n_peds} pedestrians): {ours:,.0f} steps/s\n"
        f"{hw_label} (10 Hz, {hw_vehicles:.1f} vehicles on average): "
        f"{hw:,.0f} steps/s\n"
        f"ratio ours / highway-env: {ours / hw:.1f}x  (median of {args.repeats}; {args.steps} and "
        f"{args.hw_steps} timed steps per repeat; Python {result['python']}, {result['cpu_count']} CPUs)",
        file=sys.stderr,
    )
    if args.json:
        print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
