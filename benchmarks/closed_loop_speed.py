"""Milliseconds per closed-loop episode-step of this checkout and of a git ref, in one run
(docs/benchmarks.md).

Both trees drive the same learned agent through the same nc-dense episodes (``--episodes`` of
``--seconds`` simulated seconds, or of the suite's own length with ``--seconds 0``, stepped
together as the benchmark runner does, one torch thread), alternately, ``--repeats`` times
each; the figure is the ratio of their medians. The ref is checked out in a temporary git
worktree and run with its own code; the measuring code below uses only what both trees have
(``LearnedAgent``, ``run_episodes``). The episodes' results of the two trees are compared too:
they are the same unless the change alters what the agent perceives or does (say so next to the figure):

    python benchmarks/closed_loop_speed.py --baseline <ref> [--model runs/models/<hash>] --json

Without ``--model`` the agent is an untrained network (seeded): the cost per step is the same as
a trained one's, the driving is not.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MEASURE = """
import json, sys, time, torch
from lbw.bench.episode import run_episodes
from lbw.bench.suites import EpisodeSpec
from lbw.control.agent import LearnedAgent
model, suite, episodes, seconds = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4]) or None
torch.set_num_threads(1)
agent = LearnedAgent(model)
specs = [EpisodeSpec(suite, "Town02", r, 0) for r in range(episodes)]
run_episodes(specs[:1], agent, batch=8, max_seconds=1.0)  # warm: kernels, caches
t0 = time.perf_counter()
results = run_episodes(specs, agent, batch=8, max_seconds=seconds)
wall = time.perf_counter() - t0
steps = sum(r.steps for r in results)
out = {"steps": steps, "ms_per_step": 1e3 * wall / steps, "results": [r.to_json() for r in results]}
print(json.dumps(out))
"""


def _untrained_model(folder: Path) -> Path:
    import torch

    from lbw.bev.render import BevConfig
    from lbw.model.checkpoint import save_checkpoint
    from lbw.model.waypoint_net import ModelConfig, WaypointNet

    torch.manual_seed(0)
    bev = BevConfig()
    return save_checkpoint(folder, WaypointNet(ModelConfig.for_bev(bev)).eval(), bev, {"variant": "ego"})


def _measure(tree: Path, model: Path, args: argparse.Namespace) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-c", MEASURE, str(model), args.suite, str(args.episodes), str(args.seconds)]
    out = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise SystemExit(f"measuring {tree} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _commit(tree: Path, ref: str = "HEAD") -> str:
    return subprocess.run(
        ["git", "rev-parse", "--short", ref], cwd=tree, capture_output=True, text=True, check=True
    ).stdout.strip()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", required=True, help="a git ref (commit, tag, branch) to compare with")
    ap.add_argument("--model", type=Path, help="a model folder or model.pt (default: an untrained network)")
    ap.add_argument("--suite", default="nc-dense")
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument(
        "--seconds", type=float, default=20.0, help="simulated seconds per episode; 0: the suite's time-outs"
    )
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "baseline"
        subprocess.run(
            ["git", "worktree", "add", "--detach", "-q", str(base), args.baseline], cwd=ROOT, check=True
        )
        try:
            model = args.model.resolve() if args.model else _untrained_model(Path(tmp) / "model")
            runs: dict[str, list[dict]] = {"current": [], "baseline": []}
            for _ in range(args.repeats):  # alternately, so both see the same load
                runs["current"].append(_measure(ROOT, model, args))
                runs["baseline"].append(_measure(base, model, args))
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(base)], cwd=ROOT, check=False)
    median = {k: statistics.median(r["ms_per_step"] for r in v) for k, v in runs.items()}
    out = {
        "current": _commit(ROOT) + (" (dirty)" if _dirty() else ""),
        "baseline": _commit(ROOT, args.baseline),
        "episodes": args.episodes,
        "episode_steps": runs["current"][0]["steps"],
        "ms_per_step": {k: round(v, 3) for k, v in median.items()},
        "ms_per_step_runs": {k: [round(r["ms_per_step"], 3) for r in v] for k, v in runs.items()},
        "ratio": round(median["baseline"] / median["current"], 2),
        "same_results": runs["current"][0]["results"] == runs["baseline"][0]["results"],
        "other_outcome": sum(
            a["outcome"] != b["outcome"]
            for a, b in zip(runs["current"][0]["results"], runs["baseline"][0]["results"], strict=True)
        ),
    }
    print(json.dumps(out) if args.json else json.dumps(out, indent=1))


def _dirty() -> bool:
    status = subprocess.run(["git", "status", "--porcelain"], cwd=ROOT, capture_output=True, text=True)
    return bool(status.stdout.strip())


if __name__ == "__main__":
    main()
