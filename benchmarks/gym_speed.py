"""Gymnasium env speed: ``lbw/Town02-v0`` with ``obs="state"`` and ``obs="bev"`` against highway-env's
``highway-v0`` with its top-down image observation.

What is measured, in one run, one process (no rendering beyond what an observation draws):

* ours: env steps/s of ``gym.make("lbw/Town02-v0", obs=...)`` (random routes, regular traffic:
  15 expert-driven vehicles and 50 pedestrians, 0.1 s per step). ``"state"`` is the
  low-dimensional observation; ``"bev"`` the ego's perceived BEV (LiDAR, noisy detections,
  8 x 96 x 96 planes with the visibility plane, as the learned agent sees it; lbw.bench.gym_env).
* highway-env: env steps/s of ``highway-v0`` with the ``GrayscaleObservation`` of highway-env's
  documentation (:data:`HW_OBSERVATION`: 4 stacked 128 x 64 top-down grey frames), at a 10 Hz
  policy and simulation frequency (0.1 s per step, as ours), and at its default 1 Hz policy /
  15 Hz simulation (1 s of 15 sub-steps per step).

Every env is driven by its action space's random samples (seeded); an episode that ends is reset,
and reset time is not counted. The repeats alternate between the envs so that a change of the
machine's load touches them alike; each figure is the median over ``--repeats``.

highway-env is not a dependency of the project; install it for the benchmark only::

    pip install highway-env==1.10.1        # or: pip install -e '.[bench]'
    python benchmarks/gym_speed.py --json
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
from collections.abc import Callable
from importlib.metadata import version

import gymnasium as gym

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # pygame (imported by highway-env) must not open a window
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

HIGHWAY_INSTALL = "pip install highway-env==1.10.1"
WARMUP = 20  # [steps] per env before the first timed repeat (numba compiles on the first steps)
HW_OBSERVATION = {
    "type": "GrayscaleObservation",
    "observation_shape": (128, 64),
    "stack_size": 4,
    "weights": [0.2989, 0.5870, 0.1140],  # RGB -> grey
    "scaling": 1.75,
}
HW_10HZ = {"policy_frequency": 10, "simulation_frequency": 10}  # one step = 0.1 s, one sub-step


def steps_per_second(env: gym.Env, steps: int, seed: int) -> float:
    """Env steps/s over ``steps`` random-action steps (resets not timed)."""
    env.reset(seed=seed)
    env.action_space.seed(seed)
    elapsed = 0.0
    for _ in range(steps):
        action = env.action_space.sample()
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        elapsed += time.perf_counter() - t0
        if terminated or truncated:
            env.reset()
    return steps / elapsed


def ours(obs: str) -> Callable[[], gym.Env]:
    def make() -> gym.Env:
        import lbw.bench.gym_env  # noqa: F401  (registers the ids and obs="bev")

        return gym.make("lbw/Town02-v0", obs=obs)

    return make


def highway(extra: dict) -> Callable[[], gym.Env]:
    def make() -> gym.Env:
        import highway_env  # noqa: F401  (registers the environments)

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return gym.make("highway-v0", config={"observation": HW_OBSERVATION, **extra})

    return make


def measure(envs: dict[str, tuple[Callable[[], gym.Env], int]], repeats: int) -> dict[str, float]:
    """Median steps/s of each env, its repeats alternating with the others'."""
    made = {name: make() for name, (make, _) in envs.items()}
    for name, env in made.items():
        steps_per_second(env, min(WARMUP, envs[name][1]), seed=10_000)
    rates: dict[str, list[float]] = {name: [] for name in envs}
    for seed in range(repeats):
        for name, env in made.items():
            rates[name].append(steps_per_second(env, envs[name][1], seed))
    for env in made.values():
        env.close()
    return {name: statistics.median(r) for name, r in rates.items()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=500, help="timed steps of ours per repeat")
    parser.add_argument("--hw-steps", type=int, default=100, help="timed steps of highway-v0 at 10 Hz")
    parser.add_argument(
        "--hw-default-steps", type=int, default=20, help="timed steps of highway-v0 at its default 1 Hz"
    )
    parser.add_argument("--repeats", type=int, default=5, help="repeats (seeds); the median is reported")
    parser.add_argument("--json", action="store_true", help="JSON results as the last stdout line")
    args = parser.parse_args()
    envs = {"ours_state": (ours("state"), args.steps), "ours_bev": (ours("bev"), args.steps)}
    has_highway = importlib.util.find_spec("highway_env") is not None
    if has_highway:
        envs["highway_10hz"] = (highway(HW_10HZ), args.hw_steps)
        envs["highway_default"] = (highway({}), args.hw_default_steps)
    else:
        print(f"highway-env is not installed, measuring ours only: {HIGHWAY_INSTALL}", file=sys.stderr)
    rates = measure(envs, args.repeats)
    result: dict = {f"{name}_steps_per_s": round(rate, 1) for name, rate in rates.items()}
    result |= {
        "highway_env": version("highway-env") if has_highway else None,
        "steps": {name: steps for name, (_, steps) in envs.items()},
        "repeats": args.repeats,
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "load_avg_1min": round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None,
    }
    labels = {
        "ours_state": 'lbw/Town02-v0 obs="state" (regular traffic)',
        "ours_bev": 'lbw/Town02-v0 obs="bev" (8 x 96 x 96 perceived BEV)',
        "highway_10hz": "highway-v0 GrayscaleObservation 4 x 128 x 64, 10 Hz",
        "highway_default": "highway-v0 GrayscaleObservation 4 x 128 x 64, default 1 Hz / 15 Hz",
    }
    for name, rate in rates.items():
        print(f"{labels[name]}: {rate:,.1f} steps/s", file=sys.stderr)
    print(
        f"(median of {args.repeats}; Python {result['python']}, {result['cpu_count']} CPUs, "
        f"load average {result['load_avg_1min']})",
        file=sys.stderr,
    )
    if args.json:
        print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
