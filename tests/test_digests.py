"""Artifacts checked before reuse: a step records the digests of what it made, a changed or
missing file makes the step not done, its files are set aside (not deleted) and it is made
again; an artifact made before digests existed is trusted once and recorded."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from tiny_spec import TINY

from lbw import digests
from lbw.pipeline import AblationSpec, StepKind, expand, run_plan


@pytest.fixture(scope="module")
def plan(tmp_path_factory):
    runs = tmp_path_factory.mktemp("runs")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("LBW_RUNS_DIR", str(runs))
        steps = expand(AblationSpec.model_validate({**TINY, "record_episodes": 1}))
        results = run_plan(steps, workers=1)
        yield runs, steps, results


@pytest.fixture
def runs(plan, monkeypatch):
    monkeypatch.setenv("LBW_RUNS_DIR", str(plan[0]))
    return plan[0]


def _step(plan, kind: StepKind, variant: str | None = None):
    def named(s) -> str | None:
        return str(s.config.variant) if s.kind == StepKind.TRAIN else s.tags.get("variant")

    return next(s.config for s in plan[1] if s.kind == kind and variant in (None, named(s)))


def test_every_step_records_what_it_made(plan, runs) -> None:
    _, steps, results = plan
    for s in steps:
        assert digests.check(str(s.kind), s.key).status == "ok", s.label
        assert results[s.key]["digest"] == digests.recorded(str(s.kind), s.key)["digest"], s.label
        assert s.config.is_done()
    expert = _step(plan, StepKind.BENCH, "expert")
    names = digests.recorded("bench", expert.key())["files"]
    assert any(n.endswith(".json") for n in names) and any(n.endswith(".rrd") for n in names)


def test_a_hand_edited_episode_is_not_reused_but_set_aside_and_driven_again(plan, runs) -> None:
    expert = _step(plan, StepKind.BENCH, "expert")
    episode = next(p for p in expert.artifact_files() if p.suffix == ".json")
    true = json.loads(episode.read_text())
    assert true["outcome"] == "success"
    episode.write_text(json.dumps({**true, "outcome": "collision"}))  # valid, but false
    check = digests.check("bench", expert.key())
    assert check.status == "changed" and episode.name in check.detail
    assert not expert.is_done()
    result = expert.run()
    assert [e["outcome"] for e in result["episode_results"]] == ["success"]  # driven again
    assert json.loads(episode.read_text())["outcome"] == "success"
    moved = list((runs / "quarantine").rglob(episode.name))
    assert moved and json.loads(moved[0].read_text())["outcome"] == "collision"  # kept, not deleted
    assert digests.check("bench", expert.key()).status == "ok" and expert.is_done()


def test_a_truncated_dataset_is_collected_again_to_the_same_bytes(plan, runs) -> None:
    collect = _step(plan, StepKind.COLLECT)
    before = digests.recorded("collect", collect.key())["files"]
    biggest = max(collect.artifact_files(), key=lambda p: p.stat().st_size)
    biggest.write_bytes(biggest.read_bytes()[: biggest.stat().st_size // 2])
    assert not collect.is_done()
    train = _step(plan, StepKind.TRAIN, "ego")
    assert train.is_done()  # the model made from it before is intact: it stays
    result = collect.run()
    assert "changed since it was made" in result["remade"] and biggest.name in result["remade"]
    after = digests.recorded("collect", collect.key())["files"]
    changed = sorted(Path(n).name for n in before if before[n] != after[n])
    assert changed == ["meta.json"], changed  # deterministic: the same arrays (meta has the wall time)


def test_an_artifact_without_a_record_is_trusted_once_and_recorded(plan, runs) -> None:
    train = _step(plan, StepKind.TRAIN, "ego")
    digests.record_path("train", train.key()).unlink()
    assert digests.check("train", train.key()).status == "unrecorded" and train.is_done()
    result = train.run()
    assert "remade" not in result and digests.check("train", train.key()).status == "ok"


def test_lbw_verify_names_what_changed_and_sets_it_aside(plan, runs) -> None:
    from typer.testing import CliRunner

    from lbw.cli import app

    ok = CliRunner().invoke(app, ["verify", "--json"])
    assert ok.exit_code == 0, ok.output
    assert json.loads(ok.stdout.splitlines()[-1]) == {"checked": len(plan[1]), "changed": []}
    oracle = _step(plan, StepKind.BENCH, "oracle")
    (episode,) = [p for p in oracle.artifact_files() if p.suffix == ".json"]
    episode.write_text(episode.read_text().replace('"outcome"', '"outcome" ', 1))  # same JSON, other bytes
    bad = CliRunner().invoke(app, ["verify", "--json", "--quarantine"])
    assert bad.exit_code == 1
    (entry,) = json.loads(bad.stdout.splitlines()[-1])["changed"]
    assert (entry["kind"], entry["key"]) == ("bench", oracle.key()) and episode.name in entry["detail"]
    assert not episode.exists() and list(Path(entry["moved_to"]).rglob(episode.name))
    assert CliRunner().invoke(app, ["verify"]).exit_code == 0  # what is left is intact
    assert not oracle.is_done()
    oracle.run()  # driven again, recorded again
    assert digests.check("bench", oracle.key()).status == "ok"
