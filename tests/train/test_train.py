"""Training: the loss falls, refurbishment's limits, caching, LAV's loss, the ``lbw train`` CLI.
Real networks on collected data, on their configs' one thread (TrainConfig.threads)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from lbw.cli import app
from lbw.data.collect import CollectConfig, collect
from lbw.data.drive import DriveConfig
from lbw.data.samples import LBW
from lbw.data.store import read_dataset
from lbw.data.torch_dataset import BevDataset, Source
from lbw.model.checkpoint import load_checkpoint
from lbw.model.waypoint_net import ModelConfig, WaypointNet
from lbw.sim.world_types import Traffic
from lbw.train.bc import (
    TrainConfig,
    Variant,
    WatchedLoss,
    dataset_bev,
    model_key,
    predict,
    refurbished_labels,
    train,
    waypoint_losses,
)

TINY = CollectConfig(drive=DriveConfig(town="Town01", minutes=0.25, seed=3, traffic=Traffic.DENSE))
FAST = TrainConfig(variant=Variant.LBW, epochs=2, batch_size=16, lr=3e-3)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    runs = tmp_path_factory.mktemp("runs")
    mp = pytest.MonkeyPatch()
    mp.setenv("LBW_RUNS_DIR", str(runs))
    yield runs
    mp.undo()


@pytest.fixture(scope="module")
def data(runs):
    return read_dataset(collect(TINY).path)


def test_loss_falls_within_a_few_dozen_steps(data) -> None:
    result = train(FAST, data)
    curve = result.meta["loss_curve"]
    assert result.meta["steps"] >= 30 and len(curve) >= 3
    assert curve[-1] < 0.7 * curve[0], curve
    assert result.meta["train_samples"] == len(data.samples)
    again = train(FAST, data)
    assert again.reused and again.path == result.path
    assert not train(replace(FAST, seed=1), data).reused
    ckpt = load_checkpoint(result.checkpoint)
    assert ckpt.config.fusion == "none" and ckpt.extra["variant"] == "lbw"


def test_same_seed_same_model(data, runs, monkeypatch, tmp_path) -> None:
    first = load_checkpoint(train(FAST, data).checkpoint).model.state_dict()
    monkeypatch.setenv("LBW_RUNS_DIR", str(tmp_path))  # force a retrain elsewhere
    second = load_checkpoint(train(FAST, data).checkpoint).model.state_dict()
    assert all(torch.equal(first[k], second[k]) for k in first)


def _ego_model(data) -> WaypointNet:
    torch.manual_seed(0)
    return WaypointNet(ModelConfig.for_bev(dataset_bev(data))).eval()


def test_refurbishment_limits(data) -> None:
    """beta = 1 keeps the observed labels, beta = 0 gives the ego model's predictions."""
    ds = BevDataset(data, Source.BOTH, augment=None, wp_noise=0.3, seed=0, bev=dataset_bev(data))
    model = _ego_model(data)
    rows, keep = refurbished_labels(model, ds, 1.0, torch.device("cpu"))
    assert np.array_equal(rows, np.nonzero(data.samples.source == LBW)[0])
    assert np.allclose(keep, ds.waypoints[rows])
    _, ego = refurbished_labels(model, ds, 0.0, torch.device("cpu"))
    view = BevDataset(data, Source.LBW, augment=None, bev=dataset_bev(data))
    assert np.allclose(ego, predict(model, view, torch.device("cpu")), atol=1e-6)
    _, half = refurbished_labels(model, ds, 0.5, torch.device("cpu"))
    assert np.allclose(half, 0.5 * keep + 0.5 * ego, atol=1e-6)
    ds.relabel(rows, ego)
    lbw_items = [i for i, r in enumerate(ds.rows) if data.samples.source[r] == LBW][:3]
    for i in lbw_items:
        assert torch.allclose(ds[i]["waypoints"], torch.from_numpy(ego[np.searchsorted(rows, ds.rows[i])]))


