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
