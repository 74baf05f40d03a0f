"""Offline results of the four variants (docs/policy.md): val_l1, wall time and samples/s.

    python benchmarks/train_variants.py [--minutes 10 60] [--variants ego lbw lbw-early lbw-late]
                                        [--seed 0] [--out FILE.json]

For every budget it collects (or reuses) Town01, seed 0, dense traffic, and trains (or reuses)
each variant with the default TrainConfig on it, validating on the held-out Town01 collection
(lbw.train.bc.VALIDATION). Equivalent to ``lbw collect`` + ``lbw train --json`` per row. Wall
times of reused models are their original ones; clear runs/models to measure afresh.
"""

from __future__ import annotations

# ruff: noqa: E501
import argparse
import json
import sys

from lbw.data.collect import CollectConfig, collect
from lbw.data.drive import DriveConfig
from lbw.data.store import read_dataset
from lbw.train.bc import VALIDATION, TrainConfig, Variant, train


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, nargs="+", default=[10.0, 60.0])
    ap.add_argument("--variants", nargs="+", default=[v.value for v in Variant])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    val = read_dataset(collect(VALIDATION).path)
    rows = []
    for minutes in args.minutes:
        data = read_dataset(collect(CollectConfig(drive=DriveConfig(minutes=minutes))).path)
        for variant in args.variants:
            result = train(TrainConfig(variant=Variant(variant), seed=args.seed), data, val=val)
            m = result.meta
            row = {
                "minutes": minutes,
                **result.summary(),
                "train_samples_by_source": m["train_samples_by_source"],
                "val": m["val"],
                "parameters": m["parameters"],
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rows, f, indent=2)
            f.write("\n")
    print(
        "| budget | variant | train samples (ego + LbW) | epochs | samples/s | wall [s] | val L1 [m] | ADE / FDE [m] |",
        file=sys.stderr,
    )
    print("|---|---|---|---|---|---|---|---|", file=sys.stderr)
    for r in rows:
        src = r["train_samples_by_source"]
        print(
            f"| {r['minutes']:g} min | {r['variant']} | {src['ego']:,} + {src['lbw']:,} | {r['epochs']} "
            f"| {r['samples_per_s']:.0f} | {r['wall_s']:.0f} | {r['val_l1']:.3f} "
            f"| {r['val']['ade']:.3f} / {r['val']['fde']:.3f} |",
            file=sys.stderr,
        )


if __name__ == "__main__":
    main()
