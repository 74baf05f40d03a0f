"""The benchmark runner, fast: what ``bench`` runs, reuses, reports and writes, with the episodes
themselves played by a stand-in.

``lbw.bench.episode.run_episodes`` is replaced by :class:`runner_fakes.Episodes`, which returns a
hand-built result for each episode it is given; the policies, the process pool and the clocks are
stand-ins too. The slow tests in tests/bench/test_bench.py run real episodes in real worker
processes."""

from __future__ import annotations

import concurrent.futures
import json
import time

import pytest
import torch
from runner_fakes import SPECS, Bench, Clock, Episodes, FakeExecutor, _config, _record, result_for

from lbw.bench import episode, runner
from lbw.bench.runner import BenchConfig, BenchError, bench, bench_path, is_done, stored_episodes
from lbw.bench.summary import summarize
from lbw.code_versions import CODE_VERSIONS
from lbw.control.pid import ControllerConfig


@pytest.fixture
def world(tmp_path, monkeypatch) -> Bench:
    """A fresh runs folder and stand-ins for everything ``bench`` starts."""
    monkeypatch.setenv("LBW_RUNS_DIR", str(tmp_path / "runs"))
    episodes = Episodes()
    monkeypatch.setattr(episode, "run_episodes", episodes)
    from lbw.control import agent, policy

    made: list[tuple] = []

    class Expert:
        def __init__(self) -> None:
            made.append(("expert",))

    class Oracle:
        def __init__(self, controller=None) -> None:
            made.append(("oracle",) + ((controller,) if controller else ()))

    class Agent:
        def __init__(self, file, controller=None) -> None:
            made.append(("agent", file) + ((controller,) if controller else ()))

    monkeypatch.setattr(policy, "ExpertPolicy", Expert)
    monkeypatch.setattr(policy, "OraclePolicy", Oracle)
    monkeypatch.setattr(agent, "LearnedAgent", Agent)
    FakeExecutor.made = []
    monkeypatch.setattr(runner, "ProcessPoolExecutor", FakeExecutor)
    waits: list = []

    def wait(fs, timeout=None):
        waits.append(timeout)
        return concurrent.futures.wait(fs, timeout=timeout)

    monkeypatch.setattr(runner, "wait", wait)
    monkeypatch.setattr(runner, "code_version", lambda: {"commit": "now"})
    b = Bench(
        runs=tmp_path / "runs",
        episodes=episodes,
        policies=made,
        pools=FakeExecutor.made,
        waits=waits,
        progress=[],
        monkeypatch=monkeypatch,
        Expert=Expert,
        Oracle=Oracle,
        Agent=Agent,
    )
    b.clock = lambda perf=(100.0, 112.3456), wall=0.0: monkeypatch.setattr(
        runner, "time", Clock(list(perf), wall)
    )
    b.clock()
    threads = torch.get_num_threads()
    yield b
    torch.set_num_threads(threads)


# -- bench -----------------------------------------------------------------------------------------------


def test_a_fresh_bench_plays_every_episode_in_this_process(world) -> None:
    config = _config()
    result = bench(config, on_progress=_record(world))
    folder = world.runs / "bench" / config.key()
    assert world.episodes.ran == [[s.id for s in SPECS[:3]]]
    (call,) = world.episodes.calls
    assert (call["batch"], call["seed"], call["max_seconds"], call["extra"]) == (8, 0, 4, {})
    assert call["threads"] == 1 and call["policy"].__class__ is world.Expert
    assert world.policies == [("expert",)] and world.pools == []  # one worker: no pool
    assert world.progress == [
        (0.0, "0/3 episodes done"),
        (1 / 3, "1/3 episodes done"),
        (2 / 3, "2/3 episodes done"),
        (1.0, "3/3 episodes done"),
        (1.0, "done"),
    ]
    expected = [result_for(s) for s in SPECS[:3]]
    assert result.path == folder and result.episodes == expected and result.reused is False
    assert result.meta == {
        "format": "lbw-bench",
        "version": CODE_VERSIONS["episode"],
        "key": config.key(),
        "config": {
            "model": "expert",
            "suite": "nc-empty",
            "town": None,
            "seed": 0,
            "episodes": 3,
            "max_seconds": 4.0,
        },
        "town": "Town02",
        "code": {"commit": "now"},
        "summary": summarize(expected),
        "reused_episodes": 0,
        "wall_s": 12.3,
        "workers": 1,
    }
    assert json.loads((folder / "meta.json").read_text()) == result.meta
    assert sorted(p.name for p in (folder / "episodes").iterdir()) == [f"{s.id}.json" for s in SPECS[:3]]


