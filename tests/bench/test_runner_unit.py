"""The benchmark runner, fast: its folder key, the stored episode files, and what ``bench`` runs,
reuses, reports and writes, with the episodes themselves played by a stand-in.

``lbw.bench.episode.run_episodes`` is replaced by :func:`fake_run_episodes`, which returns a
hand-built result for each episode it is given; the policies, the process pool and the clocks are
stand-ins too. The slow tests in tests/test_bench.py run real episodes in real worker processes.
"""

from __future__ import annotations

import concurrent.futures
import hashlib
import json
import os
import time
from concurrent.futures import Future
from types import SimpleNamespace

import pytest
import torch

from lbw.artifacts import config_dict, config_hash
from lbw.bench import episode, runner
from lbw.bench.episode import EpisodeResult, Outcome
from lbw.bench.runner import (
    BenchConfig,
    BenchError,
    BenchResult,
    bench,
    bench_path,
    is_done,
    stored_episodes,
)
from lbw.bench.suites import EpisodeSpec
from lbw.bench.summary import summarize
from lbw.control.pid import ControllerConfig

SPECS = [EpisodeSpec("nc-empty", "Town02", r, s) for r in range(2) for s in (0, 1)]  # the suite's first 4


def result_for(spec: EpisodeSpec, outcome: Outcome = Outcome.SUCCESS, recording: str | None = None):
    return EpisodeResult(
        episode=spec.id,
        suite=spec.suite,
        town=spec.town,
        route=spec.route,
        traffic_seed=spec.traffic_seed,
        outcome=outcome,
        reason=f"{outcome} in {spec.id}",
        steps=40 + spec.route,
        sim_seconds=4.0,
        route_length=120.0,
        route_completion=1.0 if outcome == Outcome.SUCCESS else 0.25,
        km_driven=0.12,
        recording=recording,
    )


class Episodes:
    """The stand-in for ``run_episodes``: what it was asked to run, and how."""

    def __init__(self) -> None:
        self.calls: list[dict] = []
        self.outcomes: dict[str, Outcome] = {}  # by episode id; default success
        self.silent = False  # finish nothing (a worker that died)

    def __call__(self, specs, policy, *, batch, seed, max_seconds, on_result, **extra):
        self.calls.append(
            dict(
                ids=[s.id for s in specs],
                policy=policy,
                batch=batch,
                seed=seed,
                max_seconds=max_seconds,
                extra=extra,
                threads=torch.get_num_threads(),
            )
        )
        out = []
        for spec in specs:
            recording = None
            if "record_dir" in extra:
                extra["record_dir"].mkdir(parents=True, exist_ok=True)
                recording = extra["record_dir"] / f"{spec.id}.rrd"
                recording.write_bytes(b"rrd")
                recording = str(recording)
            result = result_for(spec, self.outcomes.get(spec.id, Outcome.SUCCESS), recording)
            if not self.silent:
                on_result(result)
            out.append(result)
        return out

    @property
    def ran(self) -> list[list[str]]:
        return [c["ids"] for c in self.calls]


class FakeExecutor:
    """``ProcessPoolExecutor`` in this process: each share runs as it is submitted."""

    def __init__(self, max_workers=None, mp_context=None) -> None:
        self.max_workers, self.mp_context = max_workers, mp_context
        self.submitted: list[tuple] = []
        FakeExecutor.made.append(self)

    made: list[FakeExecutor] = []

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> bool:
        return False

    def submit(self, fn, *args):
        self.submitted.append(args)
        future: Future = Future()
        try:
            future.set_result(fn(*args))
        except Exception as exc:  # noqa: BLE001 - handed to the caller as a worker's would be
            future.set_exception(exc)
        return future


class Clock:
    """``perf_counter`` reads ``perf`` in turn, over and over (a bench reads it when it starts and
    when it ends); ``time`` is when a pool run starts."""

    def __init__(self, perf: list[float], wall: float) -> None:
        self.perf, self.wall, self.reads = list(perf), wall, 0

    def perf_counter(self) -> float:
        self.reads += 1
        return self.perf[(self.reads - 1) % len(self.perf)]

    def time(self) -> float:
        return self.wall


class Bench(SimpleNamespace):
    pass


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


def _config(n: int = 3, **kw) -> BenchConfig:
    return BenchConfig(model="expert", suite="nc-empty", episodes=n, max_seconds=4, **kw)


def _record(b: Bench):
    return lambda f, m: b.progress.append((f, m))


# -- the folder key -----------------------------------------------------------------------------


