"""The ``lbw`` command (DESIGN.md section 6). With ``--json`` the last printed line is one JSON
object; progress goes to stderr."""

from __future__ import annotations

import json
import sys
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from lbw.sim.town_spec import TownFileError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="LbW Lab: Learning by Watching on a 2D driving simulator.",
)
err = Console(stderr=True)

JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object as the last line.")]


def _fail(message: str) -> None:
    err.print("[red]error:[/red] ", end="")
    err.print(message, markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(2)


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

    try:
        traffic_v = Traffic(traffic)
        world = World(WorldConfig(town=town, traffic=traffic_v, seed=seed))
    except TownFileError as exc:
        _fail(str(exc))
    except ValueError:
        _fail(f"unknown traffic {traffic!r}; choose empty, regular or dense")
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


def _run_expert_episode(spec):  # top level: picklable for the process pool
    from lbw.bench.episode import run_episode

    return run_episode(spec).to_json()


@app.command("expert")
def expert(
    suite: Annotated[str, typer.Option(help="nc-empty | nc-regular | nc-dense | ob")],
    town: Annotated[str | None, typer.Option(help="Town (default: the suite's test town)")] = None,
    episodes: Annotated[int | None, typer.Option(help="Run only the first N episodes")] = None,
    workers: Annotated[int, typer.Option(help="Worker processes")] = 2,
    as_json: JsonOpt = False,
) -> None:
    """Run the expert autopilot as the ego over a suite's episodes."""
    from lbw.bench.suites import SuiteError, get_suite, suite_episodes

    try:
        s = get_suite(suite)
        town_name = town or s.default_town
        from lbw.sim.town import load_town

        load_town(town_name)
        specs = suite_episodes(s, town_name)
    except (SuiteError, TownFileError) as exc:
        _fail(str(exc))
    if episodes is not None:
        if episodes < 1:
            _fail("--episodes must be >= 1")
        specs = specs[:episodes]
    start = time.perf_counter()
    results = []
    with _progress() as bar, ProcessPoolExecutor(max_workers=max(1, workers)) as pool:
        task = bar.add_task(f"expert {suite} {town_name}", total=len(specs))
        for r in pool.map(_run_expert_episode, specs):
            results.append(r)
            bar.advance(task)
    n = len(results)
    outcomes = Counter(r["outcome"] for r in results)
    collisions: Counter[str] = Counter()
    for r in results:
        collisions.update(r["collisions"])
    _emit(
        {
            "suite": suite,
            "town": town_name,
            "episodes": n,
            "success_rate": round(outcomes["success"] / n, 4) if n else 0.0,
            "collisions": dict(collisions),
            "timeouts": outcomes["timeout"],
            "red_lights": sum(r["red_lights"] for r in results),
            "failures": [
                {"route": r["route"], "seed": r["traffic_seed"], "reason": r["reason"]}
                for r in results
                if r["outcome"] != "success"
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
    as_json: JsonOpt = False,
) -> None:
    """Drive the expert ego for M simulated minutes and store its ego and LbW samples in
    runs/datasets/<config hash>/ (reused when it exists)."""
    from lbw.data.collect import CollectConfig, collect
    from lbw.data.drive import DriveConfig
    from lbw.sim.town import load_town
    from lbw.sim.world import Traffic

    if not minutes > 0:
        _fail(f"--minutes must be > 0, got {minutes}")
    try:
        traffic_kind = Traffic(traffic)
    except ValueError:
        _fail(f"unknown traffic {traffic!r}; choose empty, regular or dense")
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
    _emit(result.summary(), as_json)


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

    try:
        world = World(WorldConfig(town=town, traffic=Traffic(traffic), seed=seed))
    except TownFileError as exc:
        _fail(str(exc))
    except ValueError:
        _fail(f"unknown traffic {traffic!r}; choose empty, regular or dense")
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


def main() -> None:  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(app())
