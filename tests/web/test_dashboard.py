"""The dashboard in headless Chromium against the real service started as a subprocess on a
seeded database (tests/web/dashboard_service.py).

The database is seeded through the backend's own functions (``queue.enqueue``, ``crud.record_bench``)
with known success rates, plus one real recorded benchmark run (the expert on ``nc-empty``, cut
short) whose episodes open in the Rerun web viewer. The flow test then launches a tiny ablation
from the form and watches its jobs run on two real workers.

``LBW_DASHBOARD_SHOTS=docs/figures pytest -m browser tests/web/test_dashboard.py`` also writes the
screenshots of docs/dashboard.md.
"""

from __future__ import annotations

import json
import re
import statistics
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np
import pytest
from dashboard_service import (
    SEED_OFFSETS,
    Seeded,
    browser_page,
    cell_mean,
    record_real_run,
    seed_database,
    serve,
    shot,
)

pytestmark = pytest.mark.browser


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


# its waits (the tiny ablation's steps, the viewer's start) are sized for a busy machine, and
# together they outlast the suite's 600 s per test there
@pytest.mark.timeout(1200)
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
        # the paired comparisons under Table 1: 3 LbW variants vs Ego + late vs early, per budget and
        # suite, and each LbW variant on 30 and 10 minutes vs Ego on 60 (the data-efficiency pairs)
        comparisons = page.locator("#comparisons tbody tr")
        assert comparisons.count() == 4 * 3 * 3 + 3 * 2 * 3
        budgets = page.locator('#comparisons tr[data-a="lbw-late"][data-b="ego"][data-suite="ob"] td')
        assert "10 min vs 60 min" in budgets.all_inner_texts(), budgets.all_inner_texts()
        late = page.locator('#comparisons tr[data-a="lbw-late"][data-b="ego"][data-suite="nc-regular"]').first
        assert late.get_attribute("data-excludes-zero") in ("true", "false") and "[" in late.inner_text()
        assert page.locator("#table1 .paper").count() == 0
        page.check("#toggle-paper")
        assert "paper 24 ± 1" in _cell(page, "ego", 10.0, "nc-regular").locator("..").inner_text()
        # a cell the paper has no number for says so: the NC-E column, the reference rows, Table 3
        columns = page.locator("#table1 thead tr").nth(1).locator("th").count()  # 3 budgets x 4 suites
        scope = "NC-R, NC-D and OB at 10, 30 and 60 min"
        for row, n, why in [("ego", 3, scope), ("expert", columns, "Expert")]:
            none = page.locator(f'#table1 tr[data-variant="{row}"] td.cell .paper.none')
            assert none.count() == n and none.first.inner_text() == "paper —", row
            assert why in none.first.get_attribute("title"), none.first.get_attribute("title")
        assert page.locator('#table1 tr[data-variant="ego"] td.cell .paper:not(.none)').count() == 9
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
        paper = page.locator("#table3 td.cell .paper")  # the toggle is still on: the paper's Table 3
        assert paper.count() == 2 * 3 and page.locator("#table3 td.cell .paper.none").count() == 0
        assert "paper 64 ± 0" in page.locator("#table3 tbody tr").first.inner_text()  # noisy, NC-R
        page.click('[data-tab="runs"]')
        assert page.locator("#runs-table tbody tr").count() == 4 * 3 * 3 * 3 + 3 + 3 + 1 + 36 + 18
        with page.expect_download() as runs_csv:  # what the tab shows, as CSV
            page.click("#results-csv")
        assert runs_csv.value.suggested_filename == "lbw-results-runs.csv"
        lines = Path(runs_csv.value.path()).read_text().strip().splitlines()
        assert len(lines) == 1 + 4 * 3 * 3 * 3 + 3 + 3 + 1 + 36 + 18 and "success_rate" in lines[0]
        page.click('[data-tab="table1"]')
        with page.expect_download() as cells_json:
            page.click("#results-json")
        exported = json.loads(Path(cells_json.value.path()).read_text())
        assert {c["table"] for c in exported["cells"]} == {"table1"} and exported["comparisons"]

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
        outside: list[str] = []  # the viewer talks to our origin only (no telemetry, no release check)
        page.on("request", lambda r: None if _ours(r.url) else outside.append(r.url))
        first.get_by_role("link", name="Open in viewer").click()
        page.wait_for_selector("#viewer")
        src = page.get_attribute("#viewer", "src")
        assert src.startswith("/api/viewer/?url=") and "api%2Fartifacts" in src
        page.goto(page.url + "&renderer=webgl")
        page.wait_for_selector("#viewer")
        # the viewer says when it has started (its wasm compiles first: minutes on a busy machine),
        # then the recording streams in until the town map is on screen
        page.wait_for_selector('#viewer[data-viewer="ready"]', state="attached", timeout=300_000)
        png = seeded.runs / "viewer.png"
        _wait_for_map(page, png, timeout=180)
        shot(page, "dashboard_viewer.png")
        assert not outside, outside
        blocked = [e for e in console.viewer + console.dashboard if "Content Security Policy" in e]
        assert not blocked, blocked  # what the viewer tried to send elsewhere and the page refused
        assert not console.dashboard or all(_expected(e) for e in console.dashboard), console.dashboard
        if console.viewer:
            print("viewer console errors:", *console.viewer[:5], sep="\n  ")


