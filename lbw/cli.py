"""The ``lbw`` command (DESIGN.md section 6). With ``--json`` the last printed line is one JSON
object; progress goes to stderr."""

from __future__ import annotations

import enum
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, NoReturn, TypeVar

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from lbw.sim.town_spec import TownFileError

if TYPE_CHECKING:
    from lbw.pipeline import AblationSpec

app = typer.Typer(
    add_completion=False,
    rich_markup_mode="markdown",  # docstrings wrap as paragraphs; "[m]" in a help text is not a style tag
    no_args_is_help=True,
    help="LbW Lab: Learning by Watching on a 2D driving simulator.",
)
err = Console(stderr=True)

E = TypeVar("E", bound=enum.Enum)
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object as the last line.")]


def _fail(message: str) -> NoReturn:
    err.print("[red]error:[/red] ", end="")
    err.print(message, markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(2)


def _choice(kind: type[E], value: str, what: str) -> E:
    """``value`` as a member of the string enum ``kind``, or exit naming the choices."""
    try:
        return kind(value)
    except ValueError:
        names = [str(m.value) for m in kind]
        _fail(f"unknown {what} {value!r}; choose {', '.join(names[:-1])} or {names[-1]}")


def _emit(result: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k:>20}: {v}")


def _progress() -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err,
        transient=False,
    )


@app.command("sim-bench")
def sim_bench(
    town: Annotated[str, typer.Option(help="Town name or town file")] = "Town01",
    traffic: Annotated[str, typer.Option(help="empty | regular | dense")] = "regular",
    seconds: Annotated[float, typer.Option(help="Simulated seconds to run")] = 60.0,
    seed: int = 0,
    as_json: JsonOpt = False,
) -> None:
    """World steps per second with every background vehicle's expert running (one process)."""
    from lbw.sim.world import DT, Traffic, World, WorldConfig

    traffic_v = _choice(Traffic, traffic, "traffic")
    try:
        world = World(WorldConfig(town=town, traffic=traffic_v, seed=seed))
    except TownFileError as exc:
        _fail(str(exc))
    steps = max(int(round(seconds / DT)), 1)
    for _ in range(20):
        world.step()  # warm-up
    start = time.perf_counter()
    with _progress() as bar:
        task = bar.add_task(f"{world.town.name} {traffic}", total=steps)
        for k in range(steps):
            world.step()
            if k % 100 == 0:
                bar.update(task, completed=k)
        bar.update(task, completed=steps)
    wall = time.perf_counter() - start
    _emit(
        {
            "town": world.town.name,
            "traffic": str(traffic_v),
            "vehicles": world.n,
            "pedestrians": world.peds.count,
            "steps": steps,
            "steps_per_s": round(steps / wall, 1),
            "sim_s_per_wall_s": round(steps * DT / wall, 1),
        },
        as_json,
    )


def _suite_specs(suite: str, town: str | None, episodes: int | None) -> tuple[str, list]:
    """The town and the (first ``episodes``) episode specs of ``suite``, or a clear exit."""
    from lbw.bench.suites import SuiteError, get_suite, suite_episodes
    from lbw.sim.town import load_town

    try:
        s = get_suite(suite)
        town_name = town or s.default_town
        load_town(town_name)
        specs = suite_episodes(s, town_name)
    except (SuiteError, TownFileError) as exc:
        _fail(str(exc))
    if episodes is not None:
        if episodes < 1:
            _fail("--episodes must be >= 1")
        specs = specs[:episodes]
    return town_name, specs


def _run_expert_episode(spec):  # top level: picklable for the process pool
    from lbw.bench.episode import run_episode

    return run_episode(spec)


