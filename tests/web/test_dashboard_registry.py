"""The dashboard's registry pages in headless Chromium against the real service
(tests/web/dashboard_service.py): the Models table, a model's page, the comparison of models,
the Datasets table and a dataset's page, their CSV / JSON exports, and a train job's curve on
the Jobs page.

The first test runs on a seeded database (``seed_registry``: three datasets and six models
recorded as the workers record finished steps, their ``meta.json`` files written in the
pipeline's shape, bench results naming the models' folders), so its numbers are known. The
second launches a small training from the Launch form on two real workers and watches its
curve grow on the job's page while it trains, then opens the model it made.

``LBW_DASHBOARD_SHOTS=docs/figures pytest -m browser tests/web/test_dashboard_registry.py``
also writes the screenshots of docs/dashboard.md's registry sections.
"""

from __future__ import annotations

import csv
import io
import json
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import pytest
from dashboard_service import REGISTRY_MODELS, browser_page, seed_registry_database, serve, shot

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def registry(tmp_path_factory) -> Iterator[tuple[Path, str, dict]]:
    runs = tmp_path_factory.mktemp("registry-runs")
    url = f"sqlite:///{runs / 'lbw.db'}"
    yield runs, url, seed_registry_database(url, runs)


def _api(url: str, path: str) -> dict:
    with urllib.request.urlopen(f"{url}/api{path}") as r:
        return json.loads(r.read())


def _ids(page, table: str) -> list[int]:
    return [
        int(i)
        for i in page.locator(f"#{table} tbody tr").evaluate_all(
            "rs => rs.map(r => r.dataset.model || r.dataset.dataset)"
        )
    ]


def _rows(page, table: str, n: int) -> None:
    page.wait_for_function(f"() => document.querySelectorAll('#{table} tbody tr').length === {n}")


def _download(page, button: str) -> tuple[str, str]:
    with page.expect_download() as info:
        page.click(button)
    download = info.value
    return download.suggested_filename, Path(download.path()).read_text()


def _points(page, selector: str) -> int:
    """The points of the first series path under ``selector`` (0 when there is none yet)."""
    path = page.locator(f"{selector} path.line").first
    return int(path.get_attribute("data-points")) if path.count() else 0


