"""The dashboard in headless Chromium (Debian's ``chromium`` driven by pip ``playwright``; never
``playwright install``), against the real service started as a subprocess on a seeded database.

The database is seeded through the backend's own functions (``queue.enqueue``, ``crud.record_bench``)
with known success rates, plus one real recorded benchmark run (the expert on ``nc-empty``, cut
short) whose episodes open in the Rerun web viewer. The flow test then launches a tiny ablation
from the form and watches its jobs run on two real workers.

``LBW_DASHBOARD_SHOTS=docs/figures pytest -m browser tests/test_dashboard.py`` also writes the
screenshots of docs/dashboard.md.
"""

from __future__ import annotations

import itertools
import json
import os
import shutil
import socket
import statistics
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.browser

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


if _chromium() is None:
    pytest.skip(
        "no chromium on PATH (Debian: apt-get install -y chromium; .ci/run does)", allow_module_level=True
    )
sync_api = pytest.importorskip("playwright.sync_api", reason="pip playwright is not installed")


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
def serve(runs: Path, db_url: str, workers: int) -> Iterator[str]:
    """The service (API, workers, dashboard) as ``lbw serve`` runs it, on a free loopback port."""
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


# --- the tests ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def seeded(tmp_path_factory) -> Iterator[Seeded]:
    runs = tmp_path_factory.mktemp("dashboard-runs")
    recorded = record_real_run(runs)
    url = f"sqlite:///{runs / 'lbw.db'}"
    seed_database(url, runs, recorded)
    yield Seeded(runs, url, len(recorded["episode_results"]))


def n_of_ego_10_nc_r(n: str) -> str:
    """A page function: Ego 10 min NC-R shows n seeds (the seed filter refetches the cells)."""
    return (
        "() => [...document.querySelectorAll('#table1 tr[data-variant=\"ego\"] td.cell button')]"
        f".some(b => b.dataset.n === '{n}')"
    )


def _cell(page, variant: str, budget: float | None, suite: str):
    """The button of one Table 1 cell (``budget`` None: the expert row's first budget group)."""
    row = page.locator(f'#table1 tr[data-variant="{variant}"]')
    heads = page.locator("#table1 thead tr").nth(1).locator("th")
    budgets = [
        float(t.split()[0])
        for t in page.locator("#table1 thead tr").first.locator("th.group").all_inner_texts()
    ]
    suites = [t.get_attribute("title") for t in heads.all()]
    n = len(budgets and suites) and len(suites) // len(budgets)
    col = (budgets.index(budget) if budget is not None else 0) * n + suites[:n].index(suite)
    return row.locator("td.cell").nth(col).locator("button")


