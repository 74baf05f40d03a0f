"""The benchmark runner: cached, resumable, and the same results whatever the worker count."""

from __future__ import annotations

import pytest
import torch

from lbw.bench import runner
from lbw.bench.runner import BenchConfig, BenchError, bench, bench_path, is_done
from lbw.bev.render import BevConfig
from lbw.model.checkpoint import save_checkpoint
from lbw.model.waypoint_net import ModelConfig, WaypointNet


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    torch.manual_seed(0)
    bev = BevConfig()
    model = WaypointNet(ModelConfig.for_bev(bev))
    return save_checkpoint(tmp_path_factory.mktemp("model") / "m", model, bev, {"variant": "test"})


def test_expert_bench_is_stored_reused_and_resumed(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("LBW_RUNS_DIR", str(tmp_path))
    config = BenchConfig(model="expert", suite="nc-empty", episodes=2, max_seconds=4.0)
    assert not is_done(config)
    first = bench(config)
    assert not first.reused and first.meta["summary"]["episodes"] == 2 and is_done(config)
    files = sorted((bench_path(config) / "episodes").glob("*.json"))
    assert [f.stem for f in files] == ["nc-empty-Town02-r00-s0", "nc-empty-Town02-r00-s1"]
    stamps = [f.stat().st_mtime_ns for f in files]
    monkeypatch.setattr(runner, "code_version", lambda: {"commit": "a later checkout"})
    again = bench(config)
    assert again.reused and [f.stat().st_mtime_ns for f in files] == stamps  # nothing reran
    assert again.meta["code"] == first.meta["code"]  # the code that ran the episodes, not today's
    files[1].unlink()
    resumed = bench(config)
    assert not resumed.reused and resumed.meta["reused_episodes"] == 1
    assert [r.to_json() for r in resumed.episodes] == [r.to_json() for r in first.episodes]
    assert files[0].stat().st_mtime_ns == stamps[0]
    more = bench(BenchConfig(model="expert", suite="nc-empty", episodes=3, max_seconds=4.0))
    assert more.meta["reused_episodes"] == 2 and more.path == first.path  # one folder per suite


def test_learned_results_do_not_depend_on_workers(tmp_path, monkeypatch, model_file) -> None:
    monkeypatch.setenv("LBW_RUNS_DIR", str(tmp_path / "one"))
    config = BenchConfig(model=str(model_file), suite="nc-regular", episodes=3, max_seconds=3.0)
    one = bench(config, workers=1, batch=2)
    monkeypatch.setenv("LBW_RUNS_DIR", str(tmp_path / "two"))
    two = bench(config, workers=2, batch=3)
    assert not two.reused and two.meta["workers"] == 2
    assert [r.to_json() for r in one.episodes] == [r.to_json() for r in two.episodes]
    assert one.summary()["episodes"] == 3 and one.summary()["model"] == str(model_file)


def test_bench_errors_name_the_problem(tmp_path) -> None:
    with pytest.raises(BenchError, match="no model checkpoint"):
        bench(BenchConfig(model=str(tmp_path / "nothing"), suite="nc-empty"))
    with pytest.raises(ValueError, match="unknown suite"):
        bench(BenchConfig(model="expert", suite="nc-foggy"))


def test_record_first_records_only_the_first_episodes_once(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("LBW_RUNS_DIR", str(tmp_path))
    config = BenchConfig(model="expert", suite="nc-empty", episodes=3, max_seconds=2.0)
    plain = bench(config)
    assert all(r.recording is None for r in plain.episodes) and not is_done(config, record_first=1)
    recorded = bench(config, record_first=1)
    assert recorded.meta["reused_episodes"] == 2  # only the first episode ran again
    assert recorded.episodes[0].recording is not None and recorded.episodes[1].recording is None
    assert [r.outcome for r in recorded.episodes] == [r.outcome for r in plain.episodes]
    assert is_done(config, record_first=1) and bench(config, record_first=1).reused


def test_pool_progress_counts_only_this_runs_episodes(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("LBW_RUNS_DIR", str(tmp_path))
    folder = bench(BenchConfig(model="expert", suite="nc-empty", episodes=3, max_seconds=2.0)).path
    for f in sorted((folder / "episodes").glob("*.json"))[:2]:
        f.unlink()  # the third episode's file stays: not part of the next run
    seen: list[float] = []
    config = BenchConfig(model="expert", suite="nc-empty", episodes=2, max_seconds=2.0)
    bench(config, workers=2, on_progress=lambda f, m: seen.append(f))
    assert seen[0] == 0.0 and seen[-1] == 1.0 and max(seen) <= 1.0


def test_the_bench_key_names_the_model_by_its_content(tmp_path, model_file) -> None:
    torch.manual_seed(1)
    bev = BevConfig()
    other = save_checkpoint(
        tmp_path / "other", WaypointNet(ModelConfig.for_bev(bev)), bev, {"variant": "test"}
    )
    copy = tmp_path / "copy.pt"
    copy.write_bytes(model_file.read_bytes())

    def key(model) -> str:
        return BenchConfig(model=str(model), suite="nc-regular").key()

    keys = {key(model_file), key(other), key("expert"), key("oracle")}
    assert len(keys) == 4  # two checkpoints, the expert and the oracle: four folders
    assert key(copy) == key(model_file)  # a copied model keeps its results
    base = BenchConfig(model="expert", suite="nc-regular")
    assert (
        len(
            {
                base.key(),
                BenchConfig("expert", "nc-dense").key(),
                BenchConfig("expert", "nc-regular", seed=1).key(),
                BenchConfig("expert", "nc-regular", town="Town01").key(),
            }
        )
        == 4
    )
    assert BenchConfig("expert", "nc-regular", episodes=3).key() == base.key()  # first N share