def _identity(model: str, **kw) -> dict:
    return {"model": model, "suite": "nc-regular", "town": "Town02", "seed": 0, "max_seconds": None, **kw}


def test_the_bench_key_of_the_expert_names_suite_town_seed_and_time_limit() -> None:
    base = BenchConfig("expert", "nc-regular")
    assert base.key() == config_hash(_identity("expert"), salt="bench-v2")
    assert BenchConfig("expert", "nc-regular", town="Town02", episodes=7).key() == base.key()
    assert BenchConfig("expert", "nc-regular", town="Town01", seed=3, max_seconds=4).key() == config_hash(
        _identity("expert", town="Town01", seed=3, max_seconds=4.0), salt="bench-v2"
    )
    assert (
        BenchConfig("expert", "nc-regular", max_seconds=4).key()
        == BenchConfig("expert", "nc-regular", max_seconds=4.0).key()
    )  # 4 s is 4.0 s
    assert BenchConfig("expert", "nc-dense").key() == config_hash(
        {**_identity("expert"), "suite": "nc-dense"}, salt="bench-v2"
    )


def test_the_bench_key_of_a_model_names_its_content_and_the_controller(tmp_path, monkeypatch) -> None:
    controller = config_dict(ControllerConfig())
    folder = tmp_path / "model"
    folder.mkdir()
    (folder / "model.pt").write_bytes(b"abc")
    copy = tmp_path / "copy.pt"
    copy.write_bytes(b"abc")
    expected = config_hash(
        _identity("ba7816bf8f01cfea", controller=controller), salt="bench-v2"
    )  # sha256("abc")
    assert BenchConfig(str(folder), "nc-regular").key() == expected
    assert BenchConfig(str(folder / "model.pt"), "nc-regular").key() == expected
    assert BenchConfig(str(copy), "nc-regular").key() == expected  # a copied model keeps its results
    copy.write_bytes(b"abd")
    other = hashlib.sha256(b"abd").hexdigest()[:16]
    assert BenchConfig(str(copy), "nc-regular").key() == config_hash(
        _identity(other, controller=controller), salt="bench-v2"
    )
    assert BenchConfig("oracle", "nc-regular").key() == config_hash(
        _identity("oracle", controller=controller), salt="bench-v2"
    )
    tuned = ControllerConfig(lookahead_min=4.0)  # a bench with another controller is another bench
    assert BenchConfig("oracle", "nc-regular", controller=tuned).key() == config_hash(
        _identity("oracle", controller=config_dict(tuned)), salt="bench-v2"
    )
    assert (
        BenchConfig("oracle", "nc-regular", controller=ControllerConfig()).key()
        == BenchConfig("oracle", "nc-regular").key()
    )
    monkeypatch.setattr(runner, "BENCH_VERSION", 3)
    assert BenchConfig("expert", "nc-regular").key() == config_hash(_identity("expert"), salt="bench-v3")


def test_a_missing_model_is_named() -> None:
    with pytest.raises(BenchError) as err:
        BenchConfig("/no/such/model", "nc-regular").key()
    assert str(err.value) == (
        "no model checkpoint at '/no/such/model' (give a model folder, a model.pt, 'expert' or 'oracle')"
    )


def test_the_model_file_of_a_folder_a_file_and_the_references(tmp_path) -> None:
    assert BenchConfig("expert", "nc-empty").model_file() is None
    assert BenchConfig("oracle", "nc-empty").model_file() is None
    (tmp_path / "model.pt").write_bytes(b"x")
    assert BenchConfig(str(tmp_path), "nc-empty").model_file() == tmp_path / "model.pt"
    assert BenchConfig(str(tmp_path / "model.pt"), "nc-empty").model_file() == tmp_path / "model.pt"
    (tmp_path / "empty").mkdir()
    with pytest.raises(BenchError, match="no model checkpoint"):
        BenchConfig(str(tmp_path / "empty"), "nc-empty").model_file()


def test_specs_are_the_suites_first_episodes() -> None:
    assert [s.id for s in _config(3).specs()] == [s.id for s in SPECS[:3]]
    assert len(BenchConfig("expert", "nc-empty").specs()) == 50  # 25 routes x 2 traffic seeds
    assert [s.id for s in BenchConfig("expert", "ob", town="Town02", episodes=1).specs()] == [
        "ob-Town02-r00-s0"
    ]


# -- the files ------------------------------------------------------------------------------------