@app.command("expert")
def expert(
    suite: Annotated[str, typer.Option(help="nc-empty | nc-regular | nc-dense | ob")],
    town: Annotated[str | None, typer.Option(help="Town (default: the suite's test town)")] = None,
    episodes: Annotated[int | None, typer.Option(help="Run only the first N episodes")] = None,
    workers: Annotated[int, typer.Option(help="Worker processes")] = 2,
    as_json: JsonOpt = False,
) -> None:
    """Run the expert autopilot as the ego over a suite's episodes."""
    from lbw.bench.episode import Outcome
    from lbw.bench.summary import summarize

    town_name, specs = _suite_specs(suite, town, episodes)
    start = time.perf_counter()
    results = []
    with _progress() as bar, ProcessPoolExecutor(max_workers=max(1, workers)) as pool:
        task = bar.add_task(f"expert {suite} {town_name}", total=len(specs))
        for r in pool.map(_run_expert_episode, specs):
            results.append(r)
            bar.advance(task)
    summary = summarize(results)
    _emit(
        {
            "suite": suite,
            "town": town_name,
            "episodes": summary["episodes"],
            "success_rate": summary["success_rate"],
            "collisions": summary["collisions"],
            "timeouts": sum(r.outcome == Outcome.TIMEOUT for r in results),
            "red_lights": summary["red_lights"],
            "failures": [
                {"route": r.route, "seed": r.traffic_seed, "reason": r.reason}
                for r in results
                if r.outcome != Outcome.SUCCESS
            ],
            "wall_s": round(time.perf_counter() - start, 1),
        },
        as_json,
    )


@app.command("collect")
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
    from lbw.sim.world import Traffic

    if not minutes > 0:
        _fail(f"--minutes must be > 0, got {minutes}")
    traffic_kind = _choice(Traffic, traffic, "traffic")
    try:
        load_town(town)
    except TownFileError as exc:
        _fail(str(exc))
    cfg = CollectConfig(drive=DriveConfig(town=town, minutes=minutes, seed=seed, traffic=traffic_kind))
    with _progress() as bar:
        task = bar.add_task(f"collect {town} {minutes:g} min {traffic}", total=1000)
        result = collect(
            cfg, on_progress=lambda f, m: bar.update(task, completed=int(1000 * f), description=m)
        )
        summary = result.summary()
        if record:
            summary |= _record_drive(result.path, record_ego_model, bar)
    _emit(summary, as_json)


def _record_drive(dataset: Path, ego_model: Path | None, bar: Progress) -> dict:
    """Record a sample of the collected drive next to it; its size and size per minute."""
    from lbw.data.store import read_dataset
    from lbw.model.checkpoint import CheckpointError
    from lbw.record.dataset import record_drive
    from lbw.record.verify import read_recording
    from lbw.sim.world import DT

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
        _fail(str(exc))
    info = read_recording(path)
    frames = info.entities["/ego/bev"].rows
    return {
        "recording": str(path),
        "recording_bytes": info.bytes,
        "recording_mb_per_min": round(info.bytes / 1e6 / max(frames * DT / 60.0, 1e-9), 3),
        "recording_wall_s": round(time.perf_counter() - start, 2),
    }


def _dataset_arg(value: str):
    """A dataset folder, or the key of one under runs/datasets/."""
    from lbw.artifacts import runs_dir
    from lbw.data.store import read_dataset

    path = Path(value)
    if not path.exists() and (runs_dir() / "datasets" / value).exists():
        path = runs_dir() / "datasets" / value
    return read_dataset(path)


@app.command("train")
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

    kind = _choice(Variant, variant, "variant")
    loss_kind = _choice(WatchedLoss, watched_loss, "--watched-loss")
    if device not in ("auto", "cpu") and not device.startswith("cuda"):
        _fail(f"unknown --device {device!r}; choose auto, cpu or cuda")
    if samples is not None and samples < 1:
        _fail("--samples must be >= 1")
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
        _fail(str(exc))
    try:
        dataset = _dataset_arg(data)
    except DatasetError as exc:
        _fail(str(exc))
    with _progress() as bar:
        val_set = None
        if val == "town02":
            _fail(
                "the validation drive is a held-out Town01 collection now "
                "(no choice may read the test town): use --val standard"
            )
        if val == "standard":
            task = bar.add_task("validation set (Town01, held out)", total=1000)
            path = collect(
                VALIDATION, on_progress=lambda f, m: bar.update(task, completed=int(1000 * f))
            ).path
            val_set = _dataset_arg(str(path))
        elif val != "none":
            try:
                val_set = _dataset_arg(val)
            except DatasetError as exc:
                _fail(str(exc))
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
            _fail(str(exc))
    _emit(result.summary(), as_json)


@app.command("bench")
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
    as_json: JsonOpt = False,
) -> None:
    """Drive a suite's episodes with a trained model (or the expert, or the oracle: the waypoints
    a perfect network would predict, through the same controller) as the ego; finished episodes
    are stored in `runs/bench/<hash>/` and never rerun."""
    from lbw.bench.runner import BenchConfig, BenchError, bench
    from lbw.model.checkpoint import CheckpointError

    town_name, specs = _suite_specs(suite, town, episodes)
    for name, value in (("--batch", batch), ("--workers", workers)):
        if value < 1:
            _fail(f"{name} must be >= 1")
    config = BenchConfig(model=model, suite=suite, town=town_name, seed=seed, episodes=len(specs))
    try:
        config.model_file()  # a missing model is refused before a progress bar is drawn
    except BenchError as exc:
        _fail(str(exc))
    with _progress() as bar:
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
            _fail(str(exc))
    _emit({**result.summary(), "failures": result.failures()}, as_json)


