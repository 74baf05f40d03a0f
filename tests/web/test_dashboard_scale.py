"""The dashboard in headless Chromium with 1,000 results and 500 jobs (tests/web/dashboard_service.py
starts the service): the load times of its pages, the empty pages of an empty database, and the
banner while the API is down."""

from __future__ import annotations

import json
import time

import pytest
from dashboard_service import browser_page, serve

pytestmark = pytest.mark.browser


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
