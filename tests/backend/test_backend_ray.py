"""The Ray executor: the same jobs as Ray tasks on a local Ray instance (slow; needs ``.[ray]``)."""

from __future__ import annotations

import time

import pytest
from fastapi.testclient import TestClient
from tiny_spec import TINY

from backend.core.config import Settings
from backend.main import create_app

FINAL = {"succeeded", "failed", "cancelled"}


def _wait_for(client, job_id: int, until, timeout: float) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/api/jobs/{job_id}").json()
        if until(job):
            return job
        time.sleep(0.5)
    raise AssertionError(f"job {job_id} timed out: {job}")


@pytest.mark.slow
def test_an_ablation_runs_as_ray_tasks_and_a_cancel_stops_one(tmp_path, monkeypatch) -> None:
    pytest.importorskip("ray")
    runs = tmp_path / "runs"
    monkeypatch.setenv("LBW_RUNS_DIR", str(runs))
    settings = Settings(runs_dir=runs, workers=2, executor="ray", heartbeat_s=0.5, stale_after_s=30)
    with TestClient(create_app(settings)) as client:
        ablation = client.post("/api/ablations", json={"spec": TINY}).json()
        parent = _wait_for(client, ablation["job_id"], lambda j: j["status"] in FINAL, 300)
        assert parent["status"] == "succeeded", parent["error"]
        assert parent["result"]["tables"]["expert"]["nc-empty"]["mean"] == 100.0
        cells = {c["variant"] for c in client.get("/api/results").json()["cells"]}
        assert cells == {"ego", "expert", "oracle"}
        first = ablation["jobs"][0]["id"]
        assert "ray task on" in client.get(f"/api/jobs/{first}/log").text  # the log came back
        # a long collect step, cancelled while it drives: ray.cancel(force=True) stops it
        long = client.post(
            "/api/ablations", json={"spec": {**TINY, "budgets": [5.0], "expert": False, "oracle": False}}
        ).json()
        collect = next(j for j in long["jobs"] if j["kind"] == "collect")
        _wait_for(client, collect["id"], lambda j: j["message"].startswith("driving"), 120)
        client.post(f"/api/jobs/{collect['id']}/cancel")
        done = _wait_for(client, collect["id"], lambda j: j["status"] in FINAL, 60)
        assert done["status"] == "cancelled"
