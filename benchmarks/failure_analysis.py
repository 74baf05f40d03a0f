"""Why the episodes of an ablation failed, per variant and suite, from the stored episode records.

For every bench step of a preset (default ``quick``) it reads the stored episodes and counts, per
row (variant, or Table 3 row, or reference) and suite: successes, time-outs (and how far they got),
and collisions by what was hit and where it was in the ego's frame:

- ``oncoming``: a vehicle facing the ego (heading more than 115 degrees off): one in the opposite
  lane, met by drifting or by cutting a turn across its queue;
- ``rear-end``: a vehicle ahead (x > 0, |y| < 1.5 m) and the ego faster than it;
- ``hit from behind``: a vehicle behind (x < 0);
- ``side``: a vehicle beside (|y| >= 1.5 m), with the ego's lateral deviation from its route;
- ``pedestrian`` / ``static``.

It also gives the ego's mean speed at its collisions, the share of collisions with the ego more
than 1 m off its route (cutting a turn, drifting), and the largest lateral deviation from the
route in each left / right turn driven through (median and p90 over turns, the measure the
controller was chosen by on Town01; docs/policy.md). Nothing is rerun.

    python benchmarks/failure_analysis.py [--preset quick] --json
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter, defaultdict

import numpy as np

from lbw.bench.runner import is_done, stored_episodes
from lbw.pipeline import StepKind, expand, preset
from lbw.tables import table3_row


def collision_kind(c: dict) -> str:
    if c["other_kind"] != "vehicle":
        return c["other_kind"]
    x, y, dyaw = c["other_pose"]
    if abs(dyaw) > 2.0:
        return "oncoming"  # a car facing the ego: in the opposite lane (or a turn cut across it)
    if abs(y) >= 1.5:
        return "side"
    if x < 0:
        return "hit from behind"
    return "rear-end" if c["ego_speed"] > (c["other_speed"] or 0.0) else "front, ego slower"


def turn_summary(dev: list[float]) -> dict | None:
    """Median and p90 [m] of the largest deviation per turn (a wrong turn leaves the route by tens
    of metres, so not the mean), and how many turns."""
    if not dev:
        return None
    return {
        "median": round(float(np.median(dev)), 3),
        "p90": round(float(np.percentile(dev, 90)), 3),
        "turns": len(dev),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    cells: dict[tuple[str, str], dict] = defaultdict(
        lambda: {
            "episodes": 0,
            "outcomes": Counter(),
            "collisions": Counter(),
            "ego_speed": [],
            "off_route": 0,
            "timeout_completion": [],
            "turns": {"left": [], "right": []},
        }
    )
    for step in expand(preset(args.preset)):
        if step.kind != StepKind.BENCH:
            continue
        cfg = step.config.bench_config()
        if not is_done(cfg):
            print(f"  not finished: {step.label}", file=sys.stderr)
            continue
        t = step.tags
        if t["table"] in ("expert", "oracle"):
            row = t["table"]
        elif t["table"] == "table3":
            row = table3_row(t)
        else:
            row = t["variant"]
        cell = cells[row, t["suite"]]
        for r in stored_episodes(cfg):
            assert r is not None
            cell["episodes"] += 1
            cell["outcomes"][str(r.outcome)] += 1
            for side in ("left", "right"):
                cell["turns"][side] += r.turn_deviation.get(side, [])
            if str(r.outcome) == "timeout":
                cell["timeout_completion"].append(r.route_completion)
            for c in r.collision_events[:1]:  # what ended (NoCrash) or first marred (OB) the episode
                cell["collisions"][collision_kind(c)] += 1
                cell["ego_speed"].append(c["ego_speed"])
                cell["off_route"] += abs(c["ego_lateral_deviation"]) > 1.0
    out = {}
    for (row, suite), c in sorted(cells.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        hits = sum(c["collisions"].values())
        out.setdefault(suite, {})[row] = {
            "episodes": c["episodes"],
            "outcomes": dict(c["outcomes"]),
            "first_collisions": dict(c["collisions"]),
            "ego_speed_at_collision": round(float(np.mean(c["ego_speed"])), 2) if hits else None,
            "collisions_off_route": c["off_route"],
            "timeout_route_completion": round(float(np.mean(c["timeout_completion"])), 3)
            if c["timeout_completion"]
            else None,
            **{f"{side}_turn_deviation_m": turn_summary(dev) for side, dev in c["turns"].items()},
        }
    for suite, rows in out.items():
        print(f"\n{suite}", file=sys.stderr)
        for row, r in rows.items():
            print(f"  {row:40s} {r}", file=sys.stderr)
    if args.json:
        print(json.dumps({"preset": args.preset, "suites": out}))


if __name__ == "__main__":
    main()