def test_a_refurbished_model_trains_on_the_refurbished_labels(data, monkeypatch) -> None:
    """What the training loop is given: the LbW labels blended with the ego model's predictions
    (refurbished_labels, checked on its own above), the ego labels as they were."""
    from lbw.train import bc

    cfg = replace(FAST, variant=Variant.LBW_LATE, refurbish=0.25, wp_noise=0.5, epochs=1, seed=4)
    seen: list[np.ndarray] = []
    fit = bc._fit
    monkeypatch.setattr(
        bc,
        "_fit",
        lambda model, dataset, *a: (seen.append(dataset.waypoints.copy()), fit(model, dataset, *a))[1],
    )
    assert not train(cfg, data).reused
    (trained_on,) = seen[-1:]
    bev = dataset_bev(data)
    observed = BevDataset(
        data, cfg.variant.source, cfg.augment, cfg.wp_noise, cfg.seed, bev, keep_stopped=cfg.keep_stopped
    )
    ego = load_checkpoint(train(cfg.ego_stage(), data).checkpoint).model
    rows, expected = refurbished_labels(ego, observed, 0.25, torch.device("cpu"))
    assert len(rows) > 0 and np.allclose(trained_on[rows], expected, atol=1e-5)
    assert not np.allclose(trained_on[rows], observed.waypoints[rows], atol=1e-3)
    others = np.setdiff1d(np.arange(len(trained_on)), rows)
    assert np.array_equal(trained_on[others], observed.waypoints[others])


def test_the_training_curve_is_reported_as_it_grows(data) -> None:
    """What a job's live curve shows: each report extends the last, the final one is what the
    model's meta.json keeps; a refurbished model's ego stage reports as its own stage first."""
    reports: list[dict] = []
    cfg = replace(FAST, variant=Variant.LBW_LATE, refurbish=0.5, epochs=2, seed=8)
    result = train(cfg, data, on_curve=reports.append)
    stages = [r["stage"] for r in reports]
    assert stages[0] == "ego model" and stages[-1] == "model"
    assert stages == sorted(stages)  # the ego stage's reports all come before the model's
    own = [r for r in reports if r["stage"] == "model"]
    for before, after in zip(own, own[1:], strict=False):
        assert after["loss_curve"][: len(before["loss_curve"])] == before["loss_curve"]
        assert len(after["history"]) >= len(before["history"])
    assert own[-1]["loss_curve"] == result.meta["loss_curve"] and own[-1]["history"] == result.meta["history"]
    assert own[-1]["epochs"] == 2 and own[-1]["loss_curve_every"] == 10
    assert own[-1]["steps_total"] == result.meta["steps"]
    reports.clear()
    assert train(cfg, data, on_curve=reports.append).reused and reports == []  # nothing trained


def test_refurbished_training_reuses_the_ego_model(data) -> None:
    cfg = replace(FAST, variant=Variant.LBW_LATE, refurbish=0.5, wp_noise=0.5, epochs=1)
    result = train(cfg, data)
    ego = train(cfg.ego_stage(), data)
    assert ego.reused and result.meta["refurbish"]["ego_model"] == str(ego.path)
    assert result.meta["refurbish"]["mean_label_change_m"] > 0
    assert load_checkpoint(result.checkpoint).config.fusion == "late"


def test_fine_tuning_starts_from_the_init_model(data) -> None:
    base = train(FAST, data)
    tuned_cfg = replace(FAST, epochs=1, init=base.path.name)
    assert model_key(tuned_cfg, data, None) != model_key(FAST, data, None)
    tuned = train(tuned_cfg, data)
    assert not tuned.reused and tuned.path != base.path
    # it starts where the base model ended, not where a fresh network starts
    assert tuned.meta["loss_curve"][0] < 0.8 * base.meta["loss_curve"][0]
    with pytest.raises(ValueError, match="no model 'nothing' to fine-tune from"):
        train(replace(FAST, init="nothing"), data)
    with pytest.raises(ValueError, match="another network"):
        train(replace(FAST, variant=Variant.LBW_LATE, init=base.path.name), data)
    with pytest.raises(
        ValueError, match=f"needs an init model that was refurbished itself.*{base.path.name}"
    ):
        train(replace(FAST, refurbish=0.5, init=base.path.name), data)