def _ablation_spec(preset: str | None, spec: Path | None) -> AblationSpec:
    """The ``AblationSpec`` of ``--preset`` or ``--spec`` (exactly one), or exit 2 naming the problem."""
    import pydantic

    from lbw.pipeline import AblationSpec
    from lbw.pipeline import preset as get_preset

    if (preset is None) == (spec is None):
        _fail("give exactly one of --preset and --spec")
    try:
        return get_preset(preset) if preset else AblationSpec.model_validate_json(spec.read_text())  # type: ignore[union-attr]
    except (ValueError, OSError, pydantic.ValidationError) as exc:
        _fail(f"bad ablation spec: {exc}")


@app.command("ablate")
def ablate_cmd(
    preset: Annotated[str | None, typer.Option(help="quick | paper")] = None,
    spec: Annotated[Path | None, typer.Option(help="An ablation spec as a JSON file")] = None,
    workers: Annotated[int, typer.Option(help="Steps run in parallel (processes)")] = 2,
    out: Annotated[Path | None, typer.Option(help="Also write the tables' JSON here")] = None,
    as_json: JsonOpt = False,
) -> None:
    """Run an ablation plan (collect -> train -> bench, cached per step) and print the paper's
    tables beside the paper's numbers."""
    from lbw.artifacts import code_version, config_hash, runs_dir
    from lbw.pipeline import expand, markdown, results_report, run_plan

    ablation = _ablation_spec(preset, spec)
    if workers < 1:
        _fail("--workers must be >= 1")
    steps = expand(ablation)
    start = time.perf_counter()
    with _progress() as bar:
        task = bar.add_task(f"ablation: {len(steps)} steps", total=len(steps))

        def on_step(step, status, result) -> None:
            if status == "started":
                err.print(f"  start  {step.label}", highlight=False)
            else:
                bar.advance(task)

        try:
            results = run_plan(steps, workers=workers, on_step=on_step)
        except Exception as exc:  # a step failed: the finished ones stay cached
            _fail(f"ablation stopped: {type(exc).__name__}: {exc}")
    spec_json = ablation.model_dump(mode="json")
    command = f"lbw ablate --preset {preset}" if preset else f"lbw ablate --spec {spec}"
    report = {
        **results_report(
            ablation,
            steps,
            results,
            preset_name=preset,
            commands=[command + (f" --workers {workers}" if workers != 2 else "")],
        ),
        "wall_s": round(time.perf_counter() - start, 1),
        "code": code_version(),  # the checkout that assembled the tables (each artifact's meta has its own)
    }
    folder = runs_dir() / "ablations" / config_hash(spec_json, salt="ablation")
    folder.mkdir(parents=True, exist_ok=True)
    for path in [folder / "results.json", *([out] if out else [])]:
        path.write_text(json.dumps(report, indent=1) + "\n")
    err.print(markdown(report), highlight=False, markup=False)
    _emit(
        report
        if as_json
        else {"steps": len(steps), "wall_s": report["wall_s"], "results": str(folder / "results.json")},
        as_json,
    )


@app.command("tables")
def tables_cmd(
    preset: Annotated[str | None, typer.Option(help="quick | paper")] = None,
    spec: Annotated[Path | None, typer.Option(help="An ablation spec as a JSON file")] = None,
    out: Annotated[Path | None, typer.Option(help="Write the tables' JSON here")] = None,
    as_json: JsonOpt = False,
) -> None:
    """The tables of a finished ablation, from its stored artifacts alone (nothing runs): the
    same artifacts give the same bytes. ``lbw tables --preset quick --out docs/results.json``."""
    from lbw.pipeline import expand, markdown, results_report, stored_results

    ablation = _ablation_spec(preset, spec)
    steps = expand(ablation)
    which = f"--preset {preset}" if preset else f"--spec {spec}"
    try:
        results = stored_results(steps)
    except ValueError as exc:
        _fail(f"{exc}; run `lbw ablate {which}` first")
    command = f"lbw tables {which}" + (f" --out {out}" if out else "")
    report = results_report(ablation, steps, results, preset_name=preset, commands=[command])
    text = json.dumps(report, indent=1) + "\n"
    if out:
        out.write_text(text)
    err.print(markdown(report), highlight=False, markup=False)
    _emit(report if as_json else {"steps": len(steps), "out": str(out) if out else None}, as_json)


