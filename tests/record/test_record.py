"""Rerun recordings: episodes and drives written, verified by ``rerun rrd verify`` and read back;
``lbw view`` names bad files and serves the web viewer on loopback; recording off costs nothing."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from lbw.bench.episode import EpisodeRun, run_episodes
from lbw.bench.suites import EpisodeSpec
from lbw.bev.render import NUM_PLANES, BevConfig, Channel
from lbw.cli import app
from lbw.control.agent import LearnedAgent
from lbw.data.collect import CollectConfig, collect
from lbw.data.drive import DriveConfig
from lbw.data.store import read_dataset
from lbw.model.checkpoint import Checkpoint, save_checkpoint
from lbw.model.waypoint_net import ModelConfig, WaypointNet
from lbw.record import streams
from lbw.record.dataset import assign_slots, record_drive
from lbw.record.episode import EpisodeRecorder
from lbw.record.verify import component_values, read_recording, rrd_verify
from lbw.record.viewer import LOOPBACK, RecordingServer, free_port, viewer_assets
from lbw.sim.world_types import Traffic

SPEC = EpisodeSpec("nc-regular", "Town02", 1, 0)
runner = CliRunner()


def _untrained() -> WaypointNet:
    torch.manual_seed(0)
    return WaypointNet(ModelConfig.for_bev(BevConfig())).eval()


def _agent() -> LearnedAgent:
    model = _untrained()
    return LearnedAgent(Checkpoint(model, model.config, BevConfig(), {"variant": "test"}))


@pytest.fixture(scope="module")
def episode(tmp_path_factory) -> tuple[Path, list[dict]]:
    """A 2-second learned-agent episode recorded step by step, and what the agent saw and did."""
    path = tmp_path_factory.mktemp("rec") / f"{SPEC.id}.rrd"
    agent, run = _agent(), EpisodeRun(SPEC, max_seconds=2.0)
    state = agent.start(run.world, run.seed)
    recorder = EpisodeRecorder(path, SPEC.id, run.world, run.route.xy, agent.bev)
    seen = []
    while not run.done:
        control = agent.act([run.world], [state])[0]
        recorder.log_step(run.world, state, control)
        seen.append({"planes": state.planes.copy(), "control": control, "speed": float(run.world.speed[0])})
        run.step(control)
    recorder.close(run.world, "done")
    return path, seen


def test_episode_recording_verifies_and_reads_back(episode) -> None:
    path, seen = episode
    ok, out = rrd_verify(path)
    assert ok, out
    info = read_recording(path)
    assert info.recording_id == SPEC.id and info.application_id == "lbw" and info.blueprint
    assert info.timelines() == {streams.FRAME, streams.SIM_TIME}
    n = len(seen)
    assert n == 20
    for entity in (streams.MAP, streams.ROUTE, streams.EGO_BOX, streams.WORLD):
        assert info.entities[f"/{entity}"].static, entity
    for entity in (streams.BEV, streams.VISIBILITY_MAP, streams.CONTROLS, streams.SPEED, streams.COMMAND):
        assert info.entities[f"/{entity}"].timelines == {streams.FRAME, streams.SIM_TIME}, entity
    # per frame: world + BEV + waypoints (2 rows: strip, points); the final world is one more frame
    assert info.entities[f"/{streams.VEHICLES}"].rows == n + 1
    assert info.entities[f"/{streams.BEV_WAYPOINTS}"].rows == 2 * n
    bev = component_values(path, f"/{streams.BEV}", "SegmentationImage:buffer")
    vis = component_values(path, f"/{streams.VISIBILITY_MAP}", "SegmentationImage:buffer")
    controls = component_values(path, f"/{streams.CONTROLS}", "Scalars:scalars")
    speed = component_values(path, f"/{streams.SPEED}", "Scalars:scalars")
    assert sorted(bev) == sorted(controls) == list(range(n))
    for f, s in enumerate(seen):
        assert np.array_equal(bev[f], streams.composite_bev(s["planes"]).ravel())
        assert np.array_equal(vis[f], s["planes"][NUM_PLANES - 1].ravel())
        assert np.allclose(controls[f], s["control"]) and np.isclose(speed[f][0], s["speed"])


def test_composite_bev_draws_channels_by_priority() -> None:
    planes = np.zeros((NUM_PLANES, 4, 4), np.uint8)
    planes[Channel.ROAD] = 1
    planes[Channel.VEHICLE, 0, 0] = 1
    planes[Channel.PEDESTRIAN, 0, 0] = 1
    planes[Channel.MARKING, 1, 1] = 1
    ids = streams.composite_bev(planes)
    assert ids[0, 0] == Channel.PEDESTRIAN + 1 and ids[1, 1] == Channel.MARKING + 1
    assert ids[3, 3] == Channel.ROAD + 1
    assert [c[1] for c in streams.BEV_CLASSES[1:]] == [c.name.lower() for c in Channel]


def test_waypoint_pixels_land_where_the_rasteriser_draws() -> None:
    """A point 10 m ahead is on the centre column, 25 rows above the viewer's row (0.4 m cells)."""
    bev = BevConfig()
    px = streams.bev_pixels(np.array([[10.0, 0.0], [0.0, 2.0]]), bev)
    col, row = bev.viewer
    assert np.allclose(px[0], [col, row - 10.0 / bev.resolution])
    assert np.allclose(px[1], [col - 2.0 / bev.resolution, row])  # left is left


