"""How each model of an ablation predicts the watched cars whose braking has a hidden cause.

For every trained model of a preset (default: ``quick``) and every subset of the held-out Town01
validation drive (lbw.train.bc.VALIDATION), the L1 [m] of the commanded head against the labels
and the share of predictions that stand (the controller would hold the brake: target speed under
its ``brake_speed``):

- ``ego``: the validation's ego samples (what ``val_l1`` measures);
- ``lbw hidden``: watched cars whose label brakes with no cause the ego perceived
  (lbw.data.hidden: typically a lead car hidden behind the watched car);
- ``lbw seen``: watched cars whose label brakes for a cause the ego perceived;
- ``lbw moving``: watched cars whose label does not brake.

A model that learnt "brake when the region ahead is unseen" (what visibility fusion makes
possible) stands more often on hidden-cause samples than on moving ones while its BEV shows no
obstacle. Mean over training seeds, with each seed's value.

    python benchmarks/hidden_cause_eval.py [--preset quick] --json

Needs the preset's models (``lbw ablate --preset quick``) under the same ``LBW_RUNS_DIR``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict

import numpy as np
import torch

from lbw.control.pid import ControllerConfig, target_speed
from lbw.data.cause_metrics import hidden_cause_rows
from lbw.data.collect import collect
from lbw.data.store import read_dataset
from lbw.data.torch_dataset import BevDataset, Source
from lbw.model.checkpoint import load_checkpoint
from lbw.pipeline import StepKind, expand, preset
from lbw.tables import table3_row
from lbw.train.bc import VALIDATION, model_dir, predict


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(2)
    val = read_dataset(collect(VALIDATION).path)
    s = val.samples
    lbw = hidden_cause_rows(val)
    subsets = {
        "ego": s.source == 0,
        "lbw hidden": lbw.hidden_cause,
        "lbw seen": lbw.perceived_cause,
        "lbw moving": lbw.rows & ~lbw.braking,
    }
    cfg = ControllerConfig()
    rows: dict[str, list[dict]] = defaultdict(list)
    for step in expand(preset(args.preset)):
        if step.kind != StepKind.TRAIN or step.config.init is not None:
            continue
        path = model_dir(step.key) / "model.pt"
        if not path.is_file():
            print(f"  missing {step.label} ({path}): run the preset first", file=sys.stderr)
            continue
        ckpt = load_checkpoint(path)
        view = BevDataset(val, Source.BOTH, augment=None, bev=ckpt.bev)
        pred = predict(ckpt.model, view, torch.device("cpu"))
        target = view.waypoints[view.rows]
        err = np.abs(pred - target).mean((1, 2))
        stands = np.array([target_speed(w, cfg) < cfg.brake_speed for w in pred])
        out = {}
        for name, mask in subsets.items():
            m = mask[view.rows]
            out[name] = {"n": int(m.sum()), "l1": float(err[m].mean()), "stands": float(stands[m].mean())}
        t = step.config
        tags = {
            "variant": str(t.variant),
            "budget": t.data.minutes,
            "refurbish": t.refurbish,
            "wp_noise": t.wp_noise,
        }
        row = table3_row(tags) if t.refurbish is not None or t.wp_noise else str(t.variant)
        rows[row].append({"seed": t.seed, **out})
        print(f"  {step.label}: {json.dumps(out)}", file=sys.stderr)
    summary = {
        row: {
            name: {
                "n": runs[0][name]["n"],
                "l1": round(float(np.mean([r[name]["l1"] for r in runs])), 3),
                "stands": round(float(np.mean([r[name]["stands"] for r in runs])), 3),
                "l1_per_seed": [round(r[name]["l1"], 3) for r in runs],
            }
            for name in subsets
        }
        for row, runs in rows.items()
    }
    print(_markdown(summary, list(subsets)), file=sys.stderr)
    if args.json:
        print(json.dumps({"preset": args.preset, "validation": val.meta["key"], "rows": summary}))


def _markdown(summary: dict, subsets: list[str]) -> str:
    n = next(iter(summary.values())) if summary else {}
    head = "| model | " + " | ".join(f"{k} (n={n[k]['n']}): L1 / stands" for k in subsets) + " |"
    lines = [head, "|---|" + "---|" * len(subsets)]
    for row, cells in summary.items():
        lines.append(
            f"| {row} | "
            + " | ".join(f"{cells[k]['l1']:.3f} m / {100 * cells[k]['stands']:.0f} %" for k in subsets)
            + " |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    main()