@app.command("figure")
def figure(
    kind: Annotated[str, typer.Argument(help="town | bev")],
    out: Annotated[Path, typer.Option(help="PNG file to write")],
    town: Annotated[str, typer.Option(help="Town name or file")] = "Town01",
    traffic: Annotated[str, typer.Option(help="Traffic drawn on the map")] = "regular",
    seconds: Annotated[float, typer.Option(help="Simulated seconds before the snapshot")] = 30.0,
    seed: int = 0,
) -> None:
    """Draw a figure. ``town``: lanes, lights, crosswalks, buildings, suite routes and traffic;
    ``bev``: the paper's Fig. 2 (scene, LiDAR, ego BEV, a watched car's estimated BEV)."""
    if kind not in ("town", "bev"):
        _fail(f"unknown figure {kind!r}; available: town, bev")
    if kind == "bev":
        from lbw.figures import save_png
        from lbw.figures_bev import bev_figure

        try:
            img = bev_figure(town, seed=seed, seconds=seconds)
        except ValueError as exc:  # TownFileError included
            _fail(str(exc))
        err.print(f"wrote {save_png(img, out)}")
        return
    from lbw.figures import ROUTE_COLORS, draw_agents, draw_lights, draw_route, draw_town, save_png
    from lbw.sim.world import DT, Traffic, World, WorldConfig

    traffic_kind = _choice(Traffic, traffic, "traffic")
    try:
        world = World(WorldConfig(town=town, traffic=traffic_kind, seed=seed))
    except TownFileError as exc:
        _fail(str(exc))
    for _ in range(int(seconds / DT)):
        world.step()
    img, cv = draw_town(world.town, px_per_m=3.0)
    try:
        from lbw.bench.suites import SuiteError, load_routes, route_for

        for k, spec in enumerate(load_routes(world.town.name, "nocrash")[:5]):
            draw_route(img, cv, route_for(world.town, spec).xy, ROUTE_COLORS[k % len(ROUTE_COLORS)])
    except SuiteError:
        pass
    draw_lights(img, cv, world.town, world.light_states)
    vp = world.config.vehicle
    draw_agents(img, cv, world.pose, vp.length, vp.width, pedestrians=world.peds.xy)
    path = save_png(img, out)
    err.print(f"wrote {path}")


@app.command("view")
def view(
    file: Annotated[Path, typer.Argument(help="A Rerun recording (.rrd)")],
    port: Annotated[int, typer.Option(help="Port of the web viewer (0: any free port)")] = 9090,
    no_browser: Annotated[bool, typer.Option("--no-browser", help="Print the URL, open no browser")] = False,
    web: Annotated[bool, typer.Option("--web", help="The web viewer even where a display exists")] = False,
) -> None:
    """Open a recording: the native Rerun viewer where there is a display, otherwise the web
    viewer from the rerun wheel served on 127.0.0.1 (Ctrl-C stops it)."""
    from lbw.record.verify import RecordingError, check_recording
    from lbw.record.viewer import RecordingServer, ViewerError, has_display, open_native

    try:
        check_recording(file)
    except RecordingError as exc:
        _fail(str(exc))
    try:
        if has_display() and not web:
            raise typer.Exit(open_native(file))
        err.print("preparing the web viewer (extracted once per rerun version)")
        server = RecordingServer({file.name: file.resolve()}, port=port)
    except ViewerError as exc:
        _fail(str(exc))
    url = server.url()
    print(url, flush=True)
    if not no_browser:
        import webbrowser

        webbrowser.open(url)
    err.print(f"serving {file} on {server.origin} (Ctrl-C to stop)")
    try:
        server.httpd.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.httpd.server_close()


def _plugin_commands() -> None:
    """Commands that other installed packages register under the ``lbw.commands`` entry-point
    group: the service adds ``lbw serve`` (``backend.cli``), and lbw imports nothing from it."""
    from importlib.metadata import entry_points

    for ep in entry_points(group="lbw.commands"):
        app.command(ep.name)(ep.load())


_plugin_commands()


def main() -> None:  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(app())
