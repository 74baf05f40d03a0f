"""What the dashboard's browser tests (tests/web/test_dashboard*.py) run against: a database
seeded through the backend's own functions (``queue.enqueue``, ``crud.record_bench``) with known
success rates, the real service started as a subprocess (``serve``), and headless Chromium
(Debian's ``chromium`` driven by pip ``playwright``; never ``playwright install``).

Without chromium on PATH or pip playwright the browser tests fail with the install command
(``require_browser``); ``LBW_SKIP_BROWSER_TESTS=1`` skips them on purpose."""

from __future__ import annotations

import itertools
import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest

CHROMIUM_FLAGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
]
REPO = Path(__file__).resolve().parents[2]
SHOTS = os.environ.get("LBW_DASHBOARD_SHOTS")
VARIANTS = ("ego", "lbw", "lbw-early", "lbw-late")
TABLE1_SUITES = ("nc-regular", "nc-dense", "ob")
SEED_OFFSETS = (-4.0, 0.0, 4.0)
"""Success % of seeds 0, 1, 2 around a cell's mean: std = 4 sqrt(2/3) = 3.3."""
ORACLE_RATES = (0.96, 0.86, 1.0)


def _chromium() -> str | None:
    return next((p for n in ("chromium", "chromium-browser") if (p := shutil.which(n))), None)


SKIP_VARIABLE = "LBW_SKIP_BROWSER_TESTS"


def require_browser() -> None:
    """Without a browser the dashboard is untested: say so and fail (a non-zero exit), unless the
    person running the tests asked to go without them (tests/web/conftest.py calls this once,
    before any browser test's fixtures)."""
    if _chromium() is not None and sync_api is not None:
        return
    what = (
        "no chromium on PATH (Debian: sudo apt-get install -y chromium)"
        if _chromium() is None
        else "pip playwright is not installed (pip install -e '.[dev]')"
    )
    if os.environ.get(SKIP_VARIABLE) == "1":
        pytest.skip(f"{what}; skipped because {SKIP_VARIABLE}=1")
    pytest.fail(
        f"{what}: the dashboard's browser tests cannot run. Install it (.ci/run does), or set "
        f"{SKIP_VARIABLE}=1 to run the suite without them on purpose.",
        pytrace=False,
    )


try:
    from playwright import sync_api
except ImportError:  # require_browser() says what to install
    sync_api = None  # type: ignore[assignment]


# --- seeding through the backend ---------------------------------------------------------------


def cell_mean(variant: str, budget: float, suite: str) -> float:
    """The seeded mean success % of a Table 1 cell: the paper's number shifted by a few points."""
    from lbw.tables import PAPER_TABLE1

    paper = PAPER_TABLE1[variant][f"{budget:g}"][suite][0]
    shift = (VARIANTS.index(variant) * 3 + TABLE1_SUITES.index(suite) * 5 + int(budget)) % 4 * 2 - 2
    return float(min(96, max(4, paper + shift)))


EPISODES = 50
COLLISION = {
    "t": 14.2,
    "type": "collision_vehicle",
    "counterpart": 7,
    "other_kind": "vehicle",
    "other_speed": 0.0,
    "other_pose": [3.1, 2.4, 3.12],
    "ego_speed": 4.6,
    "ego_lateral_deviation": 1.35,
}
"""The diagnostics of Ego 10 min seed 0's first failed NC-R episode (the episode cards show them)."""