def test_a_bench_that_ran_reuses_everything_and_keeps_its_code(world) -> None:
    config = _config()
    first = bench(config)
    world.monkeypatch.setattr(runner, "code_version", lambda: {"commit": "later"})
    world.clock(perf=(7.0, 7.25))
    again = bench(config, workers=2, on_progress=_record(world))
    assert world.episodes.ran == [[s.id for s in SPECS[:3]]] and world.policies == [("expert",)]
    assert again.reused is True and world.pools == []
    assert again.meta == {**first.meta, "reused_episodes": 3, "wall_s": 0.2}  # the code that ran them
    assert json.loads((again.path / "meta.json").read_text()) == first.meta  # nothing new to say
    assert world.progress == [(1.0, "3/3 episodes done"), (1.0, "done")]
    fewer = bench(_config(2))
    assert fewer.path == first.path and fewer.reused and fewer.episodes == first.episodes[:2]


def test_an_interrupted_bench_resumes(world) -> None:
    config = _config()
    bench(config)
    (bench_path(config) / "episodes" / f"{SPECS[1].id}.json").unlink()
    world.monkeypatch.setattr(runner, "code_version", lambda: {"commit": "later"})
    resumed = bench(config, on_progress=_record(world))
    assert world.episodes.ran[1:] == [[SPECS[1].id]]
    assert world.progress == [(2 / 3, "2/3 episodes done"), (1.0, "3/3 episodes done"), (1.0, "done")]
    assert resumed.meta["reused_episodes"] == 2 and resumed.meta["code"] == {"commit": "later"}
    assert json.loads((resumed.path / "meta.json").read_text()) == resumed.meta
    assert not resumed.reused and resumed.episodes == [result_for(s) for s in SPECS[:3]]


def test_record_first_reruns_only_the_first_episodes_without_a_recording(world) -> None:
    config = _config()
    bench(config)
    recorded = bench(config, record_first=1)
    folder = bench_path(config)
    assert world.episodes.ran[1:] == [[SPECS[0].id]]
    assert world.episodes.calls[1]["extra"] == {"record_dir": folder / "recordings"}
    assert recorded.meta["reused_episodes"] == 2
    assert recorded.episodes[0].recording == str(folder / "recordings" / f"{SPECS[0].id}.rrd")
    assert recorded.episodes[1].recording is None
    assert bench(config, record_first=1).reused and bench(config, record_first=-1).reused
    assert len(world.episodes.calls) == 2
    everything = bench(config, record=True)
    assert world.episodes.ran[2:] == [[s.id for s in SPECS[:3]]] and everything.meta["reused_episodes"] == 0


def test_one_worker_records_its_first_episodes_and_plays_the_rest(world) -> None:
    config = _config()
    bench(config, record_first=2, batch=3)
    folder = bench_path(config)
    assert [(c["ids"], c["extra"], c["batch"]) for c in world.episodes.calls] == [
        ([SPECS[0].id, SPECS[1].id], {"record_dir": folder / "recordings"}, 3),
        ([SPECS[2].id], {}, 3),
    ]
    assert is_done(config, record_first=2) and not is_done(config, record_first=3)


def test_a_pool_shares_the_episodes_among_its_workers(world) -> None:
    config = _config()
    world.clock(wall=time.time() - 60.0)  # the pool started before any file was written
    result = bench(config, workers=2, batch=5, on_progress=_record(world))
    (pool,) = world.pools
    assert pool.max_workers == 2 and pool.mp_context.get_start_method() == "spawn"
    folder = str(bench_path(config))
    assert pool.submitted == [
        (config, [SPECS[0], SPECS[2]], folder, 5, frozenset()),
        (config, [SPECS[1]], folder, 5, frozenset()),
    ]
    assert world.waits == [1.0]  # progress once a second
    assert world.progress == [(0.0, "0/3 episodes done"), (1.0, "3/3 episodes done"), (1.0, "done")]
    assert result.meta["workers"] == 2 and result.episodes == [result_for(s) for s in SPECS[:3]]
    assert [c["threads"] for c in world.episodes.calls] == [1, 1]


