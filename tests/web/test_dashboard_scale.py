"""The dashboard in headless Chromium with 1,000 results, 500 jobs, 200 models and 50 datasets
(tests/web/dashboard_service.py starts the service): the load times of its pages, the empty pages
of an empty database, and the banner while the API is down."""

from __future__ import annotations

import json
import time

import pytest
from dashboard_service import browser_page, serve

pytestmark = pytest.mark.browser


def test_dashboard_with_1000_results_and_500_jobs(tmp_path) -> None:
    """Load time of each page: Results (Table 1 drawn), Jobs (the job list drawn), Plot, Models,
    a model, a comparison, Datasets and a dataset (their tables, curves or figures drawn)."""
    runs = tmp_path / "runs"
    runs.mkdir()
    url_db = f"sqlite:///{runs / 'lbw.db'}"
    with serve(runs, url_db, workers=0) as url, browser_page() as (page, console):
        # an empty database: each page says so and points to Launch
        for hash_, text in [
            ("#/results", "No results yet"),
            ("#/plot", "Nothing to plot yet"),
            ("#/jobs", "No jobs yet"),
            ("#/models", "No models yet"),
            ("#/datasets", "No datasets yet"),
        ]:
            page.goto(f"{url}/{hash_}")
            page.wait_for_selector(f".empty >> text={text}")
            assert page.locator('.empty a[href="#/launch"]').count() == 1
        from backend.synthetic import seed_scale

        seed_scale(url_db, models=200, datasets=50, runs_dir=runs)
        timings = {}
        for name, hash_, ready in [
            ("results", "#/results", "#table1 td.cell button"),
            ("all runs", "#/results?tab=runs", "#runs-table tbody tr"),
            ("jobs", "#/jobs", "#jobs-table tbody tr"),
            ("plot", "#/plot", "svg.budget-plot"),
            ("models", "#/models", "#models-table tbody tr"),
            ("model", "#/model/1", "#model-loss path.line"),
            ("compare", "#/compare?models=1,2,3", "#compare-success tbody tr"),
            ("datasets", "#/datasets", "#datasets-table tbody tr"),
            ("dataset", "#/dataset/1", "#dataset-estimation .tile"),
        ]:
            page.goto("about:blank")
            t0 = time.perf_counter()
            page.goto(f"{url}/{hash_}")
            page.wait_for_selector(ready, timeout=60_000)
            timings[name] = time.perf_counter() - t0
        page.goto(f"{url}/#/plot")
        page.wait_for_selector("svg.budget-plot")
        assert page.locator("svg.budget-plot").count() == 4
        page.goto(f"{url}/#/results?tab=runs")
        page.wait_for_selector("#runs-table tbody tr")
        assert page.locator("#runs-table tbody tr").count() == 1000
        page.goto(f"{url}/#/jobs")
        page.wait_for_selector("#jobs-table tbody tr")
        assert "500 jobs" in page.inner_text(".pager")
        assert page.locator("#jobs-table tbody tr").count() == 100
        # 200 models: 50 a page, sorted over all of them
        page.goto(f"{url}/#/models")
        page.wait_for_selector("#models-table tbody tr")
        assert page.inner_text("#models-count") == "200 of 200 models"
        assert page.inner_text("#models-page") == "page 1 of 4"
        assert page.locator("#models-table tbody tr").count() == 50
        page.get_by_role("button", name="Next").click()
        assert page.inner_text("#models-page") == "page 2 of 4" and "page=1" in page.url
        assert page.locator("#models-table tbody tr").first.get_attribute("data-model") == "51"
        page.click('#models-table button[data-sort="budget"]')  # sorts all 200, back to page 1
        page.click('#models-table button[data-sort="budget"]')
        budgets = page.locator('#models-table td[data-col="budget"]').all_inner_texts()
        assert budgets == ["60 min"] * 20 + ["50 min"] * 20 + ["40 min"] * 10, budgets
        page.goto(f"{url}/#/datasets")
        page.wait_for_selector("#datasets-table tbody tr")
        assert page.inner_text("#datasets-count") == "50 of 50 datasets"
        assert page.locator("#datasets-table tbody tr").count() == 50
        print("dashboard load times [s]:", json.dumps({k: round(v, 2) for k, v in timings.items()}))
        assert max(timings.values()) < 10.0, timings
        registry = {k: timings[k] for k in ("models", "model", "compare", "datasets", "dataset")}
        assert max(registry.values()) < 1.0, registry  # issue 21: each under 1 s (0.14-0.24 s here)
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
