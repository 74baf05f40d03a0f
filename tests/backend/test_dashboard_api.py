"""The backend routes the dashboard adds (no browser): reference data, thumbnails, the viewer's
files, and the static pages at ``/``."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from backend import crud, queue
from backend.api.routes.viewer import OFFLINE_CSP
from backend.core.config import Settings
from backend.db import make_engine, write_session
from backend.main import create_app
from backend.models import JobKind
from lbw.record.viewer import VIEWER_FETCH_GUARD, quiet_index


@pytest.fixture
def engine():
    return make_engine("sqlite://")


@pytest.fixture
def client(engine, tmp_path):
    app = create_app(Settings(runs_dir=tmp_path / "runs", workers=0), engine=engine)
    with TestClient(app) as c:
        yield c


def test_meta_has_the_choices_presets_and_the_papers_numbers(client) -> None:
    meta = client.get("/api/meta").json()
    assert meta["variants"] == ["ego", "lbw", "lbw-early", "lbw-late"]
    assert {"nc-regular", "nc-dense", "ob", "nc-empty", "t3-ob"} <= set(meta["suites"])
    assert set(meta["presets"]) == {"quick", "small", "paper"}
    assert meta["presets"]["quick"]["budgets"] == [10.0]
    assert meta["paper"]["table1"]["ego"]["60"]["nc-regular"] == {"mean": 46, "std": 1}
    assert meta["paper"]["table2"]["lbw-late"]["t3-ob"] == {"mean": 100}
    study = meta["paper"]["table3"]
    assert (study["variant"], study["budget"]) == ("lbw-late", 60.0)
    assert study["rows"]["refurbished"]["nc-regular"] == {"mean": 80, "std": 1}
    assert meta["suite_names"]["t3-nc-dense"] == "NC-D" and "properties" in meta["spec_schema"]


def test_thumbnail_of_an_episode_without_a_recording_is_404(client, engine) -> None:
    with write_session(engine) as session:
        tags = {"variant": "ego", "suite": "ob"}
        job = queue.enqueue(session, kind=JobKind.BENCH, key="k", params={}, tags=tags)
        result = {"success_rate": 1.0, "episode_results": [{"episode": "ob-1", "outcome": "success"}]}
        crud.record_bench(session, job, result)
    episodes = client.get("/api/episodes", params={"result": 1}).json()["data"]
    assert episodes[0]["recording_url"] is None
    r = client.get(f"/api/episodes/{episodes[0]['id']}/thumbnail")
    assert r.status_code == 404 and "recording" in r.json()["detail"]
    assert client.get("/api/episodes/999/thumbnail").status_code == 404


def test_viewer_page_stays_offline_and_serves_only_its_files(client) -> None:
    html = (
        '<link rel="preconnect" href="https://fonts.googleapis.com" />\n<link\n'
        '  href="https://fonts.googleapis.com/css2?family=Inter" rel="stylesheet"\n/>\n'
        '<script src="re_viewer.js"></script>\n'
        "<script>const options = { hide_welcome_screen: true };</script>"
    )
    quiet = quiet_index(html)
    assert "fonts.g" not in quiet and quiet.startswith(VIEWER_FETCH_GUARD + '<script src="re_viewer.js">')
    assert "const options = { check_for_updates_on_startup: false, analytics: false," in quiet
    assert "connect-src 'self'" in OFFLINE_CSP
    for name in ("lbw.db", "..%2F..%2Fetc%2Fpasswd", "index.html"):
        assert client.get(f"/api/viewer/{name}").status_code == 404
    assert client.get("/api/viewer", follow_redirects=False).headers["location"] == "/api/viewer/"


def test_the_dashboard_is_served_at_the_root(client) -> None:
    page = client.get("/")
    assert (
        page.status_code == 200
        and 'src="js/app.js"' in page.text
        and "http" not in page.text.split("<body>")[0]
    )
    assert (
        client.get("/js/app.js")
        .headers["content-type"]
        .startswith(("text/javascript", "application/javascript"))
    )
    assert client.get("/favicon.svg").status_code == 200
