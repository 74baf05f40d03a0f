"""Where a learned agent's closed-loop step spends its time (docs/results.md, the paper preset).

Runs ``--episodes`` nc-dense episodes of ``--seconds`` simulated seconds, stepped together as the
benchmark runner does (one torch thread), under cProfile, and prints the share of the wall time
spent in the LiDAR scan, the BEV rendering, the network, the world step and the rest:

    python benchmarks/closed_loop_profile.py --model runs/models/<hash> --json
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import time

import torch

from lbw.bench.episode import run_episodes
from lbw.bench.suites import EpisodeSpec
from lbw.control.agent import LearnedAgent

PARTS = {  # (file suffix, function) -> part; cumulative times, so the parts must not nest
    ("lbw/perception/lidar.py", "scan"): "lidar scan",
    ("lbw/perception/detection.py", "detect"): "detections",
    ("lbw/bev/render.py", "render"): "BEV rendering",
    ("lbw/control/agent.py", "predict"): "network",
    ("lbw/sim/world.py", "step"): "world step",
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", required=True)
    ap.add_argument("--suite", default="nc-dense")
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument(
        "--seconds", type=float, default=20.0, help="simulated seconds per episode; 0: the suite's time-outs"
    )
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    agent = LearnedAgent(args.model)
    specs = [EpisodeSpec(args.suite, "Town02", r, 0) for r in range(args.episodes)]
    profile = cProfile.Profile()
    t0 = time.perf_counter()
    profile.enable()
    results = run_episodes(specs, agent, batch=8, max_seconds=args.seconds or None)
    profile.disable()
    wall = time.perf_counter() - t0
    steps = sum(r.steps for r in results)
    stats = pstats.Stats(profile).stats  # type: ignore[attr-defined]
    total = sum(v[3] for (f, _, name), v in stats.items() if name == "run_episodes")
    shares: dict[str, float] = {}
    for (file, _, name), (_, _, _, cumulative, _) in stats.items():
        for (suffix, func), part in PARTS.items():
            if file.endswith(suffix) and name == func:
                shares[part] = shares.get(part, 0.0) + cumulative
    out = {
        "episode_steps": steps,
        "wall_s": round(wall, 2),
        "ms_per_episode_step": round(1000 * wall / steps, 2),
        "share": {k: round(v / total, 3) for k, v in sorted(shares.items(), key=lambda kv: -kv[1])},
    }
    out["share"]["other"] = round(1.0 - sum(out["share"].values()), 3)
    print(json.dumps(out) if args.json else json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