def episodes_of(suite: str, rate: float, diagnostics: bool = False) -> list[dict]:
    """50 episodes, the first ``rate`` of them succeeding: the same ids in every run of a suite, so
    cells get CIs and comparisons pair up."""
    wins = round(rate * EPISODES)
    out = []
    for k in range(EPISODES):
        ep = {"episode": f"{suite}-Town02-r{k // 2:02d}-s{k % 2}", "route": k // 2, "traffic_seed": k % 2}
        ep["outcome"] = "success" if k < wins else "collision"
        if diagnostics and k == wins:
            ep |= {"collision_events": [COLLISION], "turn_deviation": {"left": [0.42], "right": [0.3]}}
            ep["reason"] = "collision_vehicle with #7 at t=14.2 s: hit vehicle #7 at 4.6 m/s"
        out.append(ep)
    return out


def _bench(session, tags: dict, rate: float, episodes: list[dict] | None = None, **result) -> None:
    from backend import crud, queue
    from backend.models import JobKind, JobStatus

    if episodes is None:
        diagnostics = tags.get("variant") == "ego" and tags.get("budget") == 10.0 and tags.get("seed") == 0
        episodes = episodes_of(tags["suite"], rate, diagnostics and tags["suite"] == "nc-regular")

    key = f"seed-{json.dumps(tags, sort_keys=True)}"
    what = [tags["variant"], f"{tags['budget']:g} min" if tags.get("budget") else None]
    what += [f"s{tags['seed']}" if tags.get("seed") is not None else None, tags["suite"], tags["table"]]
    label = "bench " + " ".join(str(w) for w in what if w is not None)
    job = queue.enqueue(session, kind=JobKind.BENCH, key=key, label=label, params={}, tags=tags)
    job.status, job.progress = JobStatus.SUCCEEDED, 1.0
    out = {
        "success_rate": rate,
        "collision_rate": round(1 - rate, 4) / 2,
        "timeout_rate": round(1 - rate, 4) / 2,
        "route_completion": min(1.0, rate + 0.2),
        "episodes": 50,
        **result,
    }
    out["episode_results"], out["episodes"] = episodes, len(episodes)
    crud.record_bench(session, job, out)


def seed_tables(session) -> None:
    """Table 1 (4 variants x 3 budgets x 3 seeds x 3 suites), the expert and the oracle, Table 2
    and Table 3, each run with 50 episodes."""
    for v, b, s in itertools.product(VARIANTS, (60.0, 30.0, 10.0), TABLE1_SUITES):
        for seed, off in enumerate(SEED_OFFSETS):
            rate = (cell_mean(v, b, s) + off) / 100
            tags = {"variant": v, "budget": b, "seed": seed, "suite": s, "refurbish": None, "wp_noise": 0.0}
            _bench(session, {**tags, "table": "table1"}, rate)
    for s, rate in zip(TABLE1_SUITES, (0.98, 0.9, 1.0), strict=True):
        _bench(session, {"variant": "expert", "suite": s, "table": "expert"}, rate)
    for s, rate in zip(TABLE1_SUITES, ORACLE_RATES, strict=True):
        _bench(session, {"variant": "oracle", "suite": s, "table": "oracle"}, rate)
    for v, s in itertools.product(VARIANTS, ("t3-nc-regular", "t3-nc-dense", "t3-ob")):
        for seed in range(3):
            tags = {
                "variant": v,
                "budget": 60.0,
                "seed": seed,
                "suite": s,
                "refurbish": None,
                "wp_noise": 0.0,
            }
            _bench(session, {**tags, "table": "table2"}, (30 + 10 * VARIANTS.index(v) + 4 * seed) / 100)
    for beta, s in itertools.product((None, 0.5), TABLE1_SUITES):
        for seed in range(3):
            tags = {"variant": "lbw-late", "budget": 60.0, "seed": seed, "suite": s, "refurbish": beta}
            _bench(
                session,
                {**tags, "wp_noise": 1.0, "table": "table3"},
                (50 + (20 if beta else 0) + 2 * seed) / 100,
            )


@dataclass(frozen=True)
class Seeded:
    runs: Path
    url: str
    recorded_episodes: int


def record_real_run(runs: Path) -> dict:
    """One real benchmark run of the expert on nc-empty, two episodes cut to 5 s, recorded."""
    from lbw.bench.runner import BenchConfig, bench

    env = os.environ.get("LBW_RUNS_DIR")
    os.environ["LBW_RUNS_DIR"] = str(runs)
    try:
        result = bench(
            BenchConfig(model="expert", suite="nc-empty", episodes=2, max_seconds=5.0), record=True
        )
    finally:
        if env is None:
            os.environ.pop("LBW_RUNS_DIR")
        else:
            os.environ["LBW_RUNS_DIR"] = env
    assert all(e.recording and Path(e.recording).is_file() for e in result.episodes)
    return {**result.summary(), "episode_results": [e.to_json() for e in result.episodes]}


def seed_database(url: str, runs: Path, recorded: dict | None) -> None:
    from backend.db import init_db, make_engine, write_session

    engine = make_engine(url)
    init_db(engine)
    with write_session(engine) as session:
        seed_tables(session)
        if recorded is not None:
            tags = {"variant": "expert", "suite": "nc-empty", "table": "expert"}
            _bench(session, tags, recorded["success_rate"], recorded["episode_results"], **_numbers(recorded))
    engine.dispose()


def _numbers(result: dict) -> dict:
    keys = ("collision_rate", "timeout_rate", "route_completion", "km_driven", "wall_s", "path", "model")
    return {k: result[k] for k in keys if k in result}


# --- the service and the browser ---------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def serve(runs: Path, db_url: str, workers: int, token: str | None = None) -> Iterator[str]:
    """The service (API, workers, dashboard) as ``lbw serve`` runs it, on a free loopback port
    (with ``token``: as ``LBW_API_TOKEN``)."""
    port = _free_port()
    env = {
        **os.environ,
        "PYTHONPATH": str(REPO),
        "LBW_RUNS_DIR": str(runs),
        "LBW_DATABASE_URL": db_url,
        "LBW_WORKERS": str(workers),
        "LBW_HEARTBEAT_S": "0.5",
        "LBW_STALE_AFTER_S": "30",
    }
    env.pop("LBW_API_TOKEN", None)
    if token is not None:
        env["LBW_API_TOKEN"] = token
    cmd = [sys.executable, "-m", "uvicorn", "--factory", "backend.main:create_app"]
    cmd += ["--host", "127.0.0.1", "--port", str(port), "--log-level", "warning"]
    log = open(runs / "service.log", "w")  # noqa: SIM115 (closed below)
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                with urllib.request.urlopen(f"{url}/api/health", timeout=2):
                    break
            except OSError as exc:
                if proc.poll() is not None or time.monotonic() > deadline:
                    tail = (runs / "service.log").read_text()[-2000:]
                    raise RuntimeError(f"the service did not start: {tail}") from exc
                time.sleep(0.3)
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


@dataclass
class Console:
    """Console errors of the dashboard, apart from the viewer's own (a separate WebAssembly app)."""

    dashboard: list[str]
    viewer: list[str]

    def on(self, msg) -> None:  # msg: playwright ConsoleMessage
        if msg.type != "error":
            return
        where = (msg.location or {}).get("url", "")
        (self.viewer if "/api/viewer/" in where or ".rrd" in where else self.dashboard).append(
            f"{msg.text} ({where})"
        )


@contextmanager
def browser_page(width: int = 1440, height: int = 900) -> Iterator[tuple[object, Console]]:
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=_chromium(), args=CHROMIUM_FLAGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": width, "height": height})
            console = Console([], [])
            page.on("console", console.on)
            page.on("pageerror", lambda e: console.dashboard.append(f"uncaught: {e}"))
            yield page, console
        finally:
            browser.close()


def shot(page, name: str, **kwargs) -> None:
    if SHOTS:
        Path(SHOTS).mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(Path(SHOTS) / name), **kwargs)