def test_a_service_with_a_token_asks_for_it_once_and_then_shows_everything(seeded: Seeded) -> None:
    with serve(seeded.runs, seeded.url, workers=0, token="s3cret") as url, browser_page() as (page, console):
        page.goto(f"{url}/#/results?tab=table1")
        page.wait_for_selector("#sign-in")
        assert page.locator("#table1").count() == 0
        page.fill("#sign-in-token", "wrong")
        page.click("#sign-in button[type=submit]")
        page.wait_for_function(
            "() => document.querySelector('#sign-in [role=status]').textContent.includes('not')"
        )
        shot(page, "dashboard_sign_in.png")
        page.fill("#sign-in-token", "s3cret")
        page.click("#sign-in button[type=submit]")
        page.wait_for_selector("#table1 td.cell button")
        # pictures, downloads and the viewer send no header: the read cookie opens them
        _cell(page, "expert", None, "nc-empty").click()
        page.click("#cell-episodes")
        page.wait_for_selector("article.episode:has(a[download])")
        page.wait_for_function(
            "() => [...document.querySelectorAll('article.episode img')]"
            ".every(i => i.complete && i.naturalWidth > 0)",
            timeout=60_000,
        )
        href = page.locator("article.episode a[download]").first.get_attribute("href")
        status = "(u) => fetch(u, {credentials: 'same-origin'}).then(r => r.status)"
        assert page.evaluate(status, href) == 200
        assert page.evaluate(status, "/api/viewer/?url=" + href) == 200
        try:
            urllib.request.urlopen(url + href)
            raise AssertionError("an artifact was served without the token")
        except urllib.error.HTTPError as exc:
            assert exc.code == 401
        page.reload()  # the token is kept: no second sign-in
        page.wait_for_selector("article.episode")
        assert page.locator("#sign-in").count() == 0
        errors = [e for e in console.dashboard if "401" not in e]  # the refused first reads
        assert not errors, errors


def _expected(error: str) -> bool:
    """The one error the flow provokes on purpose: the API's 422 for the bad JSON spec."""
    return "status of 422" in error and "/api/ablations" in error


def _ours(url: str) -> bool:
    """A request the page may make: to the service on loopback, or data it made itself."""
    parts = urlsplit(url)
    return parts.scheme in ("data", "blob", "about") or parts.hostname in ("127.0.0.1", "localhost")


ROAD_PIXELS = 2000
"""The viewer drew the recording when the town map's road grey fills this much of the frame."""


def _road_pixels(png: Path, box: dict) -> int:
    import cv2

    from lbw.figures import COLORS

    img = cv2.imread(str(png))  # BGR, as COLORS
    x, y, w, h = (int(box[k]) for k in ("x", "y", "width", "height"))
    region = img[y : y + h, x : x + w].astype(int)
    return int((np.abs(region - np.array(COLORS["road"])).sum(-1) <= 12).sum())


def _wait_for_map(page, png: Path, timeout: float) -> None:
    """Screenshots until the viewer has drawn the town map; fails at once on the viewer's own
    error page (a crash, or a recording that would not load)."""
    deadline = time.monotonic() + timeout
    while True:
        page.screenshot(path=str(png))
        road = _road_pixels(png, page.locator("#viewer").bounding_box())
        if road > ROAD_PIXELS:
            return
        said = page.frame_locator("#viewer").locator("#center_text").text_content() or ""
        assert not re.search(r"error occurred|has crashed", said), said
        assert time.monotonic() < deadline, f"only {road} road pixels in the viewer after {timeout:.0f} s"
        page.wait_for_timeout(2000)
