"""``GET /api/datasets/{id}/figure.png``: the paper's Fig. 2 from a stored dataset alone, made once
and then served from the cache; a dataset whose files are gone is a 404 that says so."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from backend.core.config import Settings
from backend.db import make_engine, write_session
from backend.main import create_app
from backend.models import Dataset
from lbw.data.collect import CollectConfig, collect
from lbw.data.drive import DriveConfig
from lbw.figures_bev import PANEL
from lbw.sim.world_types import Traffic


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setenv("LBW_RUNS_DIR", str(tmp_path_factory.mktemp("runs")))
    drive = DriveConfig(town="Town01", minutes=0.25, seed=3, traffic=Traffic.DENSE)
    yield collect(CollectConfig(drive=drive)).path
    mp.undo()


def test_a_datasets_figure_is_drawn_once_and_cached(folder, tmp_path) -> None:
    engine = make_engine("sqlite://")
    runs = tmp_path / "service"
    with TestClient(create_app(Settings(runs_dir=runs, workers=0), engine=engine)) as client:
        with write_session(engine) as s:
            s.add(Dataset(key=folder.name, path=str(folder)))
            s.add(Dataset(key="gone", path=str(tmp_path / "gone")))
        figure = client.get("/api/datasets/1/figure.png")
        assert figure.status_code == 200 and figure.headers["content-type"] == "image/png"
        img = cv2.imdecode(np.frombuffer(figure.content, np.uint8), cv2.IMREAD_COLOR)
        assert img.shape == (PANEL, 3 * PANEL + 2 * 6, 3)  # (b) LiDAR, (c) ego BEV, (d) watched BEV
        (cached,) = (runs / "cache" / "figures").glob("dataset-*.png")
        assert cached.read_bytes() == figure.content
        assert client.get("/api/datasets/1/figure.png").content == figure.content
        gone = client.get("/api/datasets/2/figure.png")
        assert gone.status_code == 404 and "data of dataset 2 not found" in gone.json()["detail"]
        assert client.get("/api/datasets/99/figure.png").status_code == 404