# --- the registry: datasets and models (tests/web/test_dashboard_registry.py) ---------------------

REGISTRY_DATASETS = {
    # name: drive params, (ego, lbw) samples, estimation quality changes, a drive recording
    "d10": ({"town": "Town01", "minutes": 10.0, "seed": 0, "traffic": "dense"}, (6000, 15000), {}, True),
    "d1": (
        {"town": "Town01", "minutes": 1.0, "seed": 0, "traffic": "dense"},
        (600, 1400),
        {"speed_mae": 0.34},
        False,
    ),
    "val": (
        {"town": "Town01", "minutes": 5.0, "seed": 100, "traffic": "dense", "held_out": True},
        (3000, 7600),
        {"command_accuracy": 0.9},
        False,
    ),
}
REGISTRY_MODELS = {
    # name: variant, data, seed, refurbish, wp_noise, epochs, curve start, curve floor, bench success rates
    "ego10": (
        "ego",
        "d10",
        0,
        None,
        0.0,
        6,
        2.6,
        0.55,
        {"nc-regular": 0.4, "nc-dense": 0.22, "nc-empty": 0.8},
    ),
    "late10": (
        "lbw-late",
        "d10",
        0,
        None,
        0.0,
        6,
        2.4,
        0.35,
        {"nc-regular": 0.58, "nc-dense": 0.4, "ob": 0.5},
    ),
    "lbw10r": ("lbw", "d10", 1, 0.5, 1.0, 4, 2.8, 0.6, {"nc-regular": 0.5}),
    "ego1": ("ego", "d1", 0, None, 0.0, 8, 3.0, 1.1, {"nc-regular": 0.1}),
    "lbw1": ("lbw", "d1", 0, None, 0.0, 8, 2.9, 0.9, {}),
    "early10": ("lbw-early", "d10", 2, None, 0.0, 6, 2.5, 0.4, {}),  # its meta.json is gone: meta_error
}
"""Six models of three datasets, each trained as the pipeline's steps are (a collect and a train
job of one ablation, recorded by ``crud.record_artifact``), with curves of different shapes."""


