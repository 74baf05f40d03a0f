"""Artifact keys carry the version of the code that made them: a new version rebuilds the
artifact, and a change to that code without a decision about its version fails here."""

from __future__ import annotations

import pytest

from lbw import code_versions
from lbw.code_versions import CODE_VERSIONS, _normalised, stale
from lbw.data.collect import CollectConfig, collect
from lbw.data.drive import DriveConfig
from lbw.train.bc import TrainConfig, model_key_for


def test_the_code_behind_every_artifact_kind_is_as_recorded() -> None:
    problems = stale()
    assert not problems, (
        "\n".join(problems) + "\nIf the change alters what these artifacts hold, bump its number in "
        "lbw/code_versions.py; either way record it: python -m lbw.code_versions --record"
    )


def test_the_fingerprint_ignores_docs_and_comments_but_not_code() -> None:
    base = 'def f(x):\n    """Doc."""\n    return x + 1\n'
    same = "def f(x):  # a comment\n    '''Other doc.'''\n\n    return (x + 1)\n"
    assert _normalised(base) == _normalised(same)
    assert _normalised(base) != _normalised(base.replace("x + 1", "x + 2"))
    assert _normalised('"""Module doc."""\nX = 1\n') == _normalised("X = 1\n")


def test_a_changed_producer_or_an_unrecorded_version_is_reported(monkeypatch) -> None:
    now = code_versions.fingerprints()
    changed = {**now, "episode": {**now["episode"], "fingerprint": "0" * 16}}
    monkeypatch.setattr(code_versions, "fingerprints", lambda: changed)
    assert stale() == [f"episode: the code behind version {CODE_VERSIONS['episode']} changed"]
    monkeypatch.setattr(code_versions, "fingerprints", lambda: now)
    monkeypatch.setitem(CODE_VERSIONS, "dataset", CODE_VERSIONS["dataset"] + 1)
    assert stale() == [
        f"dataset: version {CODE_VERSIONS['dataset']} has no recorded fingerprint "
        f"(recorded: {CODE_VERSIONS['dataset'] - 1})"
    ]


def test_the_producers_cover_the_code_they_run() -> None:
    covered = {kind: set(v["modules"]) for kind, v in code_versions.fingerprints().items()}
    assert {"lbw.sim.world", "lbw.perception.lidar", "lbw.data.samples", "lbw.perception.tracker"} <= covered[
        "dataset"
    ]
    assert {"lbw.sim.world", "lbw.bench.episode", "lbw.control.pid", "lbw.control.agent"} <= covered[
        "episode"
    ]
    assert {"lbw.train.bc", "lbw.model.waypoint_net", "lbw.data.torch_dataset"} <= covered["model"]
    assert not any("code_versions" in m for ms in covered.values() for m in ms)


def test_a_new_dataset_code_version_rebuilds_the_dataset(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("LBW_RUNS_DIR", str(tmp_path))
    cfg = CollectConfig(drive=DriveConfig(town="Town01", minutes=0.05, seed=2))
    first = collect(cfg)
    assert collect(cfg).reused
    model = model_key_for(TrainConfig(), cfg.key(), None)
    monkeypatch.setitem(CODE_VERSIONS, "dataset", CODE_VERSIONS["dataset"] + 1)
    again = collect(cfg)
    assert not again.reused and again.path != first.path and first.path.is_dir()
    assert model_key_for(TrainConfig(), cfg.key(), None) != model  # and every model trained on it


@pytest.mark.parametrize("kind", sorted(CODE_VERSIONS))
def test_every_kind_has_a_producer(kind) -> None:
    assert kind in code_versions.PRODUCERS
