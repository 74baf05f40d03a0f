"""The ``lbw collect``, ``lbw train`` and ``lbw bench`` commands: one pipeline step each, as the
ablation runs them (``lbw.cli`` registers them)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.progress import Progress

from lbw.cli_common import JsonOpt, choice, dataset_step, emit, fail, progress_bar, suite_specs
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
    from lbw.sim.town import load_town
    from lbw.sim.world_types import Traffic
    from lbw.steps import CollectStep

    if not minutes > 0:
        fail(f"--minutes must be > 0, got {minutes}")
    traffic_kind = choice(Traffic, traffic, "traffic")
    try:
        load_town(town)
    except TownFileError as exc:
        fail(str(exc))
    step = CollectStep(town=town, minutes=minutes, seed=seed, traffic=traffic_kind)
    with progress_bar() as bar:
        task = bar.add_task(f"collect {town} {minutes:g} min {traffic}", total=1000)
        summary = step.run(lambda f, m: bar.update(task, completed=int(1000 * f), description=m))
        if record:
            summary |= _record_drive(step.path(), record_ego_model, bar)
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


def _channel_counts(flag: str, text: str | None) -> tuple[int, ...] | None:
    """``"8,12,24,48"`` -> ``(8, 12, 24, 48)``; TrainConfig checks the counts themselves."""
    if text is None:
        return None
    try:
        return tuple(int(w) for w in text.split(","))
    except ValueError:
        fail(f"{flag} takes comma-separated channel counts such as 8,12,24,48, got {text!r}")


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
        int | None,
        typer.Option(
            help="Samples to draw in training when --epochs is not given, rounded up to whole "
            "epochs (the JSON gives samples_requested and samples_trained)"
        ),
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
    device: Annotated[
        str,
        typer.Option(
            help="auto (CUDA if present) | cpu | cuda | cuda:N. A model trained on a GPU differs "
            "from the CPU one, so the device is part of its key"
        ),
    ] = "auto",
    threads: Annotated[
        int | None,
        typer.Option(
            help="CPU threads torch trains with (default 1). The model depends on them, so they "
            "are part of its key; give each of several trainings run at once its share, or they "
            "slow each other down many times over"
        ),
    ] = None,
    widths: Annotated[
        str | None,
        typer.Option(
            help="Backbone channels at strides 2, 4, 8, 16, e.g. 8,12,24,48 (default 16,24,48,96); "
            "narrower trains and drives faster and is another model"
        ),
    ] = None,
    visibility_widths: Annotated[
        str | None,
        typer.Option(help="Late fusion's visibility-backbone channels (default 8,12,24,48)"),
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """Train a waypoint policy on a collection; the model lands in `runs/models/<hash>/` (reused
    when it exists). val_l1 is measured on the ego samples of a held-out Town01 collection (5
    minutes, dense traffic, data seed 100: the training town, never the test towns)."""
    from lbw.data.store import DatasetError
    from lbw.steps import VALIDATION_STEP, TrainStep
    from lbw.train.bc import TrainConfig, Variant, WatchedLoss, resolve_device, usable_device

    kind = choice(Variant, variant, "variant")
    choice(WatchedLoss, watched_loss, "--watched-loss")
    if device not in ("auto", "cpu") and not device.startswith("cuda"):
        fail(f"unknown --device {device!r}; choose auto, cpu or cuda")
    device = resolve_device(device)
    if samples is not None and samples < 1:
        fail("--samples must be >= 1")
    if threads is not None and threads < 1:
        fail("--threads must be >= 1")
    if val == "town02":
        fail(
            "the validation drive is a held-out Town01 collection now "
            "(no choice may read the test town): use --val standard"
        )
    given = {
        "epochs": epochs,
        "watched_loss": watched_loss,
        "speed_input": speed_input,
        "speed_loss": speed_loss,
        "speed_dropout": speed_dropout,
        "keep_stopped": keep_stopped,
        "threads": threads,
        "device": device,
        "widths": _channel_counts("--widths", widths),
        "visibility_widths": _channel_counts("--visibility-widths", visibility_widths),
    }  # the TrainConfig fields an ablation sets through spec.train, as they are given here
    options = {k: v for k, v in given.items() if v is not None and v != getattr(TrainConfig, k)}
    try:
        step = TrainStep(
            data=dataset_step(data),
            variant=kind,
            seed=seed,
            refurbish=refurbish,
            wp_noise=wp_noise,
            sample_budget=samples,
            val=VALIDATION_STEP if val == "standard" else None if val == "none" else dataset_step(val),
            options=tuple(options.items()),
        )
        usable_device(step.train_config().device)  # refuses bad options before any work
    except (DatasetError, ValueError) as exc:
        fail(str(exc))
    with progress_bar() as bar:
        if step.val == VALIDATION_STEP and not step.val.is_done():
            task = bar.add_task("validation set (Town01, held out)", total=1000)
            step.val.run(lambda f, m: bar.update(task, completed=int(1000 * f)))
        task = bar.add_task(f"train {variant}", total=1000)
        try:
            summary = step.run(lambda f, m: bar.update(task, completed=int(1000 * f), description=m))
        except ValueError as exc:
            fail(str(exc))
    emit(summary, as_json)


def bench_cmd(
    model: Annotated[
        str,
        typer.Option(
            help="A model folder or model.pt, 'expert', or 'oracle' "
            "(true-route waypoints through the controller)"
        ),
    ],
    suite: Annotated[str, typer.Option(help="nc-empty | nc-regular | nc-dense | ob | t3-... | dev-...")],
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
    from lbw.bench.runner import BenchError
    from lbw.model.checkpoint import CheckpointError
    from lbw.steps import BenchStep

    town_name, specs = suite_specs(suite, town, episodes)
    for name, value in (("--batch", batch), ("--workers", workers)):
        if value < 1:
            fail(f"{name} must be >= 1")
    settings: dict = {}
    if controller is not None:
        try:
            settings = json.loads(controller)
            if not isinstance(settings, dict):
                raise ValueError("expected a JSON object of ControllerConfig fields")
            if model == "expert":  # even "{}": the option means nothing here
                raise ValueError("the expert drives without the waypoint controller")
        except ValueError as exc:  # json.JSONDecodeError is one
            fail(f"--controller: {exc}")
    step = BenchStep(
        model, suite, seed=seed, episodes=len(specs), controller=tuple(settings.items()), town=town_name
    )
    try:
        config = step.bench_config()
    except ValueError as exc:  # a ControllerConfig field that does not exist or is out of range
        fail(f"--controller: {exc}")
    try:
        config.model_file()  # a missing model is refused before a progress bar is drawn
    except BenchError as exc:
        fail(str(exc))
    with progress_bar() as bar:
        task = bar.add_task(f"bench {Path(model).name} {suite} {town_name}", total=len(specs))
        try:
            result = step.bench(
                lambda f, m: bar.update(task, completed=round(f * len(specs))),
                workers=workers,
                batch=batch,
                record_all=record,
            )
        except (BenchError, CheckpointError) as exc:
            fail(str(exc))
    emit({**result.summary(), "failures": result.failures()}, as_json)