def test_models_model_compare_datasets_dataset_and_exports(registry) -> None:
    runs, db, seeded = registry
    with serve(runs, db, workers=0) as url, browser_page() as (page, console):
        models = {m["key"]: m for m in _api(url, "/models")["data"]}
        mid = {name: models[f"registry-{name}"]["id"] for name in REGISTRY_MODELS}

        # --- the models table: every model, filters through the API and here, sorting, the hash
        page.goto(f"{url}/#/models")
        page.wait_for_selector("#models-table tbody tr")
        assert page.locator("#models-table tbody tr").count() == 6
        assert page.inner_text("#models-count") == "6 of 6 models"
        ego = page.locator(f'#models-table tr[data-model="{mid["ego10"]}"]')
        assert [
            ego.locator(f'td[data-col="{c}"]').inner_text() for c in ("variant", "budget", "epochs", "val_l1")
        ] == [
            "Ego",
            "10 min",
            "6",
            f"{models['registry-ego10']['val_l1']:.3f}",
        ]
        page.select_option("#models-variant", "ego")  # an API filter (GET /api/models?variant=ego)
        _rows(page, "models-table", 2)
        assert sorted(_ids(page, "models-table")) == sorted([mid["ego10"], mid["ego1"]])
        assert "variant=ego" in page.url
        page.select_option("#models-variant", "")
        page.select_option("#models-refurbish", "0.5")  # a filter of the page's own (beta)
        _rows(page, "models-table", 1)
        assert _ids(page, "models-table") == [mid["lbw10r"]]
        page.click("#models-clear")
        _rows(page, "models-table", 6)
        page.click('#models-table button[data-sort="val_l1"]')  # ascending first
        by_l1 = sorted(models.values(), key=lambda m: m["val_l1"])
        assert _ids(page, "models-table") == [m["id"] for m in by_l1]
        page.click('#models-table button[data-sort="val_l1"]')
        assert _ids(page, "models-table") == [m["id"] for m in reversed(by_l1)]
        page.select_option("#models-budget", "10")
        _rows(page, "models-table", 4)
        assert "sort=val_l1" in page.url and "dir=desc" in page.url and "budget=10" in page.url
        page.reload()  # the filters and the sort are in the link
        _rows(page, "models-table", 4)
        assert page.input_value("#models-budget") == "10"
        assert _ids(page, "models-table") == [m["id"] for m in reversed(by_l1) if m["budget"] == 10]
        # the CSV and JSON of the filtered rows, every column raw
        name, text = _download(page, "#models-csv")
        assert name == "lbw-models-budget=10.csv"
        rows = list(csv.DictReader(io.StringIO(text)))
        assert [int(r["id"]) for r in rows] == _ids(page, "models-table")
        assert {r["budget"] for r in rows} == {"10"} and rows[0]["dataset_key"] == "registry-d10"
        assert float(rows[0]["val_l1"]) == max(m["val_l1"] for m in models.values() if m["budget"] == 10)
        name, text = _download(page, "#models-json")
        assert name.endswith(".json") and [m["id"] for m in json.loads(text)] == _ids(page, "models-table")
        # pick two to compare
        assert page.get_attribute("#models-compare", "aria-disabled") == "true"
        page.check(f'input[data-pick="{mid["ego10"]}"]')
        page.check(f'input[data-pick="{mid["late10"]}"]')
        assert page.inner_text("#models-picked") == "2 picked"
        assert (
            page.get_attribute("#models-compare", "href")
            == f"#/compare?models={mid['ego10']},{mid['late10']}"
        )
        page.select_option("#models-budget", "")
        _rows(page, "models-table", 6)
        shot(page, "dashboard_models.png", full_page=True)

        # --- compare: both curves overlaid, one legend entry per model and plot, the config diff
        page.click("#models-compare")
        page.wait_for_selector("#compare-diff")
        for plot in ("compare-loss", "compare-val"):
            legend = page.locator(f'[data-plot="{plot}"] .legend span')
            assert legend.count() == 2, plot
            assert page.locator(f"#{plot} g.series path.line").count() == 2, plot
        ego_curve = _api(url, f"/models/{mid['ego10']}")
        path = page.locator(f'#compare-loss g.series[data-series="{mid["ego10"]}"] path.line')
        assert int(path.get_attribute("data-points")) == len(ego_curve["loss_curve"])
        diff = page.locator("#compare-diff tbody tr").evaluate_all("rs => rs.map(r => r.dataset.key)")
        assert sorted(diff) == ["config.lr", "config.variant", "network.fusion"], diff  # only what differs
        assert page.inner_text('#compare-diff tr[data-key="network.fusion"]').split() == [
            "network.fusion",
            "none",
            "late",
        ]
        nc_r = page.locator('#compare-success tr[data-suite="nc-regular"]')
        page.wait_for_selector('#compare-success tr[data-suite="nc-regular"] td.diffcell[data-ci]')
        diff_cell = nc_r.locator("td.diffcell")
        assert diff_cell.inner_text().split("\n")[0] == "+18.0"  # 58 % - 40 %, then its paired CI
        lo, hi = (float(x) for x in diff_cell.get_attribute("data-ci").split(","))
        assert lo < 18.0 < hi and f"[+{lo:.1f}, +{hi:.1f}]" in diff_cell.inner_text()
        assert page.locator('#compare-success tr[data-suite="ob"] td.diffcell').inner_text() == "–"
        assert "Results table's paired comparisons" in page.inner_text("#compare-paired-note")
        shot(page, "dashboard_compare.png", full_page=True)

        # --- one model: curves, validation per command, its data and benches
        page.goto(f"{url}/#/model/{mid['ego10']}")
        page.wait_for_selector("#model-loss path.line")
        assert _points(page, "#model-loss") == len(ego_curve["loss_curve"]) == 14
        assert page.locator("#model-loss circle.point").count() == 14
        epochs = page.locator("#model-epochs g.series")
        assert epochs.count() == 2 and [
            int(p) for p in epochs.locator("path.line").evaluate_all("ps => ps.map(p => p.dataset.points)")
        ] == [6, 6]
        assert page.locator("#model-per-command tbody tr").count() == 4
        assert page.inner_text('#model-per-command tr[data-command="left"]').split()[-1] == "0.900"
        assert page.get_attribute("#model-dataset a", "href") == f"#/dataset/{ego_curve['dataset']['id']}"
        benches = page.locator("#model-benches tbody tr")
        assert benches.count() == 3
        first = ego_curve["benches"][0]
        assert page.locator(f'#model-benches a[data-bench="{first["id"]}"]').get_attribute("href") == (
            f"#/episodes?results={first['id']}"
        )
        assert page.locator("#model-config dd[data-key='augment.shift_m']").inner_text() == "1"
        assert page.locator("#meta-error").count() == 0
        shot(page, "dashboard_model.png", full_page=True)
        page.locator(f'#model-benches a[data-bench="{first["id"]}"]').click()  # its results cell's episodes
        page.wait_for_selector("article.episode")
        page.goto(f"{url}/#/model/{mid['early10']}")  # its meta.json is gone: what the database has
        page.wait_for_selector("#meta-error")
        assert "meta.json is missing" in page.inner_text("#meta-error")
        assert "No curve" in page.inner_text("main")

        # --- the datasets table and one dataset's estimation figures
        page.goto(f"{url}/#/datasets")
        page.wait_for_selector("#datasets-table tbody tr")
        assert page.locator("#datasets-table tbody tr").count() == 3
        datasets = {d["key"]: d for d in _api(url, "/datasets")["data"]}
        d10 = datasets["registry-d10"]
        row = page.locator(f'#datasets-table tr[data-dataset="{d10["id"]}"]')
        assert row.locator('td[data-col="command_accuracy"]').inner_text() == "93.0 %"
        assert row.locator('td[data-col="lbw_samples"]').inner_text() == "15000"
        assert row.locator('td[data-col="model_count"]').inner_text() == "4"
        page.click('#datasets-table button[data-sort="speed_mae"]')
        page.click('#datasets-table button[data-sort="speed_mae"]')  # descending: the 1-minute drive first
        assert _ids(page, "datasets-table")[0] == datasets["registry-d1"]["id"]
        page.select_option("#datasets-seed", "0")
        _rows(page, "datasets-table", 2)
        name, text = _download(page, "#datasets-csv")
        rows = list(csv.DictReader(io.StringIO(text)))
        assert name == "lbw-datasets-seed=0.csv" and {r["seed"] for r in rows} == {"0"} and len(rows) == 2
        assert {r["key"]: float(r["speed_mae"]) for r in rows} == {"registry-d1": 0.34, "registry-d10": 0.21}
        page.select_option("#datasets-seed", "")
        _rows(page, "datasets-table", 3)
        shot(page, "dashboard_datasets.png", full_page=True)
        row.locator('td[data-col="id"] a').click()
        page.wait_for_selector("#dataset-estimation")
        figures = {
            k: page.locator(f'#dataset-estimation [data-metric="{k}"] .v').inner_text()
            for k in (
                "command_accuracy",
                "speed_mae",
                "waypoint_ade",
                "waypoint_fde",
                "pose_error",
                "heading_error_deg",
                "bev_iou_visible",
                "bev_iou_occluded",
            )
        }
        assert figures == {
            "command_accuracy": "93.0 %",
            "speed_mae": "0.21 m/s",
            "waypoint_ade": "0.11 m",
            "waypoint_fde": "0.13 m",
            "pose_error": "0.07 m",
            "heading_error_deg": "0.54 °",
            "bev_iou_visible": "0.79",
            "bev_iou_occluded": "0.28",
        }, figures
        assert page.inner_text('#dataset-counts [data-metric="tracks_watched"] .v') == "150"
        assert page.locator("#dataset-dropped tbody tr").count() == 2
        assert page.locator("#dataset-models a").count() == 4
        viewer = page.get_attribute("#dataset-viewer", "href")
        assert viewer.startswith("/api/viewer/?url=") and "drive.rrd" in viewer
        shot(page, "dashboard_dataset.png", full_page=True)
        page.click(f'#dataset-models a[href="#/model/{mid["late10"]}"]')
        page.wait_for_selector("#model-title")
        assert "LbW + vis late" in page.inner_text("#model-title")

        # --- a finished train job's curve on the Jobs page (from its model: nothing is live)
        curves = []
        page.on("request", lambda r: curves.append(r.url) if r.url.endswith("/curve") else None)
        page.goto(f"{url}/#/jobs?job={seeded['ego10']['job']}")
        page.wait_for_selector('#job-curve [data-plot$="-loss"] path.line')
        assert page.get_attribute("#job-curve", "data-live") == "false"
        assert _points(page, '#job-curve [data-plot$="-loss"]') == 14
        assert page.get_attribute("#job-model", "href") == f"#/model/{mid['ego10']}"
        page.wait_for_timeout(4500)  # two more polls of the page, none of the settled curve
        assert len(curves) == 1, curves
        assert not console.dashboard, console.dashboard