def test_a_refurbished_model_fine_tunes_with_a_fine_tuned_ego_model(data) -> None:
    """Table 3 on Town03: the refurbished model is fine-tuned on new data whose LbW labels the
    ego model that refurbished it, fine-tuned on the same data, relabels."""
    cfg = replace(FAST, variant=Variant.LBW_LATE, refurbish=0.5, wp_noise=0.5, epochs=1)
    town01 = train(cfg, data)
    town01_ego = train(cfg.ego_stage(), data)
    tuned_cfg = replace(cfg, init=town01.path.name, sample_budget=200)
    tuned = train(tuned_cfg, data)
    tuned_ego = train(replace(cfg.ego_stage(), init=town01_ego.path.name, sample_budget=200), data)
    assert tuned_ego.reused and tuned.meta["refurbish"]["ego_model"] == str(tuned_ego.path)
    assert tuned_ego.meta["config"]["init"] == town01_ego.path.name
    assert tuned.meta["config"]["init"] == town01.path.name


def test_lav_loss_is_the_best_head_for_watched_vehicles() -> None:
    pred = torch.zeros(2, 4, 5, 2)
    pred[:, 2] = 1.0  # head 2 matches the labels exactly
    batch = {
        "waypoints": torch.ones(2, 5, 2),
        "command": torch.tensor([0, 0]),
        "source": torch.tensor([0, 1]),  # an ego sample, an LbW sample
    }
    inferred = waypoint_losses(pred, batch, WatchedLoss.INFERRED)
    lav = waypoint_losses(pred, batch, WatchedLoss.MIN_OVER_COMMANDS)
    assert torch.allclose(inferred, torch.tensor([1.0, 1.0]))
    assert torch.allclose(lav, torch.tensor([1.0, 0.0]))  # the ego sample keeps its command


def test_speed_head_learns_the_speed_and_dropout_hides_it(data) -> None:
    """With ``speed_loss`` the network grows a head that reads the current speed off the BEV
    features, and training brings its error down; with ``speed_dropout`` the model is another one
    (the speed input is hidden from some samples)."""
    # 8 epochs: on 4 the head beat the mean speed for 1 of 6 seeds x thread counts (by luck, on
    # the 2 threads this test used to train with), on 8 for all 6 (error 0.79-1.14 m/s vs 1.81)
    cfg = replace(FAST, variant=Variant.EGO, speed_input=True, speed_loss=1.0, epochs=8)
    result = train(cfg, data)
    model = load_checkpoint(result.checkpoint).model
    assert model.config.speed_input and model.config.speed_head
    view = BevDataset(data, Source.EGO, augment=None, bev=dataset_bev(data))
    batch = next(iter(view.loader(256, shuffle=False)))
    speed = batch["speed"]
    with torch.no_grad():
        err = (model.predicted_speed(model.encode(batch["bev"], batch["visibility"])) - speed).abs().mean()
    assert float(err) < float((speed - speed.mean()).abs().mean())  # better than the mean speed
    plain = train(replace(FAST, variant=Variant.EGO), data)
    assert not load_checkpoint(plain.checkpoint).model.config.speed_head
    dropped = train(replace(cfg, speed_loss=0.0, speed_dropout=0.5), data)
    assert dropped.path != result.path and not load_checkpoint(dropped.checkpoint).model.config.speed_head
    with pytest.raises(ValueError, match="no speed head"):
        load_checkpoint(dropped.checkpoint).model.predicted_speed(torch.zeros(1, 96, 6, 6))


def test_validation_is_held_out_town01() -> None:
    """No design choice may read the test towns: the validation drive is the training town under
    a data seed no training collection of the pipeline uses."""
    from lbw.pipeline import DATA_SEED
    from lbw.train.bc import VALIDATION

    assert VALIDATION.drive.town == "Town01" and VALIDATION.drive.seed != DATA_SEED


def test_config_errors() -> None:
    with pytest.raises(ValueError, match="speed input"):
        TrainConfig(speed_loss=0.1)
    with pytest.raises(ValueError, match="speed_dropout"):
        TrainConfig(speed_input=True, speed_dropout=1.0)
    with pytest.raises(ValueError, match="beta"):
        TrainConfig(refurbish=1.5)
    with pytest.raises(ValueError, match="ego variant"):
        TrainConfig(variant=Variant.EGO, refurbish=0.5)
    with pytest.raises(ValueError, match="wp_noise"):
        TrainConfig(wp_noise=-1)