def test_dashboard_results_launch_jobs_and_viewer(seeded: Seeded) -> None:
    with serve(seeded.runs, seeded.url, workers=2) as url, browser_page() as (page, console):
        # --- results: the seeded means and stds, the paper toggle, filters that persist
        page.goto(f"{url}/#/results")
        page.wait_for_selector("#table1 td.cell button")
        page.evaluate("localStorage.clear()")
        page.reload()
        page.wait_for_selector("#table1 td.cell button")
        for v, b, s in [("ego", 10.0, "nc-regular"), ("lbw-late", 60.0, "ob"), ("lbw", 30.0, "nc-dense")]:
            mean = cell_mean(v, b, s)
            pct = [mean + o for o in SEED_OFFSETS]
            std = round(statistics.pstdev(pct), 1)
            button = _cell(page, v, b, s)
            assert button.get_attribute("data-mean") == f"{mean:g}" and button.get_attribute("data-n") == "3"
            text = button.inner_text()
            assert f"{mean:.1f}" in text and f"± {std:.1f}" in text and "n=3" in text, text
            lo, hi = float(button.get_attribute("data-ci-lo")), float(button.get_attribute("data-ci-hi"))
            assert lo < mean < hi and f"[{round(lo)}, {round(hi)}]" in text, text  # the 95 % CI
        expert = _cell(page, "expert", None, "nc-regular")
        assert expert.get_attribute("data-mean") == "98"
        assert _cell(page, "oracle", None, "nc-dense").get_attribute("data-mean") == "86"  # the oracle row
        # the paired comparisons under Table 1: 3 LbW variants vs Ego + late vs early, per budget and suite
        comparisons = page.locator("#comparisons tbody tr")
        assert comparisons.count() == 4 * 3 * 3
        late = page.locator('#comparisons tr[data-a="lbw-late"][data-b="ego"][data-suite="nc-regular"]').first
        assert late.get_attribute("data-excludes-zero") in ("true", "false") and "[" in late.inner_text()
        assert page.locator("#table1 .paper").count() == 0
        page.check("#toggle-paper")
        assert "paper 24 ± 1" in _cell(page, "ego", 10.0, "nc-regular").locator("..").inner_text()
        # the screenshot without the recorded expert's NC-E column (its episodes are cut to 5 s)
        page.locator('[data-filter="suite"] input[value=\'"nc-empty"\']').uncheck()
        assert page.locator("#table1 thead tr").nth(1).locator("th").count() == 9
        shot(page, "dashboard_results.png", full_page=True)
        page.locator('[data-filter="seed"] input[value="2"]').uncheck()  # asks the API without seed 2
        page.wait_for_function(n_of_ego_10_nc_r("2"))
        ego = _cell(page, "ego", 10.0, "nc-regular")
        m = cell_mean("ego", 10.0, "nc-regular")
        assert ego.get_attribute("data-mean") == f"{m - 2:g}" and ego.get_attribute("data-n") == "2"
        page.reload()
        page.wait_for_selector("#table1 td.cell button")
        assert not page.locator('[data-filter="seed"] input[value="2"]').is_checked()  # kept in localStorage
        assert page.is_checked("#toggle-paper")
        page.wait_for_function(n_of_ego_10_nc_r("2"))
        page.get_by_role("button", name="Reset filters").click()
        page.wait_for_function(n_of_ego_10_nc_r("3"))
        assert _cell(page, "ego", 10.0, "nc-regular").get_attribute("data-n") == "3"
        # sorting by a column, the individual runs one click away, the other tables
        _cell(page, "ego", 10.0, "nc-regular").click()
        runs = page.locator("#cell-detail table tbody tr")
        assert runs.count() == 3 and f"{m - 4:.1f}" in runs.first.inner_text()
        page.locator("#table1 thead tr").nth(1).locator("button.sort").nth(2).click()  # 60 min OB, desc
        assert page.locator("#table1 tbody tr").first.get_attribute("data-variant") == "lbw-late"
        page.click('[data-tab="table2"]')
        assert page.locator("#table2 tbody tr").count() == 4
        page.click('[data-tab="table3"]')
        assert page.locator("#table3 tbody tr").count() == 2
        page.click('[data-tab="runs"]')
        assert page.locator("#runs-table tbody tr").count() == 4 * 3 * 3 * 3 + 3 + 3 + 1 + 36 + 18
        page.click('[data-tab="table1"]')

        # --- the plot: one SVG per suite, one line per variant with error bars
        page.goto(f"{url}/#/plot")
        page.wait_for_selector("svg.budget-plot")
        assert page.locator("svg.budget-plot").count() == 3
        nc_r = page.locator('svg[data-suite="nc-regular"]')
        assert nc_r.locator("g.series").count() == 4 and nc_r.locator("line.errorbar").count() == 12
        point = nc_r.locator('g[data-variant="ego"] circle[data-budget="10"]')
        assert point.get_attribute("data-mean") == f"{cell_mean('ego', 10.0, 'nc-regular'):g}"
        bar = nc_r.locator('g[data-variant="ego"] line.errorbar').first  # error bars are the 95 % CI
        assert float(bar.get_attribute("data-lo")) == float(point.get_attribute("data-ci-lo"))
        assert (
            nc_r.locator("line.reference.expert").count() == 1
            and nc_r.locator("line.reference.oracle").count() == 1
        )
        shot(page, "dashboard_plot.png", full_page=True)

        # --- launch: the page's own check, the API's 422 naming the field, then a tiny ablation
        page.goto(f"{url}/#/launch")
        page.wait_for_selector("#launch-form")
        assert page.is_checked("#f-oracle") and page.is_checked("#f-expert")
        page.fill("#f-budgets", "-1")
        page.click("#launch-submit")
        assert "budgets" in page.inner_text("#launch-error")
        assert "positive" in page.inner_text("#budgets-err")
        assert page.get_attribute("#f-budgets", "aria-invalid") == "true"
        page.click("text=Edit the spec as JSON")
        page.fill("#launch-json", json.dumps({"variants": ["teleport"], "budgets": [1]}))
        page.click("#launch-json-submit")
        page.wait_for_selector("#launch-error")
        assert "spec.variants.0" in page.inner_text("#launch-error")
        page.click("#launch-tiny")
        page.fill("#f-name", "tiny from the browser")
        page.click("#launch-submit")
        page.wait_for_url("**/#/jobs?ablation=*")
        page.wait_for_selector("#jobs-table tbody tr")
        labels = page.locator("#jobs-table tbody tr").all_inner_texts()
        assert len(labels) == 6 and any("collect Town01 0.1 min" in t for t in labels), labels  # + oracle
        card = page.locator("article.ablation").first
        assert "tiny from the browser" in card.inner_text()
        # its jobs run on the service's workers: a step succeeds and the ablation's progress moves
        page.wait_for_selector('#jobs-table tr[data-status="succeeded"]', timeout=300_000)
        page.wait_for_function(
            "() => +document.querySelector('article.ablation [role=progressbar]')"
            ".getAttribute('aria-valuenow') > 0",
            timeout=60_000,
        )
        page.locator('#jobs-table tr[data-status="succeeded"] button.link').first.click()
        shot(page, "dashboard_jobs.png", full_page=True)
        page.wait_for_function(
            "() => /succeeded|finished|claimed/.test(document.querySelector('#job-log')?.textContent)"
        )
        # cancel what is left of it (two clicks: the button asks once)
        cancel = card.locator("button[data-cancel]")
        if cancel.count():
            cancel.click()
            cancel.click()
            page.wait_for_function(
                "() => /failed|cancelled|succeeded/"
                ".test(document.querySelector('article.ablation .badge')?.textContent)",
                timeout=120_000,
            )

        # --- an episode card's failure reason with its collision diagnostics
        page.goto(f"{url}/#/results?tab=table1")
        page.wait_for_selector("#table1 td.cell button")
        ego_runs = _cell(page, "ego", 10.0, "nc-regular").get_attribute("data-runs")
        page.goto(f"{url}/#/episodes?results={ego_runs}")
        page.wait_for_selector("article.episode")
        hit = page.locator("article.episode ul.collisions li").first
        assert hit.get_attribute("data-kind") == "vehicle"
        text = hit.inner_text()
        assert (
            "vehicle #7" in text and "3.1 m ahead" in text and "2.4 m left" in text and "1.35 m left" in text
        ), text
        assert "turns: left max 0.42 m" in page.locator("article.episode .turns").first.inner_text()

        # --- episodes of a cell, with thumbnails, then one in the Rerun web viewer
        page.goto(f"{url}/#/results?tab=table1")
        page.wait_for_selector("#table1 td.cell button")
        _cell(page, "expert", None, "nc-empty").click()
        page.click("#cell-episodes")
        page.wait_for_selector("article.episode")
        # the seeded recorded run, and the tiny ablation's expert run when it finished (its first
        # episodes recorded too: AblationSpec.record_episodes)
        cards = page.locator("article.episode:has(a[download])")
        assert seeded.recorded_episodes <= cards.count() <= seeded.recorded_episodes + 1
        page.wait_for_function(
            "() => [...document.querySelectorAll('article.episode img')]"
            ".every(i => i.complete && i.naturalWidth > 0)",
            timeout=60_000,
        )
        first = cards.first
        assert "lbw view" in first.inner_text() and ".rrd" in first.inner_text()
        href = first.locator("a[download]").get_attribute("href")
        assert href.startswith("/api/artifacts/") and href.endswith(".rrd")
        with urllib.request.urlopen(url + href) as r:
            assert r.read(4) == b"RRF2" or r.status == 200
        first.get_by_role("link", name="Open in viewer").click()
        page.wait_for_selector("#viewer")
        src = page.get_attribute("#viewer", "src")
        assert src.startswith("/api/viewer/?url=") and "api%2Fartifacts" in src
        page.goto(page.url + "&renderer=webgl")
        page.wait_for_selector("#viewer")
        frame = page.frame_locator("#viewer")
        frame.locator("canvas").first.wait_for(timeout=120_000)
        time.sleep(25)  # the wasm compiles, then the recording streams in
        png = seeded.runs / "viewer.png"
        page.screenshot(path=str(png))
        shot(page, "dashboard_viewer.png")
        _assert_map_on_screen(png, page.locator("#viewer").bounding_box())
        assert not console.dashboard or all(_expected(e) for e in console.dashboard), console.dashboard
        if console.viewer:
            print("viewer console errors:", *console.viewer[:5], sep="\n  ")


