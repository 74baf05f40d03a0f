"""Does the policy get the paper's speed input back? The inertia question, measured on Town01 only.

Trains ego models on the quick preset's data (10 minutes of Town01, dense traffic, data seed 0,
100,000 samples each) with and without the speed input, and with the two cures for its inertia
problem (a CILRS speed-prediction head, speed dropout), then measures on held-out Town01 data and
the Town01 development routes:

- ``val_l1`` [m] on the held-out Town01 validation drive (lbw.train.bc.VALIDATION);
- **drive-off rate**: of the validation ego samples at rest (< 0.3 m/s) from which the expert
  drove off (its position 2.5 s later is more than 2 m ahead), the share whose predicted
  waypoints make the controller release the brake (target speed >= its ``brake_speed``);
- **false starts**: of the samples at rest where the expert stayed (< 0.5 m in 2.5 s), the share
  predicted to go;
- closed-loop success on ``dev-nc-regular`` and ``dev-nc-dense`` (Town01 development routes,
  50 episodes each), with the time-outs (a car that does not drive off times out).

    python benchmarks/speed_input.py --json [--workers 2] [--samples 100000] [--seed 0]
    python benchmarks/speed_input.py --variant lbw --only "no speed input (before)" "speed input (LBC)" --json

Every step is cached (datasets, models, bench episodes), so a rerun only fills what is missing.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

import numpy as np
import torch

from lbw.bench.runner import BenchConfig, bench, stored_episodes
from lbw.control.pid import ControllerConfig, target_speed
from lbw.data.collect import CollectConfig, collect
from lbw.data.drive import DriveConfig
from lbw.data.samples import EGO
from lbw.data.store import read_dataset
from lbw.data.torch_dataset import BevDataset, Source
from lbw.model.checkpoint import load_checkpoint
from lbw.stats import Outcomes, paired_difference
from lbw.train.bc import VALIDATION, TrainConfig, Variant, predict, train

DATA = CollectConfig(drive=DriveConfig(town="Town01", minutes=10.0, seed=0))
SUITES = ("dev-nc-regular", "dev-nc-dense")
AT_REST = 0.3  # [m/s]
DROVE_OFF = 2.0  # [m] the expert's position 2.5 s later, ahead of where it stood
STAYED = 0.5  # [m]


def candidates(samples: int, seed: int, variant: Variant = Variant.EGO) -> dict[str, TrainConfig]:
    base = TrainConfig(variant=variant, seed=seed, sample_budget=samples, speed_input=False)
    return {
        "no speed input (before)": base,
        "speed input (LBC)": replace(base, speed_input=True),
        "speed input + speed head (CILRS)": replace(base, speed_input=True, speed_loss=0.1),
        "speed input + speed dropout 0.5": replace(base, speed_input=True, speed_dropout=0.5),
    }


def _train(cfg: TrainConfig) -> str:
    torch.set_num_threads(1)
    data = read_dataset(collect(DATA).path)
    val = read_dataset(collect(VALIDATION).path)
    return str(train(cfg, data, val=val).path)


def drive_off(model_path: str) -> dict[str, float | int]:
    """The drive-off and false-start rates on the validation drive's samples at rest."""
    ckpt = load_checkpoint(f"{model_path}/model.pt")
    val = read_dataset(collect(VALIDATION).path)
    view = BevDataset(val, Source.EGO, augment=None, bev=ckpt.bev)
    s = val.samples
    rows = view.rows
    rest = s.speed[rows] < AT_REST
    travel = np.linalg.norm(s.waypoints[rows, -1], axis=-1)
    drove, stayed = rest & (travel > DROVE_OFF), rest & (travel < STAYED)
    pred = predict(ckpt.model, view, torch.device("cpu"))
    cfg = ControllerConfig()
    goes = np.array([target_speed(w, cfg) >= cfg.brake_speed for w in pred])
    assert (s.source[rows] == EGO).all()
    return {
        "at_rest_drove_off": int(drove.sum()),
        "drive_off_rate": round(float(goes[drove].mean()), 3) if drove.any() else float("nan"),
        "at_rest_stayed": int(stayed.sum()),
        "false_start_rate": round(float(goes[stayed].mean()), 3) if stayed.any() else float("nan"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--variant", default="ego", choices=[v.value for v in Variant])
    ap.add_argument("--only", nargs="*", default=None, help="candidate names (default: all)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    collect(DATA)
    collect(VALIDATION)
    cands = candidates(args.samples, args.seed, Variant(args.variant))
    if args.only:
        unknown = [n for n in args.only if n not in cands]
        if unknown:
            sys.exit(f"unknown candidate(s) {unknown}; choose from {list(cands)}")
        cands = {n: c for n, c in cands.items() if n in args.only}
    with ProcessPoolExecutor(args.workers) as pool:
        paths = dict(zip(cands, pool.map(_train, cands.values()), strict=True))
    rows = {}
    for name, path in paths.items():
        meta = json.loads(open(f"{path}/meta.json").read())
        row = {"model": path, "val_l1": meta["val"]["l1"], **drive_off(path)}
        for suite in SUITES:
            result = bench(BenchConfig(model=path, suite=suite), workers=args.workers)
            summary = result.meta["summary"]
            row[suite] = {
                "success": round(100 * summary["success_rate"], 1),
                "collision": round(100 * summary["collision_rate"], 1),
                "timeout": round(100 * summary["timeout_rate"], 1),
            }
        rows[name] = row
        print(f"  {name}: {row}", file=sys.stderr)
    base = next(iter(paths))
    for name, path in paths.items():  # each candidate - the first (no speed input), paired by episode
        for suite in SUITES if name != base else ():
            a, b = (_outcomes(p, suite) for p in (path, paths[base]))
            rows[name][suite]["vs_no_speed"] = paired_difference(a, b)
    print(_markdown(rows), file=sys.stderr)
    if args.json:
        print(
            json.dumps(
                {"variant": args.variant, "data": DATA.key(), "validation": VALIDATION.key(), "rows": rows}
            )
        )


def _outcomes(model: str, suite: str) -> Outcomes:
    episodes = stored_episodes(BenchConfig(model=model, suite=suite))
    return Outcomes.from_seeds([{r.episode: str(r.outcome) == "success" for r in episodes if r is not None}])


def _markdown(rows: dict[str, dict]) -> str:
    lines = [
        "| model (10 min) | val L1 [m] | drive-off rate | false starts | "
        "dev-nc-regular success / time-outs | dev-nc-dense success / time-outs |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in rows.items():
        reg, dense = r[SUITES[0]], r[SUITES[1]]

        def vs(cell: dict) -> str:
            d = cell.get("vs_no_speed")
            return f" ({d['diff']:+.0f} [{d['ci95'][0]:+.0f}, {d['ci95'][1]:+.0f}])" if d else ""

        lines.append(
            f"| {name} | {r['val_l1']:.3f} | {r['drive_off_rate']:.2f} ({r['at_rest_drove_off']}) | "
            f"{r['false_start_rate']:.2f} ({r['at_rest_stayed']}) | "
            f"{reg['success']:.0f} % / {reg['timeout']:.0f} %{vs(reg)} | "
            f"{dense['success']:.0f} % / {dense['timeout']:.0f} %{vs(dense)} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    main()