def test_a_filter_answer_that_arrives_late_is_dropped(registry) -> None:
    """The Models table draws the latest filter's answer only (web/js/util.js latestFetcher): the
    answer for "Ego", held back until the answer for late fusion has been drawn, changes nothing
    when it lands at last."""
    runs, db, _ = registry
    with serve(runs, db, workers=0) as url, browser_page() as (page, console):
        late = sorted(m["id"] for m in _api(url, "/models")["data"] if m["variant"] == "lbw-late")
        assert late and len(late) != 2  # the ego filter's answer (2 rows) would show
        held: list = []
        page.route(lambda u: "/api/models?" in u and "variant=ego" in u, held.append)
        page.goto(f"{url}/#/models")
        _rows(page, "models-table", 6)
        page.select_option("#models-variant", "ego")
        for _ in range(100):
            if held:
                break
            page.wait_for_timeout(50)
        assert len(held) == 1, "the ego filter's request was not seen"
        page.select_option("#models-variant", "lbw-late")
        _rows(page, "models-table", len(late))
        with page.expect_response(lambda r: "variant=ego" in r.url):
            held[0].continue_()
        page.wait_for_timeout(500)  # time for a wrong draw to happen
        assert sorted(_ids(page, "models-table")) == late
        assert page.get_attribute("#models-view", "aria-busy") is None
        assert "variant=lbw-late" in page.url
        assert not console.dashboard, console.dashboard