def test_pool_progress_counts_this_runs_episodes_written_since_it_started(world) -> None:
    config = _config()
    bench(config)
    for spec in SPECS[1:3]:
        (bench_path(config) / "episodes" / f"{spec.id}.json").unlink()
    world.clock(wall=time.time() + 3600.0)  # nothing written since: only the reused episode counts
    bench(config, workers=4, on_progress=_record(world))
    assert world.pools[0].max_workers == 2  # no more workers than episodes
    assert world.progress == [(1 / 3, "1/3 episodes done"), (1 / 3, "1/3 episodes done"), (1.0, "done")]


def test_no_workers_means_one(world) -> None:
    bench(_config(), workers=0)
    assert world.pools == [] and len(world.episodes.calls) == 1


def test_episodes_that_did_not_finish_are_named(world) -> None:
    world.episodes.silent = True
    config = _config(6)
    with pytest.raises(BenchError) as err:
        bench(config)
    ids = ", ".join(s.id for s in config.specs()[:5])
    assert str(err.value) == f"{bench_path(config)}: episodes {ids} did not finish"
    assert not (bench_path(config) / "meta.json").exists()


def test_threads_are_restored_when_an_inline_run_fails(world) -> None:
    torch.set_num_threads(2)

    def boom(*a, **k):
        raise RuntimeError("boom")

    world.monkeypatch.setattr(episode, "run_episodes", boom)
    with pytest.raises(RuntimeError, match="boom"):
        bench(_config())
    assert torch.get_num_threads() == 2


def test_stored_episodes_and_is_done(world) -> None:
    config = _config()
    assert stored_episodes(config) == [None, None, None] and not is_done(config)
    bench(config)
    assert stored_episodes(config) == [result_for(s) for s in SPECS[:3]]
    assert is_done(config) and not is_done(config, record_first=1)
    (bench_path(config) / "episodes" / f"{SPECS[2].id}.json").unlink()
    assert stored_episodes(config)[2] is None and not is_done(config)
    assert not is_done(BenchConfig("/no/such/model", "nc-empty"))


def test_the_policy_of_each_kind_of_model(world, tmp_path) -> None:
    assert isinstance(runner._policy(BenchConfig("expert", "nc-empty")), world.Expert)
    assert isinstance(runner._policy(BenchConfig("oracle", "nc-empty")), world.Oracle)
    (tmp_path / "model.pt").write_bytes(b"x")
    assert isinstance(runner._policy(BenchConfig(str(tmp_path), "nc-empty")), world.Agent)
    assert world.policies == [("expert",), ("oracle",), ("agent", tmp_path / "model.pt")]
    tuned = ControllerConfig(lookahead_min=4.0)
    runner._policy(BenchConfig("oracle", "nc-empty", controller=tuned))
    runner._policy(BenchConfig(str(tmp_path), "nc-empty", controller=tuned))
    assert world.policies[3:] == [("oracle", tuned), ("agent", tmp_path / "model.pt", tuned)]


def test_a_worker_plays_its_share_with_one_thread(world, tmp_path) -> None:
    (tmp_path / "episodes").mkdir()
    done: list[int] = []
    config = BenchConfig("oracle", "nc-empty", seed=4, max_seconds=2.5)
    n = runner._run_share(config, SPECS[:2], str(tmp_path), 6, frozenset(), lambda: done.append(1))
    assert n == 2 and done == [1, 1] and torch.get_num_threads() == 1
    (call,) = world.episodes.calls
    assert (call["batch"], call["seed"], call["max_seconds"], call["threads"]) == (6, 4, 2.5, 1)
    assert world.policies == [("oracle",)]
    assert runner._read_episode(tmp_path / "episodes" / f"{SPECS[1].id}.json") == result_for(SPECS[1])
