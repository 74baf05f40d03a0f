"""The benchmark runner, fast: the files of a bench folder (paths, whole JSON writes, stored
episodes read back or rerun, the code version, recordings) and the result's summary."""

from __future__ import annotations

import json
import os

from runner_fakes import SPECS, _config, result_for

from lbw.bench import runner
from lbw.bench.episode import Outcome
from lbw.bench.runner import BenchResult, bench_path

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