def test_cli_train_json_and_errors(data, monkeypatch) -> None:
    runner = CliRunner()
    args = ["train", "--variant", "ego", "--data", str(data.path), "--epochs", "1", "--val", str(data.path)]
    out = runner.invoke(app, [*args, "--seed", "4", "--json"])
    assert out.exit_code == 0, out.output
    summary = json.loads(out.stdout.strip().splitlines()[-1])
    for key in ("model", "variant", "train_samples", "epochs", "samples_per_s", "wall_s", "val_l1"):
        assert key in summary
    assert summary["variant"] == "ego" and summary["epochs"] == 1 and summary["val_l1"] > 0
    assert summary["samples_requested"] is None  # epochs given, no sample budget
    assert summary["samples_trained"] == summary["train_samples"]
    budget = runner.invoke(app, [*args[:-4], "--samples", "3", "--val", str(data.path), "--json"])
    assert budget.exit_code == 0, budget.output
    rounded = json.loads(budget.stdout.strip().splitlines()[-1])
    per_epoch = rounded["samples_trained"] // rounded["epochs"]
    assert rounded["samples_requested"] == 3
    assert rounded["samples_trained"] >= 3 > rounded["samples_trained"] - per_epoch  # whole epochs
    bad = runner.invoke(app, ["train", "--variant", "nope", "--data", str(data.path)])
    assert bad.exit_code == 2 and "unknown variant" in bad.output
    missing = runner.invoke(app, ["train", "--variant", "ego", "--data", "/no/such/dataset"])
    assert missing.exit_code == 2 and "not a dataset folder" in missing.output
    two = runner.invoke(app, [*args, "--seed", "4", "--threads", "2", "--json"])  # another model
    assert two.exit_code == 0, two.output
    two_summary = json.loads(two.stdout.strip().splitlines()[-1])
    assert two_summary["model"] != summary["model"] and not two_summary["reused"]
    assert json.loads((Path(two_summary["model"]).parent / "meta.json").read_text())["config"]["threads"] == 2
    no_threads = runner.invoke(app, [*args, "--threads", "0"])
    assert no_threads.exit_code == 2 and "--threads must be >= 1" in no_threads.output
    beta = runner.invoke(app, ["train", "--variant", "lbw", "--data", str(data.path), "--refurbish", "2"])
    assert beta.exit_code == 2 and "beta" in beta.output
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    models = sorted((Path(summary["model"]).parent.parent).iterdir())
    no_gpu = runner.invoke(app, [*args, "--device", "cuda"])
    assert no_gpu.exit_code == 2 and "this machine has no CUDA device" in no_gpu.output
    unknown = runner.invoke(app, [*args, "--device", "gpu"])
    assert unknown.exit_code == 2 and "unknown --device 'gpu'" in unknown.output
    for flags, said in (
        (["--widths", "8,12,24"], "widths must be 4 channel counts"),
        (["--visibility-widths", "4,6,0,24"], "visibility_widths must be 4 channel counts"),
        (["--widths", "8;12"], "--widths takes comma-separated channel counts"),
    ):
        refused = runner.invoke(app, [*args, *flags])
        assert refused.exit_code == 2 and said in refused.output, (flags, refused.output)
    assert sorted((Path(summary["model"]).parent.parent).iterdir()) == models  # nothing written
    narrow = runner.invoke(app, [*args, "--seed", "4", "--widths", "8,12,24,48", "--json"])
    assert narrow.exit_code == 0, narrow.output
    narrow_model = Path(json.loads(narrow.stdout.strip().splitlines()[-1])["model"])
    assert narrow_model != Path(summary["model"])
    assert load_checkpoint(narrow_model).config.widths == (8, 12, 24, 48)  # the bench builds it so


def test_device_auto_picks_cuda_only_where_there_is_one() -> None:
    from lbw.train.bc import resolve_device

    want = "cuda" if torch.cuda.is_available() else "cpu"
    assert resolve_device("auto") == want
    assert resolve_device("cpu") == "cpu"
