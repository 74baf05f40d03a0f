"""What every ``lbw`` command shares: the error console, ``--json`` output, progress bars, clear
errors for bad input, and reading dataset and suite arguments."""

from __future__ import annotations

import enum
import json
from pathlib import Path
from typing import Annotated, NoReturn, TypeVar

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from lbw.sim.town_spec import TownFileError

err = Console(stderr=True)

E = TypeVar("E", bound=enum.Enum)
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object as the last line.")]


def fail(message: str) -> NoReturn:
    err.print("[red]error:[/red] ", end="")
    err.print(message, markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(2)


def choice(kind: type[E], value: str, what: str) -> E:
    """``value`` as a member of the string enum ``kind``, or exit naming the choices."""
    try:
        return kind(value)
    except ValueError:
        names = [str(m.value) for m in kind]
        fail(f"unknown {what} {value!r}; choose {', '.join(names[:-1])} or {names[-1]}")


def emit(result: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k:>20}: {v}")


def progress_bar() -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err,
        transient=False,
    )


def suite_specs(suite: str, town: str | None, episodes: int | None) -> tuple[str, list]:
    """The town and the (first ``episodes``) episode specs of ``suite``, or a clear exit."""
    from lbw.bench.suites import SuiteError, get_suite, suite_episodes
    from lbw.sim.town import load_town

    try:
        s = get_suite(suite)
        town_name = town or s.default_town
        load_town(town_name)
        specs = suite_episodes(s, town_name)
    except (SuiteError, TownFileError) as exc:
        fail(str(exc))
    if episodes is not None:
        if episodes < 1:
            fail("--episodes must be >= 1")
        specs = specs[:episodes]
    return town_name, specs


def dataset_step(value: str):
    """The dataset a ``--data`` or ``--val`` value names (a folder, or the key of one under
    runs/datasets/): its collect step when it lies where that step stores it, else the folder
    itself. A ``DatasetError`` says why a folder is not a dataset."""
    from lbw.artifacts import runs_dir
    from lbw.data.store import read_meta
    from lbw.steps import CollectStep, DatasetFolder

    path = Path(value)
    if not path.exists() and (runs_dir() / "datasets" / value).exists():
        path = runs_dir() / "datasets" / value
    meta = read_meta(path)
    drive = meta.get("config", {}).get("drive", {})
    try:
        step = CollectStep(
            drive["town"], drive["minutes"], drive["seed"], drive["traffic"], drive.get("held_out", False)
        )
    except (KeyError, TypeError, ValueError):
        return DatasetFolder(str(path))
    if step.key() == meta.get("key") and step.path().resolve() == path.resolve():
        return step
    return DatasetFolder(str(path))