def _registry_curve(epochs: int, start: float, floor: float, steps_per_epoch: int = 24) -> dict:
    """A training loss falling from ``start`` to about ``floor`` (one point per 10 steps) and the
    epoch history of it, with a validation L1 a little above the training one."""
    import math

    steps = epochs * steps_per_epoch
    wobble = [0.0, 0.04, -0.03, 0.02, -0.01]
    loss = [
        round(floor + (start - floor) * math.exp(-k / (steps / 40)) + wobble[k % 5], 4)
        for k in range(steps // 10)
    ]
    history = []
    for e in range(epochs):
        train = floor + (start - floor) * math.exp(-(e + 0.5) * steps_per_epoch / (steps / 4))
        history.append({"epoch": e + 1, "train_l1": round(train, 4), "val_l1": round(train * 1.15 + 0.05, 4)})
    return {"loss_curve": loss, "history": history, "steps": steps, "samples_per_epoch": 64 * steps_per_epoch}


def seed_registry(session, runs: Path) -> dict[str, dict]:
    """The datasets and models of :data:`REGISTRY_DATASETS` and :data:`REGISTRY_MODELS` under
    ``runs`` (their ``meta.json`` files written as the pipeline writes them), one ablation's
    steps, and the models' bench results (naming the model's folder, as bench steps do).
    Returns each one's key and job id by name."""
    from backend import crud, queue
    from backend.models import Ablation, JobKind, JobStatus
    from backend.synthetic import dataset_meta, model_meta, write_meta

    parent = queue.enqueue(session, kind=JobKind.ABLATION, label="registry ablation", params={})
    ablation = Ablation(name="registry", spec={}, job_id=parent.id)
    session.add(ablation)
    session.flush()
    parent.ablation_id, parent.status, parent.progress = ablation.id, JobStatus.SUCCEEDED, 1.0
    out: dict[str, dict] = {}

    def finish(kind, key: str, label: str, params: dict, result: dict, deps: list[int] = ()) -> int:
        job = queue.enqueue(
            session, kind=kind, key=key, label=label, params=params, deps=list(deps), ablation_id=ablation.id
        )
        job.status, job.progress, job.message, job.result = JobStatus.SUCCEEDED, 1.0, "done", result
        session.flush()
        crud.record_artifact(session, job, result)
        return int(job.id)

    for name, (drive, (ego, lbw), estimation, recorded) in REGISTRY_DATASETS.items():
        key = f"registry-{name}"
        meta = dataset_meta(key, drive["town"], drive["minutes"], drive["seed"], ego=ego, lbw=lbw)
        meta["config"]["drive"] = dict(drive)
        meta["config"]["samples"] = {"horizon_s": 2.0, "waypoints": 5, "min_track_s": 1.5}
        meta["estimation"] |= estimation
        folder = write_meta(runs / "datasets" / key, meta)
        if recorded:  # a stand-in for lbw collect --record's drive.rrd (only its link is tested)
            (folder / "drive.rrd").write_bytes(b"RRF2stand-in")
        result = {
            "dataset": str(folder),
            "ego_samples": ego,
            "lbw_samples": lbw,
            "wall_s": 4.76 * drive["minutes"],
            "bytes": meta["data_bytes"],
        }
        label = f"collect {drive['town']} {drive['minutes']:g} min"
        out[name] = {"key": key, "job": finish(JobKind.COLLECT, key, label, drive, result), "params": drive}
    for name, (variant, data, seed, beta, noise, epochs, start, floor, rates) in REGISTRY_MODELS.items():
        key = f"registry-{name}"
        d, val = out[data], out["val"]
        meta = model_meta(key, d["key"], variant, seed, d["params"]["minutes"], epochs, val["key"])
        meta |= _registry_curve(epochs, start, floor)
        meta["config"] |= {
            "sample_budget": epochs * meta["samples_per_epoch"] - 100,  # rounded up to whole epochs
            "refurbish": beta,
            "wp_noise": noise,
            "lr": 1e-3 if variant == "ego" else 5e-4,
            "batch_size": 64,
            "augment": {"shift_m": 1.0, "rotate_deg": 5.0 if seed else 0.0},
        }
        meta["val"]["l1"] = meta["history"][-1]["val_l1"]
        refurbished = {"beta": beta, "ego_model": "registry-ego10", "mean_label_change_m": 0.31}
        meta["refurbish"] = refurbished if beta else None
        folder = write_meta(runs / "models" / key, meta)
        params = {
            "variant": variant,
            "seed": seed,
            "data": d["params"],
            "validate": val["params"],
            "refurbish": beta,
            "wp_noise": noise,
        }
        result = {
            "path": str(folder),
            "model": str(folder / "model.pt"),
            "variant": variant,
            "train_samples": meta["train_samples"],
            "epochs": epochs,
            "samples_per_s": meta["samples_per_s"],
            "wall_s": meta["wall_s"],
            "val_l1": meta["val"]["l1"],
            "samples_trained": epochs * meta["samples_per_epoch"],
            "samples_requested": meta["config"]["sample_budget"],
        }
        label = f"train {variant} {d['params']['minutes']:g} min seed {seed}"
        job = finish(JobKind.TRAIN, key, label, params, result, [d["job"], val["job"]])
        out[name] = {"key": key, "job": job, "folder": folder}
        for suite, rate in rates.items():
            tags = {
                "variant": variant,
                "budget": d["params"]["minutes"],
                "seed": seed,
                "suite": suite,
                "refurbish": beta,
                "wp_noise": noise,
                "table": "table3" if beta else "table1",
            }
            _bench(session, tags, rate, model=str(folder))
    (out["early10"]["folder"] / "meta.json").unlink()
    return out


def seed_registry_database(url: str, runs: Path) -> dict[str, dict]:
    """A database of :func:`seed_registry`'s datasets and models and Table 1's results."""
    from backend.db import init_db, make_engine, write_session

    engine = make_engine(url)
    init_db(engine)
    with write_session(engine) as session:
        seeded = seed_registry(session, runs)
    engine.dispose()
    return seeded