def _expected(error: str) -> bool:
    """The one error the flow provokes on purpose: the API's 422 for the bad JSON spec."""
    return "status of 422" in error and "/api/ablations" in error


def _assert_map_on_screen(png: Path, box: dict) -> None:
    """The viewer drew the recording: the town map's road grey fills part of the frame."""
    import cv2

    from lbw.figures import COLORS

    img = cv2.imread(str(png))  # BGR, as COLORS
    x, y, w, h = (int(box[k]) for k in ("x", "y", "width", "height"))
    region = img[y : y + h, x : x + w].astype(int)
    road = int((np.abs(region - np.array(COLORS["road"])).sum(-1) <= 12).sum())
    assert road > 2000, f"only {road} road pixels in the viewer: did the recording load?"


def test_dashboard_with_1000_results_and_500_jobs(tmp_path) -> None:
    """Load time of the Results page (Table 1 drawn) and the Jobs page (the job list drawn)."""
    runs = tmp_path / "runs"
    runs.mkdir()
    url_db = f"sqlite:///{runs / 'lbw.db'}"
    with serve(runs, url_db, workers=0) as url, browser_page() as (page, console):
        # an empty database: each page says so and points to Launch
        for hash_, text in [
            ("#/results", "No results yet"),
            ("#/plot", "Nothing to plot yet"),
            ("#/jobs", "No jobs yet"),
        ]:
            page.goto(f"{url}/{hash_}")
            page.wait_for_selector(f".empty >> text={text}")
            assert page.locator('.empty a[href="#/launch"]').count() == 1
        from backend.synthetic import seed_scale

        seed_scale(url_db)
        timings = {}
        for name, hash_, ready in [
            ("results", "#/results", "#table1 td.cell button"),
            ("all runs", "#/results?tab=runs", "#runs-table tbody tr"),
            ("jobs", "#/jobs", "#jobs-table tbody tr"),
            ("plot", "#/plot", "svg.budget-plot"),
        ]:
            page.goto("about:blank")
            t0 = time.perf_counter()
            page.goto(f"{url}/{hash_}")
            page.wait_for_selector(ready, timeout=60_000)
            timings[name] = time.perf_counter() - t0
        assert page.locator("svg.budget-plot").count() == 4
        page.goto(f"{url}/#/results?tab=runs")
        page.wait_for_selector("#runs-table tbody tr")
        assert page.locator("#runs-table tbody tr").count() == 1000
        page.goto(f"{url}/#/jobs")
        page.wait_for_selector("#jobs-table tbody tr")
        assert "500 jobs" in page.inner_text(".pager")
        assert page.locator("#jobs-table tbody tr").count() == 100
        print("dashboard load times [s]:", json.dumps({k: round(v, 2) for k, v in timings.items()}))
        assert max(timings.values()) < 10.0, timings
        assert not console.dashboard, console.dashboard
        # the API down: the banner says so, and goes once it answers again
        page.route("**/api/**", lambda route: route.abort())
        page.goto(f"{url}/#/results")
        page.wait_for_selector("#banner:not([hidden])")
        assert "Cannot reach the API" in page.inner_text("#banner")
        assert (
            "could not" in page.inner_text("main").lower()
            or "cannot reach" in page.inner_text("main").lower()
        )
        page.unroute("**/api/**")
        page.wait_for_selector("#banner[hidden]", state="attached", timeout=15_000)
