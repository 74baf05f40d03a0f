"""How fast the waypoint network trains and infers on this machine, per fusion and width.

    python benchmarks/model_speed.py [--repeats 5] [--batch 64]

Synthetic binary BEVs (96 x 96, the default grid), Adam, channels-last, torch's default threads.
Training: samples/s of forward + backward + step at ``--batch``, the median of ``--repeats``
timed passes of 8 steps each (after 2 warm-up steps). Inference: milliseconds per call at batch 1
and per sample at batch 8 (the agent's fixed chunk), medians of 30 calls. Rendering and data
loading are not included (benchmarks/dataset_speed.py measures those).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import torch

from lbw.model.waypoint_net import Fusion, ModelConfig, WaypointNet, parameter_count, select_command

CANDIDATES = [
    ("none", (16, 24, 48, 96)),  # the default
    ("early", (16, 24, 48, 96)),
    ("late", (16, 24, 48, 96)),
    ("none", (16, 32, 64, 128)),
    ("none", (24, 48, 96, 192)),
]


def inputs(b: int, size: int = 96) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(0)
    cl = torch.channels_last
    bev = (torch.rand(b, 7, size, size, generator=g) < 0.2).float().contiguous(memory_format=cl)
    vis = (torch.rand(b, 1, size, size, generator=g) < 0.5).float().contiguous(memory_format=cl)
    speed = torch.rand(b, generator=g) * 8
    command = torch.randint(0, 4, (b,), generator=g)
    target = torch.randn(b, 5, 2, generator=g)
    return bev, vis, speed, command, target


def measure(fusion: str, widths: tuple[int, int, int, int], batch: int, repeats: int) -> dict:
    torch.manual_seed(0)
    model = WaypointNet(ModelConfig(fusion=Fusion(fusion), widths=widths))
    model = model.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    opt = torch.optim.Adam(model.parameters(), 1e-3)
    bev, vis, speed, command, target = inputs(batch)

    def step() -> None:
        loss = (select_command(model(bev, vis, speed), command) - target).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()

    for _ in range(2):
        step()
    rates = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(8):
            step()
        rates.append(8 * batch / (time.perf_counter() - t))
    model.eval()
    one, eight = inputs(1), inputs(8)
    with torch.no_grad():
        t1, t8 = [], []
        for _ in range(30):
            t = time.perf_counter()
            model(*one[:3])
            t1.append(time.perf_counter() - t)
            t = time.perf_counter()
            model(*eight[:3])
            t8.append(time.perf_counter() - t)
    return {
        "fusion": fusion,
        "widths": list(widths),
        "parameters": parameter_count(model),
        "train_samples_per_s": round(statistics.median(rates)),
        "infer_ms_batch1": round(1000 * statistics.median(t1), 2),
        "infer_ms_per_sample_batch8": round(1000 * statistics.median(t8) / 8, 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--batch", type=int, default=64)
    args = ap.parse_args()
    for fusion, widths in CANDIDATES:
        print(json.dumps(measure(fusion, widths, args.batch, args.repeats)), flush=True)


if __name__ == "__main__":
    main()
