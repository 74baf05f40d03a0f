"""How fast the torch Dataset feeds training, and what storing rendered tensors would cost instead.

    python benchmarks/dataset_speed.py [--minutes 2] [--repeats 3]

Collects (or reuses) a Town01 dense dataset, then on one thread (torch and OpenCV) measures
samples/s through a DataLoader (batch 64, no workers, batched fetch) with augmentation, over
ego + LbW samples, as the median of several passes. For the alternative design it gives the bytes
per sample of bit-packed rendered planes (8 planes = 1 byte per cell) next to the stored records.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import cv2
import torch
from torch.utils.data import DataLoader

from lbw.data.collect import CollectConfig, collect
from lbw.data.drive import DriveConfig
from lbw.data.store import read_dataset
from lbw.data.torch_dataset import AugmentConfig, BevDataset, keep_batch


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--samples", type=int, default=4096)
    args = ap.parse_args()
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    result = collect(CollectConfig(drive=DriveConfig(minutes=args.minutes)))
    data = read_dataset(result.path)
    ds = BevDataset(data, "both", augment=AugmentConfig(), seed=0)
    n = min(args.samples, len(ds))
    sub = torch.utils.data.Subset(ds, range(n))
    rates = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        loader = DataLoader(
            sub,
            batch_size=64,
            shuffle=True,
            generator=torch.Generator().manual_seed(0),
            collate_fn=keep_batch,
        )
        for batch in loader:
            assert batch["bev"].shape[1] == 7
        rates.append(n / (time.perf_counter() - start))
    size = ds.renderer.config.size
    record_bytes = result.meta["data_bytes"] / len(data.samples)
    print(
        json.dumps(
            {
                "samples": n,
                "samples_per_s_median": round(statistics.median(rates)),
                "samples_per_s": [round(r) for r in rates],
                "stored_bytes_per_sample": round(record_bytes),
                "packed_tensor_bytes_per_sample": size * size,
                "ratio_packed_over_records": round(size * size / record_bytes, 1),
            }
        )
    )


if __name__ == "__main__":
    main()
