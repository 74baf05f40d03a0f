"""Real worker processes running the real pipeline: a tiny ablation end to end across an abrupt
service restart, cancelling a running job, and kill -9 of a worker in the middle of a job."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient
from sqlmodel import Session, func, select
from tiny_spec import TINY

from backend.core.config import Settings
from backend.db import make_engine
from backend.main import create_app
from backend.models import BenchResult, Episode

LONG = {**TINY, "budgets": [5.0]}  # its collect step drives 5 simulated minutes (tens of seconds)
# a worker is dead after STALE_S without a heartbeat: short for fast tests, long enough that two
# cores busy with other work (a second test run, an ablation) do not starve a live one past it
# (3 s did: every attempt of a job reaped while its worker lived)
STALE_S = 8.0
FAST = {"heartbeat_s": 0.3, "stale_after_s": STALE_S, "poll_s": 0.2}
FINAL = {"succeeded", "failed", "cancelled"}


@pytest.fixture
def runs(tmp_path, monkeypatch) -> Path:
    runs = tmp_path / "runs"
    monkeypatch.setenv("LBW_RUNS_DIR", str(runs))  # the job processes' pipeline writes here too
    return runs


def _app(runs: Path, workers: int = 2):
    return create_app(Settings(runs_dir=runs, workers=workers, **FAST))


def _wait(get, until, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = get()
        if until(value):
            return value
        time.sleep(0.3)
    raise AssertionError(f"timed out waiting for {what}; last: {value}")


def _job(client, jid: int) -> dict:
    return client.get(f"/api/jobs/{jid}").json()


def _by_kind(jobs: list[dict], kind: str, label: str = "") -> dict:
    return next(j for j in jobs if j["kind"] == kind and label in j["label"])


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return Path(f"/proc/{pid}/status").read_text().find("State:\tZ") >= 0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve(runs: Path, port: int) -> subprocess.Popen:
    env = {
        **os.environ,
        "LBW_RUNS_DIR": str(runs),
        "LBW_WORKERS": "2",
        "LBW_HEARTBEAT_S": "0.3",
        "LBW_STALE_AFTER_S": str(STALE_S),
        "LBW_POLL_S": "0.2",
    }
    cmd = [sys.executable, "-m", "lbw.cli", "serve", "--port", str(port)]
    return subprocess.Popen(
        cmd, env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )


def test_tiny_ablation_end_to_end_across_a_killed_service(runs) -> None:
    # 1. `lbw serve` in its own process group takes the ablation; kill -9 it while a step runs
    port = _free_port()
    service = _serve(runs, port)
    api = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10)
    try:
        _wait(lambda: _health(api), lambda h: h and h["workers"] == 2, 60, "the service")
        ablation = api.post("/api/ablations", json={"spec": TINY}).json()
        _wait(
            lambda: api.get("/api/jobs", params={"status": "running", "kind": "train"}).json()["count"],
            lambda n: n == 1,
            120,
            "the train step to run",
        )
    finally:
        os.killpg(service.pid, signal.SIGKILL)  # API and workers at once, no clean shutdown
        service.wait()
        api.close()
    # 2. a new service on the same database resumes: the orphaned step is re-queued and finishes
    with TestClient(_app(runs)) as client:
        parent = _wait(
            lambda: _job(client, ablation["job_id"]), lambda j: j["status"] in FINAL, 180, "the ablation"
        )
        assert parent["status"] == "succeeded", parent["error"]
        jobs = client.get("/api/jobs", params={"ablation": ablation["id"]}).json()["data"]
        assert {j["status"] for j in jobs} == {"succeeded"}
        train = _by_kind(jobs, "train")
        assert train["attempts"] == 2 and train["result"]["val_l1"] is None
        log = client.get(f"/api/jobs/{train['id']}/log").text
        assert "stopped heart-beating" in log and log.count("claimed by") == 2 and "succeeded" in log
        assert re.search(r"lbw\.job: +100% ", log)  # the step's progress is in its log too
        table = parent["result"]["tables"]
        assert table["expert"]["nc-empty"] == {"mean": 100.0, "std": 0.0, "n": 1, "ci95": [100.0, 100.0]}
        assert table["table1"]["ego"]["0.1"]["nc-empty"]["n"] == 1 and set(table["oracle"]) == {"nc-empty"}
        cells = {c["variant"]: c for c in client.get("/api/results").json()["cells"]}
        assert set(cells) == {"ego", "expert", "oracle"} and cells["expert"]["mean"] == 100.0
        ego = cells["ego"]["runs"][0]
        assert (ego["episodes"], ego["suite"], ego["budget"]) == (1, "nc-empty", 0.1)
        episodes = client.get("/api/episodes", params={"result": ego["id"]}).json()["data"]
        assert len(episodes) == 1 and episodes[0]["outcome"] in ("success", "collision", "timeout")
        meta = client.get(f"/api/artifacts/{Path(ego['path']).relative_to(runs).as_posix()}/meta.json")
        assert meta.status_code == 200 and meta.json()["config"]["suite"] == "nc-empty"
        # 3. the same spec again: every step cached at once, nothing recorded twice
        again = client.post("/api/ablations", json={"spec": TINY}).json()
        assert again["job"]["status"] == "succeeded"
    with Session(make_engine(f"sqlite:///{runs / 'lbw.db'}")) as s:
        assert s.exec(select(func.count()).select_from(BenchResult)).one() == 3  # ego, expert, oracle
        assert s.exec(select(func.count()).select_from(Episode)).one() == 3


def _health(api: httpx.Client) -> dict | None:
    try:
        return api.get("/api/health").json()
    except httpx.HTTPError:
        return None


def test_cancel_kills_the_running_job_process(runs) -> None:
    with TestClient(_app(runs, workers=1)) as client:
        ablation = client.post(
            "/api/ablations", json={"spec": {**LONG, "expert": False, "oracle": False}}
        ).json()
        collect = _by_kind(ablation["jobs"], "collect")
        running = _wait(
            lambda: _job(client, collect["id"]),
            lambda j: j["status"] == "running" and j["pid"] and j["message"].startswith("driving"),
            90,
            "the collect step to drive",
        )
        assert running["node"] == socket.gethostname()  # where it runs, in the job row
        assert client.post(f"/api/jobs/{collect['id']}/cancel").status_code == 200
        done = _wait(lambda: _job(client, collect["id"]), lambda j: j["status"] in FINAL, 10, "cancelled")
        assert done["status"] == "cancelled" and _gone(running["pid"])
        jobs = client.get("/api/jobs", params={"ablation": ablation["id"]}).json()["data"]
        assert {j["status"] for j in jobs} == {"cancelled"}
        assert "cancelled" in client.get(f"/api/jobs/{collect['id']}/log").text


def test_kill_9_of_a_worker_requeues_its_job_and_the_queue_goes_on(runs) -> None:
    with TestClient(_app(runs)) as client:
        ablation = client.post("/api/ablations", json={"spec": LONG}).json()
        collect = _by_kind(ablation["jobs"], "collect")
        expert = _by_kind(ablation["jobs"], "bench", "expert")
        running = _wait(
            lambda: _job(client, collect["id"]),
            lambda j: j["status"] == "running" and j["pid"],
            90,
            "the collect step to run",
        )
        worker_pid = int(running["worker"].rsplit(":", 1)[1])
        os.kill(worker_pid, signal.SIGKILL)
        requeued = _wait(
            lambda: _job(client, collect["id"]),
            lambda j: "stopped heart-beating" in j["message"] or j["attempts"] == 2,
            STALE_S + 10,
            "the job to be re-queued",
        )
        assert requeued["status"] in ("queued", "running") and requeued["error"] is None
        assert _wait(lambda: _gone(running["pid"]), bool, 5, "the orphaned job process to exit")
        assert "stopped heart-beating" in client.get(f"/api/jobs/{collect['id']}/log").text
        # the rest of the queue goes on, and the re-queued step runs again on a live worker
        assert (
            _wait(lambda: _job(client, expert["id"]), lambda j: j["status"] in FINAL, 90, "the expert")[
                "status"
            ]
            == "succeeded"
        )
        again = _wait(
            lambda: _job(client, collect["id"]),
            lambda j: j["attempts"] == 2 and j["pid"] and j["status"] == "running",
            60,
            "the second attempt",
        )
        assert again["worker"] != running["worker"]
        client.post(f"/api/jobs/{ablation['job_id']}/cancel")


def test_a_job_process_killed_by_sigkill_is_retried_once(runs) -> None:
    """As the kernel's OOM killer would: the first kill re-queues the job (the reason in its log),
    the second fails it with the reason."""
    with TestClient(_app(runs, workers=1)) as client:
        spec = {**LONG, "expert": False, "oracle": False}
        collect = _by_kind(client.post("/api/ablations", json={"spec": spec}).json()["jobs"], "collect")
        first = _wait(
            lambda: _job(client, collect["id"]),
            lambda j: j["status"] == "running" and j["pid"],
            90,
            "the collect step to run",
        )
        os.kill(first["pid"], signal.SIGKILL)
        second = _wait(
            lambda: _job(client, collect["id"]),
            lambda j: j["status"] == "running" and j["pid"] and j["pid"] != first["pid"],
            60,
            "the second attempt",
        )
        assert second["attempts"] == 2 and second["error"] is None
        assert (
            "killed by signal SIGKILL (out of memory?): re-queued once"
            in client.get(f"/api/jobs/{collect['id']}/log").text
        )
        os.kill(second["pid"], signal.SIGKILL)
        done = _wait(lambda: _job(client, collect["id"]), lambda j: j["status"] in FINAL, 30, "the failure")
        assert done["status"] == "failed" and "killed by signal SIGKILL" in done["error"]


def test_sigterm_with_a_slow_request_in_flight_stops_within_the_grace(runs) -> None:
    """A client that sends half a body kept a stopping service up until a second signal; now the
    service closes it after LBW_SHUTDOWN_GRACE_S."""
    port = _free_port()
    env = {**os.environ, "LBW_RUNS_DIR": str(runs), "LBW_WORKERS": "0", "LBW_SHUTDOWN_GRACE_S": "2"}
    cmd = [sys.executable, "-m", "lbw.cli", "serve", "--port", str(port)]
    service = subprocess.Popen(
        cmd, env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    api = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10)
    try:
        _wait(lambda: _health(api), bool, 60, "the service")
        slow = socket.create_connection(("127.0.0.1", port))
        head = b"POST /api/ablations HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
        slow.sendall(head + b"Content-Length: 1000\r\n\r\n{")  # 1 of 1,000 bytes, then nothing
        time.sleep(0.5)
        start = time.monotonic()
        service.send_signal(signal.SIGTERM)
        service.wait(timeout=20)
        assert time.monotonic() - start < 2 + 5  # the grace and the shutdown itself
        slow.close()
    finally:
        if service.poll() is None:
            os.killpg(service.pid, signal.SIGKILL)
        api.close()


def test_a_log_folder_that_cannot_be_written_fails_the_job_once_and_the_worker_lives_on(runs) -> None:
    """The log folder is a file here (root ignores permissions, so a read-only folder would not
    refuse this test's writes): every write of a job's log fails."""
    with TestClient(_app(runs, workers=1)) as client:
        (runs / "logs").rmdir()  # made at the start; it goes bad while the service runs
        (runs / "logs").write_text("not a folder")
        ablation = client.post("/api/ablations", json={"spec": TINY}).json()
        collect = _by_kind(ablation["jobs"], "collect")
        done = _wait(lambda: _job(client, collect["id"]), lambda j: j["status"] in FINAL, 90, "the collect")
        assert done["status"] == "failed" and done["attempts"] == 1, done
        assert done["error"].startswith("cannot write the job log") and "logs" in done["error"], done
        assert "heart-beating" not in done["error"]
        assert client.get("/api/health").json()["workers"] == 1  # the worker did not die of it
        (runs / "logs").unlink()  # the folder can be made again: the same worker runs the next one
        again = client.post("/api/ablations", json={"spec": {**TINY, "data_seed": 5}}).json()
        parent = _wait(lambda: _job(client, again["job_id"]), lambda j: j["status"] in FINAL, 240, "rerun")
        assert parent["status"] == "succeeded", parent["error"]


def test_a_tampered_artifact_is_found_invalidated_and_made_again(runs) -> None:
    """An expert episode rewritten with a valid but false outcome: verify finds it and takes the
    result out of the tables; the next ablation does not reuse the step but drives it again."""
    body = {"spec": {**TINY, "record_episodes": 0}}
    with TestClient(_app(runs, workers=1)) as client:

        def run_ablation() -> dict:
            ablation = client.post("/api/ablations", json=body).json()
            done = _wait(lambda: _job(client, ablation["job_id"]), lambda j: j["status"] in FINAL, 240, "it")
            assert done["status"] == "succeeded", done["error"]
            return ablation

        def expert_rate() -> float | None:
            cells = client.get("/api/results").json()["cells"]
            return next((c["mean"] for c in cells if c["variant"] == "expert"), None)

        first = run_ablation()
        clean = client.post("/api/artifacts/verify").json()
        assert (
            clean["problems"] == [] and clean["counts"] == {"ok": clean["checked"]} and clean["checked"] == 5
        )
        assert expert_rate() == 100.0
        expert = _by_kind(first["jobs"], "bench", "expert")
        record = json.loads((runs / "digests" / "bench" / f"{expert['key']}.json").read_text())
        (name,) = record["files"]
        episode = runs / name
        episode.write_text(json.dumps({**json.loads(episode.read_text()), "outcome": "collision"}))

        found = client.post("/api/artifacts/verify").json()
        assert [(p["kind"], p["key"], p["status"]) for p in found["problems"]] == [
            ("bench", expert["key"], "changed")
        ]
        assert episode.name in found["problems"][0]["detail"]
        assert expert_rate() is None  # the false result is not counted
        assert "invalidated by verify" in _job(client, expert["id"])["message"]

        again = run_ablation()
        rerun = _by_kind(again["jobs"], "bench", "expert")
        assert _job(client, rerun["id"])["attempts"] == 1  # it ran, it was not cached
        assert "changed since it was made" in client.get(f"/api/jobs/{rerun['id']}/log").text
        assert expert_rate() == 100.0 and json.loads(episode.read_text())["outcome"] == "success"
        others = [j for j in again["jobs"] if j["kind"] != "ablation" and j["id"] != rerun["id"]]
        assert all(_job(client, j["id"])["message"].startswith("cached") for j in others)


def test_a_train_jobs_curve_grows_while_it_runs_and_stays_after(runs) -> None:
    """GET /api/jobs/{id}/curve: the worker keeps the curve the job reports beside its log, so
    it can be polled while the job runs and read after it ended; a collect job has none."""
    spec = {**TINY, "sample_budget": 2000}  # ~30 steps: a few curve reports
    with TestClient(_app(runs, workers=1)) as client:
        ablation = client.post("/api/ablations", json={"spec": spec}).json()
        jobs = client.get("/api/jobs", params={"ablation": ablation["id"]}).json()["data"]
        train = _by_kind(jobs, "train")
        seen: list[int] = []

        def curve() -> dict:
            c = client.get(f"/api/jobs/{train['id']}/curve").json()
            if c["live"] and c["stages"]:
                seen.append(len(c["stages"][0]["loss_curve"]))
            return c

        final = _wait(curve, lambda c: c["status"] in FINAL, 300, "the train job")
        assert final["status"] == "succeeded" and not final["live"]
        assert seen and seen == sorted(seen)  # polled while it ran, growing
        (stage,) = final["stages"]
        meta = json.loads(
            (Path(_job(client, train["id"])["result"]["model"]).parent / "meta.json").read_text()
        )
        assert stage["loss_curve"] == meta["loss_curve"] and stage["stage"] == "model"
        assert [r["epoch"] for r in stage["history"]] == [r["epoch"] for r in meta["history"]]
        collect = _by_kind(jobs, "collect")
        assert client.get(f"/api/jobs/{collect['id']}/curve").json()["stages"] == []
        assert client.get("/api/jobs/99999/curve").status_code == 404