def test_a_tiny_training_grows_its_curve_then_compares_and_shows_its_data(tmp_path) -> None:
    """Two small trainings (seeds 0 and 1) launched from the form on two real workers: a job's
    curve grows while it trains (polled every 2 s) and settles; its model's page has that curve;
    the two models compare (their curves, a config diff of the seed alone); their dataset's page
    has the collection's estimation figures."""
    runs = tmp_path / "runs"
    runs.mkdir()
    with serve(runs, f"sqlite:///{runs / 'lbw.db'}", workers=2) as url, browser_page() as (page, console):
        page.goto(f"{url}/#/launch")
        page.wait_for_selector("#launch-form")
        page.click("#launch-tiny")
        page.fill("#f-budgets", "0.2")
        page.fill("#f-seeds", "0, 1")
        page.fill("#f-sample_budget", "2000")
        page.uncheck("#f-expert")
        page.uncheck("#f-oracle")
        page.fill("#f-name", "curves to watch")
        t0 = time.monotonic()
        page.click("#launch-submit")
        page.wait_for_url("**/#/jobs?ablation=*")
        train = page.locator('#jobs-table tr:has(td:text-is("train")) button.link')
        train.first.wait_for()
        assert train.count() == 2
        train.first.click()
        page.wait_for_selector("#job-curve")
        seen: list[int] = []
        loss = '#job-curve [data-plot$="-loss"]'
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            n = _points(page, loss)
            if n and (not seen or n != seen[-1]):
                seen.append(n)
                if len(seen) == 2 and page.get_attribute("#job-curve", "data-live") == "true":
                    shot(page, "dashboard_job_curve.png", full_page=True)
            if (
                page.get_attribute("#job-curve", "data-live") == "false"
                and page.locator("#job-model").count()
            ):
                break
            page.wait_for_timeout(500)
        took = time.monotonic() - t0
        print(f"training curve points seen while it ran: {seen}; launch to model {took:.0f} s")
        assert len(seen) >= 2 and seen == sorted(seen), seen  # it grew while the job ran
        final = _points(page, loss)
        page.click("#job-model")
        page.wait_for_selector("#model-loss path.line")
        detail = _api(url, "/models/" + page.url.split("#/model/")[1])
        assert _points(page, "#model-loss") == len(detail["loss_curve"]) == final
        # both models (the other one trains beside it), compared
        deadline = time.monotonic() + 120
        while _api(url, "/models")["count"] < 2:
            assert time.monotonic() < deadline, "the second model did not appear"
            time.sleep(1)
        page.goto(f"{url}/#/models")
        _rows(page, "models-table", 2)
        for box in page.locator("#models-table input[data-pick]").all():
            box.check()
        page.click("#models-compare")
        page.wait_for_selector("#compare-diff")
        assert page.locator('[data-plot="compare-loss"] .legend span').count() == 2
        assert page.locator("#compare-loss g.series path.line").count() == 2
        diff = page.locator("#compare-diff tbody tr").evaluate_all("rs => rs.map(r => r.dataset.key)")
        assert diff == ["config.seed"], diff  # the same data, variant and network
        # their dataset: the real collection's figures
        page.goto(f"{url}/#/model/{detail['id']}")
        page.click("#model-dataset a")
        page.wait_for_selector("#dataset-estimation")
        data = _api(url, f"/datasets/{detail['dataset']['id']}")
        assert page.inner_text('#dataset-counts [data-metric="ego_samples"] .v') == str(
            data["counts"]["ego_samples"]
        )
        measured = [k for k, v in data["estimation"].items() if v is not None and k != "bev_iou_samples"]
        print("the tiny collection's estimation quality:", json.dumps(data["estimation"]))
        assert page.locator("#dataset-estimation .tile").count() == (8 if measured else 0)
        if data["figure_url"]:  # the paper's Fig. 2 of one of its frames, drawn from the stored drive
            page.wait_for_function("() => document.querySelector('#dataset-figure img')?.naturalWidth > 0")
            page.locator("#dataset-figure").scroll_into_view_if_needed()
            shot(page, "dashboard_dataset_figure.png")
        else:
            assert data["counts"]["lbw_samples"] == 0 and page.locator("#dataset-figure").count() == 0
        assert not console.dashboard, console.dashboard