def test_paths_of_the_folder_and_its_episodes(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("LBW_RUNS_DIR", str(tmp_path))
    config = _config()
    assert bench_path(config) == tmp_path / "bench" / config.key()
    assert runner._episode_file(tmp_path, SPECS[1]) == tmp_path / "episodes" / "nc-empty-Town02-r00-s1.json"


def test_json_is_written_whole_and_indented_by_one(tmp_path) -> None:
    path = tmp_path / "a.json"
    runner._write_json(path, {"a": 1, "b": [2]})
    assert path.read_text() == '{\n "a": 1,\n "b": [\n  2\n ]\n}'
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]  # no temporary file left


def test_stored_episodes_are_read_back_or_rerun(tmp_path) -> None:
    good = result_for(SPECS[0], Outcome.COLLISION)
    path = tmp_path / "e.json"
    path.write_text(json.dumps(good.to_json()))
    again = runner._read_episode(path)
    assert again == good and again.outcome is Outcome.COLLISION
    for text in [
        "{",
        "[]",
        json.dumps({**good.to_json(), "colour": "red"}),
        json.dumps({**good.to_json(), "outcome": "won"}),
    ]:
        path.write_text(text)
        assert runner._read_episode(path) is None, text  # torn or stale
    no_outcome = good.to_json()
    del no_outcome["outcome"]
    path.write_text(json.dumps(no_outcome))
    assert runner._read_episode(path) is None
    assert runner._read_episode(tmp_path / "missing.json") is None


def test_the_stored_code_version(tmp_path) -> None:
    assert runner._stored_code(tmp_path) is None  # no meta.json
    meta = tmp_path / "meta.json"
    for text, code in [
        (json.dumps({"code": {"commit": "abc"}}), {"commit": "abc"}),
        (json.dumps({"code": "abc"}), None),
        (json.dumps({}), None),
        (json.dumps(["code"]), None),
        ("{", None),
    ]:
        meta.write_text(text)
        assert runner._stored_code(tmp_path) == code, text


def test_a_recording_counts_only_when_its_file_is_there(tmp_path) -> None:
    (tmp_path / "episodes").mkdir()
    spec = SPECS[0]
    assert not runner._has_recording(tmp_path, spec)  # no episode
    file = runner._episode_file(tmp_path, spec)
    file.write_text(json.dumps(result_for(spec).to_json()))
    assert not runner._has_recording(tmp_path, spec)  # not recorded
    rrd = tmp_path / "e.rrd"
    file.write_text(json.dumps(result_for(spec, recording=str(rrd)).to_json()))
    assert not runner._has_recording(tmp_path, spec)  # its file is gone
    rrd.write_bytes(b"rrd")
    assert runner._has_recording(tmp_path, spec)


def test_written_since(tmp_path) -> None:
    path = tmp_path / "e.json"
    assert not runner._written_since(path, 0.0)
    path.write_text("{}")
    os.utime(path, (1000.0, 1000.0))
    assert runner._written_since(path, 1000.0) and runner._written_since(path, 999.0)
    assert not runner._written_since(path, 1000.5)


# -- the result --------------------------------------------------------------------------------------


def test_the_result_summary_and_failures(tmp_path) -> None:
    episodes = [
        result_for(SPECS[0]),
        result_for(SPECS[1], Outcome.TIMEOUT),
        result_for(SPECS[2], Outcome.COLLISION),
    ]
    meta = {
        "config": {"suite": "nc-empty", "model": "m.pt", "seed": 2},
        "town": "Town02",
        "summary": {"episodes": 3, "success_rate": 33.3},
        "wall_s": 1.5,
        "code": {"commit": "abc"},
    }
    result = BenchResult(tmp_path, meta, episodes, reused=True)
    assert result.summary() == {
        "suite": "nc-empty",
        "town": "Town02",
        "model": "m.pt",
        "seed": 2,
        "episodes": 3,
        "success_rate": 33.3,
        "wall_s": 1.5,
        "code": {"commit": "abc"},
        "path": str(tmp_path),
        "recordings": None,
        "reused": True,
    }
    assert result.failures() == [
        {"episode": SPECS[1].id, "outcome": "timeout", "reason": f"timeout in {SPECS[1].id}"},
        {"episode": SPECS[2].id, "outcome": "collision", "reason": f"collision in {SPECS[2].id}"},
    ]
    recorded = [result_for(SPECS[0]), result_for(SPECS[1], recording="x.rrd")]
    del meta["code"]
    summary = BenchResult(tmp_path, meta, recorded, reused=False).summary()
    assert summary["recordings"] == str(tmp_path / "recordings") and summary["code"] is None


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
        "version": 2,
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