def test_run_episodes_records_each_episode(tmp_path) -> None:
    results = run_episodes([SPEC], batch=1, max_seconds=1.0, record_dir=tmp_path)
    assert results[0].recording == str(tmp_path / f"{SPEC.id}.rrd")
    info = read_recording(Path(results[0].recording))
    assert info.recording_id == SPEC.id
    # the expert does not perceive: its recording gets the perceived BEV and visibility drawn
    # for it, one per frame, and the episode drives the same as unrecorded
    steps = results[0].steps
    assert info.entities[f"/{streams.CONTROLS}"].rows == steps
    path = Path(results[0].recording)
    bev = component_values(path, f"/{streams.BEV}", "SegmentationImage:buffer")
    vis = component_values(path, f"/{streams.VISIBILITY_MAP}", "SegmentationImage:buffer")
    assert sorted(bev) == sorted(vis) == list(range(steps))
    assert any(np.asarray(b).any() for b in bev.values())  # a road at least: not an empty picture
    plain = run_episodes([SPEC], batch=1, max_seconds=1.0)[0].to_json()
    assert {k: v for k, v in results[0].to_json().items() if k != "recording"} == {
        k: v for k, v in plain.items() if k != "recording"
    }


def test_recording_off_imports_nothing_of_the_recorder() -> None:
    code = (
        "import sys, tempfile\n"
        "from pathlib import Path\n"
        "from lbw.bench.episode import run_episodes\n"
        "from lbw.bench.suites import EpisodeSpec\n"
        "spec = EpisodeSpec('nc-regular', 'Town02', 1, 0)\n"
        "r = run_episodes([spec], max_seconds=0.5)\n"
        "off = sorted(m for m in sys.modules if m.split('.')[0] == 'rerun' or m.startswith('lbw.record'))\n"
        "r = run_episodes([spec], max_seconds=0.5, record_dir=Path(tempfile.mkdtemp()))\n"
        "on = sorted(m for m in sys.modules if m.split('.')[0] == 'rerun' or m.startswith('lbw.record'))\n"
        "print(len(off), len(on), r[0].recording is not None)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    off, on, recorded = done.stdout.split()
    assert off == "0" and int(on) > 0 and recorded == "True"


def test_bench_record_writes_one_rrd_per_episode(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("LBW_RUNS_DIR", str(tmp_path))
    result = runner.invoke(
        app, ["bench", "--model", "expert", "--suite", "nc-empty", "--episodes", "1", "--record", "--json"]
    )
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout.strip().splitlines()[-1])
    folder = Path(out["path"]) / "recordings"  # beside the episode JSON files
    assert out["recordings"] == str(folder) and folder.parent.parent == tmp_path / "bench"
    files = list(folder.glob("*.rrd"))
    assert [f.name for f in files] == ["nc-empty-Town02-r00-s0.rrd"]
    assert rrd_verify(files[0])[0]


@pytest.mark.parametrize("kind", ["missing", "text", "truncated", "directory", "empty"])
def test_view_names_bad_files(kind: str, episode, tmp_path) -> None:
    path = tmp_path / "bad.rrd"
    if kind == "text":
        path.write_text("hello, not a recording\n")
    elif kind == "truncated":
        data = episode[0].read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif kind == "directory":
        path.mkdir()
    elif kind == "empty":
        path.write_bytes(b"")
    result = runner.invoke(app, ["view", str(path), "--no-browser", "--web"])
    assert result.exit_code == 2, result.output
    want = {
        "missing": "no such file",
        "text": "not a Rerun recording",
        "truncated": "truncated or damaged recording",
        "directory": "not a file",
        "empty": "not a Rerun recording",
    }[kind]
    assert want in result.output and "bad.rrd" in result.output


def test_viewer_serves_assets_and_recording_on_loopback(episode, request) -> None:
    path = episode[0]
    assets = viewer_assets(cache=Path(request.config.cache.mkdir("rerun-web")))
    with RecordingServer({path.name: path}, assets=assets) as server:
        assert server.httpd.server_address[0] == LOOPBACK
        url = server.url()
        assert url.startswith(f"http://{LOOPBACK}:") and "url=http%3A%2F%2F127.0.0.1" in url
        with urllib.request.urlopen(server.origin + "/") as r:  # lbw view's page is quiet too
            page = r.read().decode()
            assert "re_viewer.js" in page and "tel.rerun.io" in page and "fonts.googleapis" not in page
            assert "check_for_updates_on_startup: false" in page
        with urllib.request.urlopen(server.origin + "/re_viewer_bg.wasm") as r:
            assert r.headers["Content-Type"] == "application/wasm" and r.read(4) == b"\0asm"
        with urllib.request.urlopen(f"{server.origin}/recordings/{path.name}") as r:
            assert r.read() == path.read_bytes()
        with pytest.raises(urllib.error.HTTPError):
            urllib.request.urlopen(server.origin + "/recordings/../../etc/passwd")


def test_assign_slots_keeps_tracks_and_fills_nearest_first() -> None:
    assert assign_slots([None, None], {7: 30.0, 3: 10.0, 9: 20.0}) == [3, 9]
    assert assign_slots([3, 9], {9: 5.0, 7: 30.0, 4: 1.0}) == [4, 9]
    assert assign_slots([4, 9], {}) == [None, None]


@pytest.fixture(scope="module")
def drive_data(tmp_path_factory):
    runs = tmp_path_factory.mktemp("runs")
    mp = pytest.MonkeyPatch()
    mp.setenv("LBW_RUNS_DIR", str(runs))
    cfg = CollectConfig(drive=DriveConfig(town="Town01", minutes=0.25, seed=3, traffic=Traffic.DENSE))
    yield read_dataset(collect(cfg).path)
    mp.undo()


def test_drive_recording_holds_watched_bevs_and_refurbished_waypoints(drive_data, tmp_path) -> None:
    model = save_checkpoint(tmp_path / "ego", _untrained(), BevConfig(), {"variant": "ego"})
    cfg = streams.RecordConfig(drive_seconds=5.0)
    path = record_drive(drive_data, tmp_path / "drive.rrd", cfg, ego_model=model)
    assert rrd_verify(path)[0]
    info = read_recording(path)
    assert info.entities["/ego/bev"].rows == 50
    watched = [e for e in info.entities if e.startswith("/watched/0/")]
    assert {"/watched/0/bev", "/watched/0/visibility", "/watched/0/bev/waypoints/observed"} <= set(watched)
    observed = component_values(path, "/watched/0/bev/waypoints/observed", "Points2D:positions")
    refurbished = component_values(path, "/watched/0/bev/waypoints/refurbished", "Points2D:positions")
    assert observed and sorted(observed) == sorted(refurbished)
    # beta = 0.5 of an untrained model's guess: the refurbished labels differ from the observed ones
    f = min(observed)
    assert observed[f].shape == (2 * 5,) and not np.allclose(observed[f], refurbished[f])


def test_collect_record_writes_the_drive_next_to_the_dataset(drive_data, monkeypatch) -> None:
    monkeypatch.setenv("LBW_RUNS_DIR", str(drive_data.path.parent.parent))
    args = ["collect", "--town", "Town01", "--minutes", "0.25", "--seed", "3", "--traffic", "dense"]
    result = runner.invoke(app, [*args, "--record", "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout.strip().splitlines()[-1])
    assert out["reused"] and out["recording"] == str(drive_data.path / "drive.rrd")
    assert out["recording_bytes"] == (drive_data.path / "drive.rrd").stat().st_size
    assert 0 < out["recording_mb_per_min"] < 50
    assert read_recording(drive_data.path / "drive.rrd").entities["/ego/bev"].rows == 150  # all 15 s


@pytest.mark.browser
def test_web_viewer_shows_bev_waypoints_and_visibility(episode, tmp_path) -> None:
    """``lbw view`` in headless Chromium: the BEV, waypoint and visibility colours are on screen."""
    pytest.importorskip("playwright")
    if not any(shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome")):
        pytest.skip("no Chromium on PATH")
    import cv2

    png = tmp_path / "viewer.png"
    script = Path(__file__).resolve().parents[2] / "scripts" / "screenshot_viewer.py"
    cmd = [sys.executable, str(script), str(episode[0]), "--out", str(png), "--port", str(free_port())]
    done = subprocess.run(
        cmd + ["--wait", "30", "--seek", "0.5"], capture_output=True, text=True, timeout=400
    )
    assert done.returncode == 0, done.stdout + done.stderr
    img = cv2.imread(str(png))[:, :, ::-1].astype(int)

    def pixels(color: tuple[int, int, int]) -> int:
        return int((np.abs(img - np.array(color)).sum(-1) <= 6).sum())

    assert pixels(streams.BEV_COLORS[Channel.ROAD]) > 2000  # the ego BEV
    assert pixels(streams.VISIBILITY_COLORS[1]) > 5000 and pixels(streams.VISIBILITY_COLORS[0]) > 1000
    assert pixels(streams.WAYPOINT_COLOR) > 50  # predicted waypoints
    assert pixels(streams.EGO_COLOR) > 20  # the ego in the world views
