"""The ``lbw collect``, ``lbw train`` and ``lbw bench`` commands: one pipeline step each, as the
ablation runs them (``lbw.cli`` registers them)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.progress import Progress

from lbw.cli_common import JsonOpt, choice, dataset_arg, emit, fail, progress_bar, suite_specs
from lbw.sim.town_spec import TownFileError


def collect_cmd(
    town: Annotated[str, typer.Option(help="Town name or town file")] = "Town01",
    minutes: Annotated[float, typer.Option(help="Simulated minutes of driving")] = 10.0,
    seed: Annotated[int, typer.Option(help="World, traffic and sensor-noise seed")] = 0,
    traffic: Annotated[str, typer.Option(help="empty | regular | dense")] = "dense",
    record: Annotated[
        bool, typer.Option("--record", help="Also record the drive's first minute to `<dataset>/drive.rrd`")
    ] = False,
    record_ego_model: Annotated[
        Path | None, typer.Option(help="With --record: an ego model whose refurbished waypoints are recorded")
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """Drive the expert ego for M simulated minutes and store its ego and LbW samples in
    `runs/datasets/<config hash>/` (reused when it exists)."""
    from lbw.data.collect import CollectConfig, collect
    from lbw.data.drive import DriveConfig
    from lbw.sim.town import load_town
    from lbw.sim.world_types import Traffic

    if not minutes > 0:
        fail(f"--minutes must be > 0, got {minutes}")
    traffic_kind = choice(Traffic, traffic, "traffic")
    try:
        load_town(town)
    except TownFileError as exc:
        fail(str(exc))
    cfg = CollectConfig(drive=DriveConfig(town=town, minutes=minutes, seed=seed, traffic=traffic_kind))
    with progress_bar() as bar:
        task = bar.add_task(f"collect {town} {minutes:g} min {traffic}", total=1000)
        result = collect(
            cfg, on_progress=lambda f, m: bar.update(task, completed=int(1000 * f), description=m)
        )
        summary = result.summary()
        if record:
            summary |= _record_drive(result.path, record_ego_model, bar)
    emit(summary, as_json)


def _record_drive(dataset: Path, ego_model: Path | None, bar: Progress) -> dict:
    """Record a sample of the collected drive next to it; its size and size per minute."""
    from lbw.data.store import read_dataset
    from lbw.model.checkpoint import CheckpointError
    from lbw.record.dataset import record_drive
    from lbw.record.verify import read_recording
    from lbw.sim.world_types import DT

    task = bar.add_task("recording", total=1000)
    start = time.perf_counter()
    try:
        path = record_drive(
            read_dataset(dataset),
            dataset / "drive.rrd",
            ego_model=ego_model,
            on_progress=lambda f, m: bar.update(task, completed=int(1000 * f), description=m),
        )
    except (CheckpointError, ValueError) as exc:
        fail(str(exc))
    info = read_recording(path)
    frames = info.entities["/ego/bev"].rows
    return {
        "recording": str(path),
        "recording_bytes": info.bytes,
        "recording_mb_per_min": round(info.bytes / 1e6 / max(frames * DT / 60.0, 1e-9), 3),
        "recording_wall_s": round(time.perf_counter() - start, 2),
    }


def train_cmd(
    variant: Annotated[str, typer.Option(help="ego | lbw | lbw-early | lbw-late")],
    data: Annotated[str, typer.Option(help="Dataset folder (or its key under runs/datasets)")],
    seed: Annotated[int, typer.Option(help="Initialisation, shuffling and augmentation seed")] = 0,
    refurbish: Annotated[
        float | None, typer.Option(help="Refurbish LbW labels with this beta (0..1)")
    ] = None,
    wp_noise: Annotated[float, typer.Option(help="Gaussian noise [m] on the LbW labels")] = 0.0,
    epochs: Annotated[int | None, typer.Option(help="Epochs (default: from --samples)")] = None,
    samples: Annotated[
        int | None, typer.Option(help="Samples to draw in training when --epochs is not given")
    ] = None,
    watched_loss: Annotated[
        str, typer.Option(help="inferred (LbW) | min-over-commands (LAV) for watched vehicles")
    ] = "inferred",
    speed_input: Annotated[
        bool, typer.Option("--speed-input/--no-speed-input", help="Tile the ego speed into the net (LBC)")
    ] = False,
    speed_loss: Annotated[
        float, typer.Option(help="Weight of a speed-prediction head's L1 (CILRS); needs --speed-input")
    ] = 0.0,
    speed_dropout: Annotated[
        float,
        typer.Option(help="Probability that a training sample's speed input reads 0; needs --speed-input"),
    ] = 0.0,
    keep_stopped: Annotated[
        float | None, typer.Option(help="Fraction of standing-and-staying samples drawn per epoch")
    ] = None,
    val: Annotated[
        str,
        typer.Option(help="Validation dataset; 'standard' collects the held-out Town01 one; 'none'"),
    ] = "standard",
    device: Annotated[str, typer.Option(help="auto (CUDA if present) | cpu | cuda")] = "auto",
    as_json: JsonOpt = False,
) -> None:
    """Train a waypoint policy on a collection; the model lands in `runs/models/<hash>/` (reused
    when it exists). val_l1 is measured on the ego samples of a held-out Town01 collection (5
    minutes, dense traffic, data seed 100: the training town, never the test towns)."""
    from lbw.data.collect import collect
    from lbw.data.store import DatasetError
    from lbw.train.bc import VALIDATION, TrainConfig, Variant, WatchedLoss, train

    kind = choice(Variant, variant, "variant")
    loss_kind = choice(WatchedLoss, watched_loss, "--watched-loss")
    if device not in ("auto", "cpu") and not device.startswith("cuda"):
        fail(f"unknown --device {device!r}; choose auto, cpu or cuda")
    if samples is not None and samples < 1:
        fail("--samples must be >= 1")
    try:
        cfg = TrainConfig(
            variant=kind,
            seed=seed,
            epochs=epochs,
            refurbish=refurbish,
            wp_noise=wp_noise,
            watched_loss=loss_kind,
            sample_budget=samples or TrainConfig.sample_budget,
            speed_input=speed_input,
            speed_loss=speed_loss,
            speed_dropout=speed_dropout,
            keep_stopped=TrainConfig.keep_stopped if keep_stopped is None else keep_stopped,
        )
    except ValueError as exc:
        fail(str(exc))
    try:
        dataset = dataset_arg(data)
    except DatasetError as exc:
        fail(str(exc))
    with progress_bar() as bar:
        val_set = None
        if val == "town02":
            fail(
                "the validation drive is a held-out Town01 collection now "
                "(no choice may read the test town): use --val standard"
            )
        if val == "standard":
            task = bar.add_task("validation set (Town01, held out)", total=1000)
            path = collect(
                VALIDATION, on_progress=lambda f, m: bar.update(task, completed=int(1000 * f))
            ).path
            val_set = dataset_arg(str(path))
        elif val != "none":
            try:
                val_set = dataset_arg(val)
            except DatasetError as exc:
                fail(str(exc))
        task = bar.add_task(f"train {variant}", total=1000)
        try:
            result = train(
                cfg,
                dataset,
                val=val_set,
                device=device,
                on_progress=lambda f, m: bar.update(task, completed=int(1000 * f), description=m),
            )
        except ValueError as exc:
            fail(str(exc))
    emit(result.summary(), as_json)


def bench_cmd(
    model: Annotated[
        str,
        typer.Option(
            help="A model folder or model.pt, 'expert', or 'oracle' "
            "(true-route waypoints through the controller)"
        ),
    ],
    suite: Annotated[str, typer.Option(help="nc-empty | nc-regular | nc-dense | ob | t3-...")],
    seed: Annotated[int, typer.Option(help="Seed of the agent's perception noise")] = 0,
    town: Annotated[str | None, typer.Option(help="Town (default: the suite's test town)")] = None,
    episodes: Annotated[int | None, typer.Option(help="Run only the first N episodes")] = None,
    workers: Annotated[int, typer.Option(help="Worker processes (one torch thread each)")] = 2,
    batch: Annotated[int, typer.Option(help="Episodes a worker steps together (one model call)")] = 8,
    record: Annotated[
        bool, typer.Option("--record", help="Write one Rerun .rrd per episode (reruns them; lbw view FILE)")
    ] = False,
    controller: Annotated[
        str | None,
        typer.Option(
            help="Waypoint-controller settings of a model or the oracle as JSON, e.g. "
            "'{\"lookahead_min\": 3.0}' (fields of lbw.control.pid.ControllerConfig; as an ablation's "
            "spec.controller)"
        ),
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """Drive a suite's episodes with a trained model (or the expert, or the oracle: the waypoints
    a perfect network would predict, through the same controller) as the ego; finished episodes
    are stored in `runs/bench/<hash>/` and never rerun."""
    from lbw.bench.runner import BenchConfig, BenchError, bench
    from lbw.model.checkpoint import CheckpointError

    town_name, specs = suite_specs(suite, town, episodes)
    for name, value in (("--batch", batch), ("--workers", workers)):
        if value < 1:
            fail(f"{name} must be >= 1")
    tuned = None
    if controller is not None:
        from lbw.ablation import controller_config

        try:
            settings = json.loads(controller)
            if not isinstance(settings, dict):
                raise ValueError("expected a JSON object of ControllerConfig fields")
            if model == "expert":
                raise ValueError("the expert drives without the waypoint controller")
            tuned = controller_config(settings)
        except ValueError as exc:  # json.JSONDecodeError is one
            fail(f"--controller: {exc}")
    config = BenchConfig(
        model=model, suite=suite, town=town_name, seed=seed, episodes=len(specs), controller=tuned
    )
    try:
        config.model_file()  # a missing model is refused before a progress bar is drawn
    except BenchError as exc:
        fail(str(exc))
    with progress_bar() as bar:
        task = bar.add_task(f"bench {Path(model).name} {suite} {town_name}", total=len(specs))
        try:
            result = bench(
                config,
                workers=workers,
                batch=batch,
                record=record,
                on_progress=lambda f, m: bar.update(task, completed=round(f * len(specs))),
            )
        except (BenchError, CheckpointError) as exc:
            fail(str(exc))
    emit({**result.summary(), "failures": result.failures()}, as_json)
