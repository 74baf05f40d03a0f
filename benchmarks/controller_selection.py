"""Choose the waypoint controller on the oracle, on Town01's development routes only.

Every candidate drives the ``dev-nc-empty`` episodes (its lateral deviation in every left and
right turn: the largest distance from the route's centre line within the turn) and the
``dev-nc-dense`` episodes (success) with the oracle's waypoints: the true route at the expert's
planned speeds, what a perfect network would predict. The expert drives the same episodes as
the reference. No learned model and no Town02 or Town03 episode is involved (docs/protocol.md).

    python benchmarks/controller_selection.py --json            # the whole table (~25 min, 2 workers)
    python benchmarks/controller_selection.py --only pure-pursuit+plan --episodes 10

Prints a markdown table on stderr and, with ``--json``, one JSON object on the last stdout line.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

import numpy as np

from lbw.artifacts import config_dict
from lbw.bench.episode import EpisodeResult, Outcome, run_episodes
from lbw.bench.suites import get_suite, suite_episodes
from lbw.control.pid import ControllerConfig, Lateral, Longitudinal
from lbw.control.policy import ExpertPolicy, OraclePolicy

SUITES = ("dev-nc-empty", "dev-nc-dense")
OLD = ControllerConfig(lateral=Lateral.TANGENT_ARC, longitudinal=Longitudinal.LBC, aim_left=3)


def candidates() -> dict[str, ControllerConfig | None]:
    """Name -> controller (``None``: the expert itself). Lateral designs first, with LBC's
    longitudinal control, then the longitudinal designs with each of the two best lateral ones."""
    lateral = {
        "tangent-arc L3 (before)": OLD,
        "tangent-arc L2": replace(OLD, aim_left=2),
        "lbc-projection L3": replace(OLD, lateral=Lateral.LBC_PROJECTION),
        "lbc-projection L2": replace(OLD, lateral=Lateral.LBC_PROJECTION, aim_left=2),
        "direct L2": replace(OLD, lateral=Lateral.DIRECT, aim_left=2),
        "direct L3": replace(OLD, lateral=Lateral.DIRECT),
        "pure-pursuit": replace(OLD, lateral=Lateral.PURE_PURSUIT),
    }
    out: dict[str, ControllerConfig | None] = {"expert": None, "default": ControllerConfig(), **lateral}
    for lat_name, lat in (("direct L2", lateral["direct L2"]), ("pure-pursuit", lateral["pure-pursuit"])):
        for lon_name, lon in (
            ("proportional k1", {"longitudinal": Longitudinal.PROPORTIONAL, "speed_gain": 1.0}),
            ("proportional k2", {"longitudinal": Longitudinal.PROPORTIONAL, "speed_gain": 2.0}),
            ("plan k1", {"longitudinal": Longitudinal.PLAN, "speed_gain": 1.0}),
            ("plan k2", {"longitudinal": Longitudinal.PLAN, "speed_gain": 2.0}),
        ):
            out[f"{lat_name} + {lon_name}"] = replace(lat, **lon)  # type: ignore[arg-type]
    return out


def _run(name: str, controller: ControllerConfig | None, suite: str, episodes: int | None) -> tuple:
    import torch

    torch.set_num_threads(1)
    specs = suite_episodes(get_suite(suite), get_suite(suite).default_town)[:episodes]
    policy = ExpertPolicy() if controller is None else OraclePolicy(controller)
    t0 = time.perf_counter()
    results = run_episodes(specs, policy, batch=1)
    return name, suite, [r.to_json() for r in results], time.perf_counter() - t0


def _summary(empty: list[EpisodeResult], dense: list[EpisodeResult]) -> dict:
    def turns(side: str) -> list[float]:
        return [d for r in empty for d in r.turn_deviation.get(side, [])]

    out: dict = {}
    for side in ("left", "right"):
        dev = turns(side)
        out[f"{side}_turns"] = len(dev)
        out[f"{side}_mean_m"] = round(float(np.mean(dev)), 3) if dev else None
        out[f"{side}_p90_m"] = round(float(np.percentile(dev, 90)), 3) if dev else None
    for label, results in (("empty", empty), ("dense", dense)):
        n = len(results)
        ok = sum(r.outcome == Outcome.SUCCESS for r in results)
        out[f"{label}_success"] = round(100.0 * ok / n, 1) if n else None
        out[f"{label}_collisions"] = sum(r.outcome == Outcome.COLLISION for r in results)
        out[f"{label}_timeouts"] = sum(r.outcome == Outcome.TIMEOUT for r in results)
        out[f"{label}_opposite_lane_steps"] = sum(r.opposite_lane_steps for r in results)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=None, help="first N episodes of each suite")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", nargs="*", default=None, help="candidate names (default: all)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    cands = candidates()
    if args.only:
        missing = [n for n in args.only if n not in cands]
        if missing:
            sys.exit(f"unknown candidate(s) {missing}; choose from {list(cands)}")
        cands = {n: cands[n] for n in ["expert", *args.only] if n in cands}
    jobs = [(n, c, s, args.episodes) for n, c in cands.items() for s in SUITES]
    found: dict[tuple[str, str], list[EpisodeResult]] = {}
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        for name, suite, results, wall in pool.map(_run, *zip(*jobs, strict=True)):
            found[name, suite] = [_episode(r) for r in results]
            print(f"  {name:38s} {suite:13s} {wall:6.0f} s", file=sys.stderr)
    rows = {n: _summary(found[n, SUITES[0]], found[n, SUITES[1]]) for n in cands}
    print(_markdown(rows), file=sys.stderr)
    if args.json:
        configs = {n: (config_dict(c) if c is not None else None) for n, c in cands.items()}
        print(
            json.dumps(
                {
                    "suites": SUITES,
                    "episodes": args.episodes,
                    "rows": rows,
                    "configs": configs,
                    "wall_s": round(time.perf_counter() - t0, 1),
                }
            )
        )


def _episode(d: dict) -> EpisodeResult:
    d = dict(d)
    d["outcome"] = Outcome(d["outcome"])
    return EpisodeResult(**d)


def _markdown(rows: dict[str, dict]) -> str:
    head = (
        "| candidate | left turns: mean / p90 of max deviation [m] | right turns [m] | "
        "dev-nc-empty success | dev-nc-dense success | dense collisions / time-outs |"
    )
    lines = [head, "|---|---|---|---|---|---|"]
    for name, r in rows.items():
        lines.append(
            f"| {name} | {r['left_mean_m']} / {r['left_p90_m']} ({r['left_turns']}) | "
            f"{r['right_mean_m']} / {r['right_p90_m']} ({r['right_turns']}) | {r['empty_success']} | "
            f"{r['dense_success']} | {r['dense_collisions']} / {r['dense_timeouts']} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    main()
