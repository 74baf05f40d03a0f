"""Training's own speed against the network's: samples/s of the real training loop (rendering,
augmentation, forward, backward, step) and of the network alone on the same batch size and threads.

    python benchmarks/train_speed.py --data runs/datasets/<key> [--threads 1] [--repeats 3] [--json]

Each repeat times, one after the other, (a) the network alone (``benchmarks/model_speed.py``'s
measure: synthetic BEVs, Adam, channels-last) and (b) ``lbw.train.bc._fit`` for one epoch over
the first ``--samples`` samples of the variant (BEVs rendered and augmented on the fly, as
training does). The figures are medians over the repeats; ``ratio`` is (b) over (a): 1.0 means
training runs at the network's own speed.
"""

from __future__ import annotations

import argparse
import json
import statistics
from dataclasses import replace
from pathlib import Path

import cv2
import torch

from lbw.data.store import StoredDataset, read_dataset
from lbw.data.torch_dataset import BevDataset
from lbw.model.waypoint_net import ModelConfig, WaypointNet
from lbw.train import bc
from lbw.train.bc import TrainConfig, Variant, dataset_bev

MODEL_SPEED = Path(__file__).with_name("model_speed.py")


def network_alone(model_config: ModelConfig, batch: int) -> float:
    """The network's training samples/s (model_speed.py's measure: 3 passes of 8 steps)."""
    namespace: dict = {"__name__": "model_speed"}
    exec(compile(MODEL_SPEED.read_text(), str(MODEL_SPEED), "exec"), namespace)
    fusion, widths = str(model_config.fusion), tuple(model_config.widths)
    return float(namespace["measure"](fusion, widths, batch, 3)["train_samples_per_s"])


def training_loop(data: StoredDataset, cfg: TrainConfig, samples: int) -> float:
    """samples/s of ``_fit`` over one epoch of the first ``samples`` samples."""
    bev = dataset_bev(data)
    dataset = BevDataset(data, cfg.variant.source, cfg.augment, 0.0, cfg.seed, bev, keep_stopped=1.0)
    dataset.all_rows = dataset.rows = dataset.all_rows[:samples]
    torch.manual_seed(0)
    model = WaypointNet(cfg.model_config(bev)).to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    one_epoch = replace(cfg, epochs=1)
    fit = bc._fit(model, dataset, one_epoch, torch.device("cpu"), None, lambda f, m: None)
    return float(fit["samples_per_s"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="a stored dataset folder")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--samples", type=int, default=2048)
    ap.add_argument("--variant", default="lbw-late", choices=[str(v) for v in Variant])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cv2.setNumThreads(1)
    data = read_dataset(args.data)
    cfg = TrainConfig(variant=Variant(args.variant))
    model_config = cfg.model_config(dataset_bev(data))
    rows: dict[str, list[float]] = {"network": [], "training": []}
    for _ in range(args.repeats):
        rows["network"].append(network_alone(model_config, cfg.batch_size))
        rows["training"].append(training_loop(data, cfg, args.samples))
    med = {k: round(statistics.median(v), 1) for k, v in rows.items()}
    out = {
        "threads": args.threads,
        "variant": args.variant,
        "batch": cfg.batch_size,
        "samples_per_s": med,
        "runs": rows,
        "ratio": round(med["training"] / med["network"], 3),
    }
    print(json.dumps(out) if args.json else json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
