"""How fast the waypoint network trains and infers on this machine, per fusion and width.

    python benchmarks/model_speed.py [--repeats 5] [--batch 64] [--candidate late:8,12,24,48:4,6,12,24 ...]

Synthetic binary BEVs (96 x 96, the default grid), Adam, channels-last, torch's default threads.
Training: samples/s of forward + backward + step at ``--batch``, the median of ``--repeats``
timed passes of 8 steps each (after 2 warm-up steps). Inference: milliseconds per call at batch 1
and per sample at batch 8 (the agent's fixed chunk), medians of 30 calls. Rendering and data
loading are not included (benchmarks/dataset_speed.py measures those). ``infer_frozen_ms_per_sample_batch8``
is the same batch through a frozen TorchScript copy (batch norm folded into the convolutions), to
show what inference could gain without changing the network (its numbers differ in the last bits).
``--candidate FUSION:WIDTHS[:VISIBILITY_WIDTHS]`` measures those instead of the built-in list.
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


Candidate = tuple[str, tuple[int, int, int, int]] | tuple[str, tuple[int, int, int, int], tuple[int, ...]]


def parse_candidate(text: str) -> Candidate:
    """``late:8,12,24,48:4,6,12,24`` -> ("late", (8, 12, 24, 48), (4, 6, 12, 24))."""
    parts = text.split(":")
    try:
        fusion = Fusion(parts[0]).value
        widths = [tuple(int(w) for w in p.split(",")) for p in parts[1:]]
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"{text!r}: {e}") from None
    if not 1 <= len(widths) <= 2 or any(len(w) != 4 for w in widths):
        raise argparse.ArgumentTypeError(f"{text!r}: want FUSION:W1,W2,W3,W4[:V1,V2,V3,V4]")
    return (fusion, *widths)  # type: ignore[return-value]


def measure(
    fusion: str,
    widths: tuple[int, int, int, int],
    batch: int,
    repeats: int,
    visibility_widths: tuple[int, ...] = ModelConfig.visibility_widths,
) -> dict:
    torch.manual_seed(0)
    config = ModelConfig(fusion=Fusion(fusion), widths=widths, visibility_widths=visibility_widths)  # type: ignore[arg-type]
    model = WaypointNet(config)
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
        frozen = torch.jit.freeze(torch.jit.trace(model, eight[:3]))
        tf = []
        for i in range(32):
            t = time.perf_counter()
            frozen(*eight[:3])
            if i >= 2:  # the first calls of a frozen module optimise its graph
                tf.append(time.perf_counter() - t)
    return {
        "fusion": fusion,
        "widths": list(widths),
        **({"visibility_widths": list(visibility_widths)} if fusion == "late" else {}),
        "parameters": parameter_count(model),
        "train_samples_per_s": round(statistics.median(rates)),
        "infer_ms_batch1": round(1000 * statistics.median(t1), 2),
        "infer_ms_per_sample_batch8": round(1000 * statistics.median(t8) / 8, 2),
        "infer_frozen_ms_per_sample_batch8": round(1000 * statistics.median(tf) / 8, 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument(
        "--candidate",
        type=parse_candidate,
        action="append",
        help="FUSION:W1,W2,W3,W4[:V1,V2,V3,V4] (late fusion's visibility widths); repeat for more",
    )
    args = ap.parse_args()
    for fusion, widths, *visibility in args.candidate or CANDIDATES:
        extra = {"visibility_widths": visibility[0]} if visibility else {}
        print(json.dumps(measure(fusion, widths, args.batch, args.repeats, **extra)), flush=True)


if __name__ == "__main__":
    main()
