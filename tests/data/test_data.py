"""Collection, the dataset store's errors, and the torch dataset (shapes, augmentation, noise).
The hidden-cause definitions themselves are tested on constructed scenes in test_hidden_cause.py."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

import lbw
from lbw.data.cause_metrics import hidden_cause_rows
from lbw.data.causes import Cause
from lbw.data.collect import CollectConfig, collect
from lbw.data.drive import DriveConfig, drive
from lbw.data.samples import EGO, LBW
from lbw.data.store import DATA_FILE, META_FILE, DatasetError, read_dataset
from lbw.data.torch_dataset import AugmentConfig, BevDataset
from lbw.geometry import local_to_world, world_to_local
from lbw.sim.world_types import DT, Traffic

CFG = CollectConfig(drive=DriveConfig(town="Town01", minutes=0.25, seed=3, traffic=Traffic.DENSE))


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    runs = tmp_path_factory.mktemp("runs")
    mp = pytest.MonkeyPatch()
    mp.setenv("LBW_RUNS_DIR", str(runs))
    result = collect(CFG)
    yield result
    mp.undo()


def test_collect_stores_samples_meta_and_is_reused(collected, monkeypatch) -> None:
    monkeypatch.setenv("LBW_RUNS_DIR", str(collected.path.parent.parent))
    meta = collected.meta
    assert not collected.reused and collected.path.name == CFG.key()
    c = meta["counts"]
    assert c["frames"] == 150 and c["ego_samples"] == 150 - 25 and c["lbw_samples"] > 0
    assert set(meta["estimation"]) >= {"command_accuracy", "speed_mae", "waypoint_ade", "bev_iou_visible"}
    est = meta["estimation"]  # floors on a real drive (docs/data.md: 0.994, 0.205 m/s, 0.110 m on 10 min)
    assert est["command_accuracy"] >= 0.95 and est["speed_mae"] <= 0.3 and est["waypoint_ade"] <= 0.25, est
    assert est["bev_iou_visible"] >= 0.6, est  # this drive: 0.987, 0.153 m/s, 0.115 m, 0.824
    assert meta["data_bytes"] == (collected.path / DATA_FILE).stat().st_size
    assert meta["code"]["package"] == lbw.__version__ and "commit" in meta["code"]
    again = collect(CFG)
    assert again.reused and again.meta == meta
    summary = again.summary()
    assert set(summary) >= {"dataset", "ego_samples", "lbw_samples", "lbw_per_ego", "wall_s", "bytes"}
    assert set(summary) >= {"lbw_brakes", "lbw_hidden_cause", "lbw_hidden_of_braking", "lbw_ahead_perceived"}
    causes = meta["causes"]
    assert 0 <= causes["lbw_hidden_cause"] <= causes["lbw_brakes"] <= 1
    assert causes["config"]["decel"] == 2.5  # the definitions' constants are stored with the data


def test_samples_are_consistent(collected) -> None:
    data = read_dataset(collected.path)
    s = data.samples
    ego = s.source == EGO
    # ego labels are the true future: the first waypoint is about 0.5 s of driving ahead
    ahead = s.waypoints[ego, 0, 0]
    np.testing.assert_allclose(ahead, s.speed[ego] * 0.5, atol=1.0)
    lbw = s.source == LBW
    assert (s.track[lbw] >= 0).all() and (s.track[ego] == -1).all()
    assert (s.exclude[lbw] >= 0).mean() > 0.8  # the watched car's own detection is known
    own = s.exclude[lbw][s.exclude[lbw] >= 0]
    assert (data.log.det_track[own] == s.track[lbw][s.exclude[lbw] >= 0]).all()
    err = np.linalg.norm(s.waypoints[lbw] - s.true_waypoints[lbw], axis=-1).mean()
    assert err < 0.5
    # why labels brake (lbw.data.hidden): stored per sample, consistent, and what the masks give
    assert (
        s.ahead_perceived.dtype == np.float16 and ((s.ahead_perceived >= 0) & (s.ahead_perceived <= 1)).all()
    )
    assert (s.hidden_cause == (s.brakes & (s.cause == Cause.NONE))).all()
    assert s.brakes[lbw].any()
    rows = hidden_cause_rows(data)
    assert (rows.rows == lbw).all() and (rows.hidden_cause == (s.hidden_cause & lbw)).all()
    assert (rows.braking == rows.hidden_cause | rows.perceived_cause).all()


def test_labels_are_the_simulators_future_half_a_second_apart(collected) -> None:
    """Every label's waypoint k is where the simulator had that car (k + 1) x 0.5 s later, seen
    from where it was: built here from the drive's truth, not from anything the extraction
    computed (its ``true_waypoints`` come from the same frame steps as the labels)."""
    _, truth = drive(CFG.drive)  # the same drive again: deterministic
    s = read_dataset(collected.path).samples
    steps = round(0.5 / DT) * np.arange(1, s.waypoints.shape[1] + 1)
    for source, tolerance in ((EGO, 0.05), (LBW, 0.5)):  # the ego knows its path; tracks are noisy
        m = np.flatnonzero((s.source == source) & s.truth_valid & (s.true_speed > 2.0))
        assert len(m) > 20
        v, t = s.true_index[m], s.frame[m]
        future = truth.pose[t[:, None] + steps[None, :], v[:, None], :2]
        here = truth.pose[t, v]
        expected = world_to_local(future.astype(np.float64), here.astype(np.float64))
        err = np.linalg.norm(s.waypoints[m] - expected, axis=-1)
        assert np.median(err) < tolerance, (source, np.median(err, axis=0))


def _copy(src: Path, dst: Path) -> Path:
    dst.mkdir()
    for name in (META_FILE, DATA_FILE):
        (dst / name).write_bytes((src / name).read_bytes())
    return dst


def test_reader_refuses_unknown_versions_and_truncated_files(collected, tmp_path) -> None:
    bad = _copy(collected.path, tmp_path / "version")
    meta = json.loads((bad / META_FILE).read_text())
    meta["version"] = 99
    (bad / META_FILE).write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="unsupported dataset version 99"):
        read_dataset(bad)
    meta["version"] = 2  # before the samples said why their labels brake
    (bad / META_FILE).write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="unsupported dataset version 2"):
        read_dataset(bad)
    cut = _copy(collected.path, tmp_path / "truncated")
    data = (cut / DATA_FILE).read_bytes()
    (cut / DATA_FILE).write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match="truncated"):
        read_dataset(cut)
    # even when meta.json is made to agree, the zip itself is unreadable
    meta = json.loads((cut / META_FILE).read_text())
    meta["data_bytes"] = len(data) // 2
    (cut / META_FILE).write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="unreadable"):
        read_dataset(cut)
    with pytest.raises(DatasetError, match="not a dataset folder"):
        read_dataset(tmp_path / "nowhere")
    (tmp_path / "garbled").mkdir()
    (tmp_path / "garbled" / META_FILE).write_text("{")
    with pytest.raises(DatasetError, match="not valid JSON"):
        read_dataset(tmp_path / "garbled")


def test_torch_dataset_items_augmentation_and_noise(collected) -> None:
    data = read_dataset(collected.path)
    plain = BevDataset(data, "both")
    item = plain[0]
    assert item["bev"].shape == (7, 96, 96) and item["visibility"].shape == (1, 96, 96)
    assert item["waypoints"].shape == (5, 2) and item["command"].dtype == torch.int64
    assert len(BevDataset(data, "ego")) + len(BevDataset(data, "lbw")) == len(plain)
    aug = BevDataset(data, "lbw", augment=AugmentConfig(), seed=1)
    a, b = aug[3], aug[3]
    assert torch.equal(a["bev"], b["bev"]) and torch.equal(a["waypoints"], b["waypoints"])  # reproducible
    aug.set_epoch(1)
    c = aug[3]
    assert not torch.equal(a["waypoints"], c["waypoints"])
    # labels move with the viewer: the augmented waypoints name the same world points, and the
    # BEV is rendered from the moved pose
    row = int(a["index"])
    s = data.samples
    aug.set_epoch(0)
    pose, wp = aug.viewpoint(row)
    np.testing.assert_allclose(
        local_to_world(wp, pose), local_to_world(s.waypoints[row], s.pose[row]), atol=1e-4
    )
    assert 0 < np.linalg.norm(pose[:2] - s.pose[row, :2]) <= 1.0 + 1e-9
    assert abs(pose[2] - s.pose[row, 2]) <= np.radians(5.0) + 1e-9
    assert torch.equal(a["bev"], torch.from_numpy(aug.render(row, pose)[:7].astype(np.float32)))
    noisy = BevDataset(data, "both", wp_noise=0.5, seed=2)
    diff = np.abs(noisy.waypoints - s.waypoints).sum(axis=(1, 2))
    assert (diff[s.source == EGO] == 0).all() and (diff[s.source == LBW] > 0).all()


def test_batched_fetch_equals_single_items(collected) -> None:
    ds = BevDataset(read_dataset(collected.path), "both", augment=AugmentConfig(), seed=4)
    batch = next(iter(ds.loader(batch_size=8, shuffle=True, seed=0)))
    assert batch["bev"].shape == (8, 7, 96, 96) and batch["waypoints"].shape == (8, 5, 2)
    rows = batch["index"].tolist()
    position = {int(r): i for i, r in enumerate(ds.rows)}
    for k, row in enumerate(rows):
        item = ds[position[row]]
        for key in ("bev", "visibility", "waypoints", "command", "source"):
            assert torch.equal(batch[key][k], item[key]), key


def test_relocated_drive_starts_segments_whose_tracks_never_share_an_id() -> None:
    from lbw.data.drive import drive

    log, truth = drive(DriveConfig(town="Town02", minutes=0.25, seed=1, relocate_every=5.0))
    assert list(np.unique(log.segment)) == [0, 1, 2]
    starts = np.flatnonzero(np.diff(log.segment)) + 1
    assert list(starts) == [50, 100] and truth.jumped[starts, 0].all()
    assert (np.linalg.norm(np.diff(log.ego_pose[:, :2], axis=0), axis=1)[starts - 1] > 3.0).all()
    seg = log.segment[log.det_frame()]
    tracked = log.det_track >= 0
    for k in (0, 1, 2):
        mine = set(log.det_track[tracked & (seg == k)])
        others = set(log.det_track[tracked & (seg != k)])
        assert mine and not mine & others
