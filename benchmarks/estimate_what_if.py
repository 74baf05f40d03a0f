"""What the paper preset would cost if a part of it were cheaper: the measured estimate
(``lbw ablate --estimate``) with one rate replaced at a time, to see which target is reachable.

    python benchmarks/estimate_what_if.py --runs <a runs folder holding the preset's artifacts> [--json]

Every row prices the whole preset from nothing on ``--workers`` workers (default 2) with the
rates measured in ``--runs`` (lbw/estimate.py), except the one the row names:

- ``measured``: as measured.
- ``network and BEV free in episodes``: a learned agent's episode-step costs what the oracle's
  does (the same world, traffic and controller, driven by true waypoints: no BEV, no network).
- ``closed loop 3x vs ade01fd``: issue 18's closed-loop target, 3x the speed of commit ade01fd;
  today's tree is 1.57x (docs/benchmarks.md), so a learned agent's episode-step at 1.57 / 3 of
  the measured one.
- ``closed loop at 2 ms``: the floor issue 18 names for this machine (2 ms per episode-step).
- ``training free``: trainings cost nothing.
- the same with training free, which is the least any faster training could give.

Nothing here is measured anew: it is arithmetic over measured rates, to show what a change
would be worth before making it (docs/results.md).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

from lbw.estimate import Rates, RatesError, estimate, measured_rates
from lbw.pipeline import PRESETS, expand

TODAY_VS_ADE01FD = 1.57  # closed-loop speed of today's tree over ade01fd's (docs/benchmarks.md)


def what_if(rates: Rates) -> dict[str, Rates]:
    bench = dict(rates.bench_s_per_step)
    missing = [kind for kind in ("model", "oracle") if kind not in bench]
    if missing:
        raise RatesError(f"no stored bench of the {' or the '.join(missing)} to measure a step's cost from")
    model, oracle = bench["model"], bench["oracle"]
    target = model * TODAY_VS_ADE01FD / 3

    def episodes_at(s_per_step: float, training: bool = True) -> Rates:
        r = replace(rates, bench_s_per_step={**bench, "model": s_per_step})
        return r if training else replace(r, train_s_per_sample=0.0)

    return {
        "measured": rates,
        "network and BEV free in episodes": episodes_at(oracle),
        "closed loop 3x vs ade01fd": episodes_at(target),
        "closed loop at 2 ms": episodes_at(0.002),
        "training free": episodes_at(model, training=False),
        "training free, network and BEV free in episodes": episodes_at(oracle, training=False),
        "training free, closed loop 3x vs ade01fd": episodes_at(target, training=False),
        "training free, closed loop at 2 ms": episodes_at(0.002, training=False),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=Path, required=True, help="runs folder to measure the rates in")
    ap.add_argument("--preset", default="paper", choices=sorted(PRESETS))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    plan = expand(PRESETS[args.preset])
    if not args.runs.is_dir():
        sys.exit(f"error: no runs folder at {args.runs}")
    try:  # RatesError: a rate the plan needs and the folder lacks
        estimates = {
            name: estimate(plan, r, args.workers) for name, r in what_if(measured_rates(args.runs)).items()
        }
    except RatesError as exc:
        sys.exit(f"error: {exc} in {args.runs}: run a smaller plan there first (e.g. --preset small)")
    rows = {
        name: {
            "hours": e["hours"],
            "cpu_hours": e["cpu_hours"],
            **{p: v["cpu_hours"] for p, v in e["parts"].items()},
        }
        for name, e in estimates.items()
    }
    if args.json:
        print(json.dumps({"preset": args.preset, "workers": args.workers, "rows": rows}, indent=1))
        return
    print(f"{'what if':55s} {'hours':>6s} {'CPU h':>6s} {'train':>6s} {'bench':>6s}")
    for name, r in rows.items():
        print(f"{name:55s} {r['hours']:6.2f} {r['cpu_hours']:6.2f} {r['train']:6.2f} {r['bench']:6.2f}")


if __name__ == "__main__":
    main()
