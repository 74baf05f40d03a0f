"""The ``lbw`` command (docs/design.md section 6). With ``--json`` the last printed line is one JSON
object; progress goes to stderr."""

from __future__ import annotations

import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from lbw.cli_common import JsonOpt, choice, emit, err, fail, progress_bar, suite_specs
from lbw.cli_run import bench_cmd, collect_cmd, train_cmd
from lbw.sim.town_spec import TownFileError

if TYPE_CHECKING:
    from lbw.pipeline import AblationSpec

app = typer.Typer(
    add_completion=False,
    rich_markup_mode="markdown",  # docstrings wrap as paragraphs; "[m]" in a help text is not a style tag
    no_args_is_help=True,
    help="LbW Lab: Learning by Watching on a 2D driving simulator.",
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
    from lbw.sim.world import World
    from lbw.sim.world_types import DT, Traffic, WorldConfig

    traffic_v = choice(Traffic, traffic, "traffic")
    try:
        world = World(WorldConfig(town=town, traffic=traffic_v, seed=seed))
    except TownFileError as exc:
        fail(str(exc))
    steps = max(int(round(seconds / DT)), 1)
    for _ in range(20):
        world.step()  # warm-up
    start = time.perf_counter()
    with progress_bar() as bar:
        task = bar.add_task(f"{world.town.name} {traffic}", total=steps)
        for k in range(steps):
            world.step()
            if k % 100 == 0:
                bar.update(task, completed=k)
        bar.update(task, completed=steps)
    wall = time.perf_counter() - start
    emit(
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


def _run_expert_episode(spec):  # top level: picklable for the process pool
    from lbw.bench.episode import run_episode

    return run_episode(spec)


@app.command("expert")
def expert(
    suite: Annotated[str, typer.Option(help="nc-empty | nc-regular | nc-dense | ob | t3-... | dev-...")],
    town: Annotated[str | None, typer.Option(help="Town (default: the suite's test town)")] = None,
    episodes: Annotated[int | None, typer.Option(help="Run only the first N episodes")] = None,
    workers: Annotated[int, typer.Option(help="Worker processes")] = 2,
    as_json: JsonOpt = False,
) -> None:
    """Run the expert autopilot as the ego over a suite's episodes."""
    from lbw.bench.episode import Outcome
    from lbw.bench.summary import summarize

    town_name, specs = suite_specs(suite, town, episodes)
    start = time.perf_counter()
    results = []
    with progress_bar() as bar, ProcessPoolExecutor(max_workers=max(1, workers)) as pool:
        task = bar.add_task(f"expert {suite} {town_name}", total=len(specs))
        for r in pool.map(_run_expert_episode, specs):
            results.append(r)
            bar.advance(task)
    summary = summarize(results)
    emit(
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


@app.command("routes")
def routes_cmd(
    town: Annotated[str, typer.Option(help="Town name or town file")],
    per_set: Annotated[int, typer.Option(help="Start/goal pairs per route set")] = 25,
    seed: Annotated[int | None, typer.Option(help="Draw other routes (default: each set's own seed)")] = None,
    redo: Annotated[bool, typer.Option("--redo", help="Remake the sets the file already has")] = False,
    as_json: JsonOpt = False,
) -> None:
    """Make a town's route sets (NoCrash's and OB's, the held-out maneuvers' where the town has
    them), each route checked drivable by the expert, and write them beside the town file as
    `<stem>.routes.json`. Lengths follow from the size of the town's roads."""
    from lbw.bench.routes import make_routes, route_lengths, route_sets
    from lbw.bench.suites import SuiteError
    from lbw.sim.town import load_town

    if per_set < 1:
        fail("--per-set must be >= 1")
    start = time.perf_counter()
    try:
        lengths = route_lengths(load_town(town))
        sets = route_sets(town)
        with progress_bar() as bar:
            tasks = {name: bar.add_task(f"routes {name}", total=per_set) for name in sets}

            def advance(name: str, done: int, _: int) -> None:
                bar.update(tasks[name], completed=done)

            path, data = make_routes(town, per_set, seed, redo, progress=advance)
            for task in tasks.values():  # kept sets are complete too
                bar.update(task, completed=per_set)
    except (SuiteError, TownFileError) as exc:
        fail(str(exc))
    emit(
        {
            "town": data["town"],
            "path": str(path),
            "lengths_m": [lengths.low, lengths.high],
            "sets": {name: len(routes) for name, routes in data["routes"].items()},
            "wall_s": round(time.perf_counter() - start, 1),
        },
        as_json,
    )


app.command("collect")(collect_cmd)
app.command("train")(train_cmd)
app.command("bench")(bench_cmd)


def _ablation_spec(preset: str | None, spec: Path | None) -> AblationSpec:
    """The ``AblationSpec`` of ``--preset`` or ``--spec`` (exactly one), or exit 2 naming the problem."""
    import pydantic

    from lbw.pipeline import AblationSpec
    from lbw.pipeline import preset as get_preset

    if (preset is None) == (spec is None):
        fail("give exactly one of --preset and --spec")
    try:
        return get_preset(preset) if preset else AblationSpec.model_validate_json(spec.read_text())  # type: ignore[union-attr]
    except (ValueError, OSError, pydantic.ValidationError) as exc:
        fail(f"bad ablation spec: {exc}")


@app.command("ablate")
def ablate_cmd(
    preset: Annotated[str | None, typer.Option(help="small | quick | paper")] = None,
    spec: Annotated[Path | None, typer.Option(help="An ablation spec as a JSON file")] = None,
    workers: Annotated[int, typer.Option(help="Steps run in parallel (processes)")] = 2,
    out: Annotated[Path | None, typer.Option(help="Also write the tables' JSON here")] = None,
    estimate: Annotated[
        bool,
        typer.Option(
            "--estimate", help="Only predict the wall hours on this machine from the stored artifacts' rates"
        ),
    ] = False,
    as_json: JsonOpt = False,
) -> None:
    """Run an ablation plan (collect -> train -> bench, cached per step) and print the paper's
    tables beside the paper's numbers."""
    from lbw.artifacts import code_version, config_hash, runs_dir
    from lbw.pipeline import expand, markdown, results_report, run_plan

    ablation = _ablation_spec(preset, spec)
    if workers < 1:
        fail("--workers must be >= 1")
    steps = expand(ablation)
    if estimate:
        from lbw.estimate import RatesError, measured_rates
        from lbw.estimate import estimate as predict

        try:
            emit(predict(steps, measured_rates(runs_dir()), workers), as_json)
        except RatesError as exc:
            fail(f"{exc} in {runs_dir()}: run a smaller plan there first (e.g. --preset small)")
        return
    start = time.perf_counter()
    with progress_bar() as bar:
        task = bar.add_task(f"ablation: {len(steps)} steps", total=len(steps))
        began: dict[str, float] = {}  # started steps' clocks
        finished = [0]

        def on_step(step, status, result) -> None:
            # a line per start and per finish, so a log without the bar shows where a long plan is
            if status == "started":
                began[step.key] = time.perf_counter()
                err.print(f"  start  {step.label}", highlight=False)
                return
            bar.advance(task)
            finished[0] += 1
            took = time.perf_counter() - began.pop(step.key, time.perf_counter())
            how = "reused" if (result or {}).get("reused") else f"{took:.0f} s"
            err.print(f"  done   {step.label} ({how}) [{finished[0]}/{len(steps)}]", highlight=False)

        try:
            results = run_plan(steps, workers=workers, on_step=on_step)
        except Exception as exc:  # a step failed: the finished ones stay cached
            fail(f"ablation stopped: {type(exc).__name__}: {exc}")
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
    emit(
        report
        if as_json
        else {"steps": len(steps), "wall_s": report["wall_s"], "results": str(folder / "results.json")},
        as_json,
    )


@app.command("tables")
def tables_cmd(
    preset: Annotated[str | None, typer.Option(help="small | quick | paper")] = None,
    spec: Annotated[Path | None, typer.Option(help="An ablation spec as a JSON file")] = None,
    out: Annotated[Path | None, typer.Option(help="Write the tables' JSON here")] = None,
    as_json: JsonOpt = False,
) -> None:
    """The tables of a finished ablation, from its stored artifacts alone (nothing runs): the
    same artifacts give the same bytes. ``lbw tables --preset paper --out docs/results.json``."""
    from lbw.pipeline import expand, markdown, results_report, stored_results

    ablation = _ablation_spec(preset, spec)
    steps = expand(ablation)
    which = f"--preset {preset}" if preset else f"--spec {spec}"
    try:
        results = stored_results(steps)
    except ValueError as exc:
        fail(f"{exc}; run `lbw ablate {which}` first")
    command = f"lbw tables {which}" + (f" --out {out}" if out else "")
    report = results_report(ablation, steps, results, preset_name=preset, commands=[command])
    text = json.dumps(report, indent=1) + "\n"
    if out:
        out.write_text(text)
    err.print(markdown(report), highlight=False, markup=False)
    emit(report if as_json else {"steps": len(steps), "out": str(out) if out else None}, as_json)


@app.command("verify")
def verify_cmd(
    quarantine: Annotated[
        bool,
        typer.Option(
            "--quarantine", help="Move changed artifacts to runs/quarantine/ so their steps run again"
        ),
    ] = False,
    as_json: JsonOpt = False,
) -> None:
    """Check every artifact in the runs folder (LBW_RUNS_DIR) against the digests recorded when it
    was made; exit 1 if one changed or went missing. The service's database: POST /api/artifacts/verify."""
    from lbw import digests

    checked, changed = 0, []
    for kind, key in digests.all_records():
        checked += 1
        verdict = digests.check(kind, key)
        if verdict.status == "changed":
            entry = {"kind": kind, "key": key, "detail": verdict.detail}
            if quarantine:
                entry["moved_to"] = str(digests.quarantine(kind, key, digests.recorded_files(kind, key)))
            changed.append(entry)
            err.print(f"{kind} {key}: {verdict.detail}", markup=False, highlight=False)
    emit({"checked": checked, "changed": changed if as_json else len(changed)}, as_json)
    if changed:
        raise typer.Exit(1)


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
        fail(f"unknown figure {kind!r}; available: town, bev")
    if kind == "bev":
        from lbw.figures import save_png
        from lbw.figures_bev import bev_figure

        try:
            img = bev_figure(town, seed=seed, seconds=seconds)
        except ValueError as exc:  # TownFileError included
            fail(str(exc))
        err.print(f"wrote {save_png(img, out)}")
        return
    from lbw.figures import ROUTE_COLORS, draw_agents, draw_lights, draw_route, draw_town, save_png
    from lbw.sim.world import World
    from lbw.sim.world_types import DT, Traffic, WorldConfig

    traffic_kind = choice(Traffic, traffic, "traffic")
    try:
        world = World(WorldConfig(town=town, traffic=traffic_kind, seed=seed))
    except TownFileError as exc:
        fail(str(exc))
    for _ in range(int(seconds / DT)):
        world.step()
    img, cv = draw_town(world.town, px_per_m=3.0)
    try:
        from lbw.bench.suites import SuiteError, load_routes, route_for

        for k, spec in enumerate(load_routes(town, "nocrash")[:5]):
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
        fail(str(exc))
    try:
        if has_display() and not web:
            raise typer.Exit(open_native(file))
        err.print("preparing the web viewer (extracted once per rerun version)")
        server = RecordingServer({file.name: file.resolve()}, port=port)
    except ViewerError as exc:
        fail(str(exc))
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
