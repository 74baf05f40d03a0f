"""Ablation plans: validation, expansion into a shared DAG, a tiny plan end to end, the tables."""

from __future__ import annotations

import json
from pathlib import Path

import pydantic
import pytest
from tiny_spec import TINY as TINY_SPEC
from typer.testing import CliRunner

from lbw.cli import app
from lbw.control.pid import ControllerConfig
from lbw.pipeline import (
    PRESETS,
    AblationSpec,
    StepKind,
    bench_rows,
    expand,
    is_done,
    preset,
    run_plan,
)
from lbw.tables import markdown, tables
from lbw.train.bc import ego_stage_init, model_key_for

TINY = {**TINY_SPEC, "variants": ["ego", "lbw"]}


def test_specs_are_validated_naming_the_field() -> None:
    for bad, field in [
        ({**TINY, "variants": ["ego", "teleport"]}, "variants"),
        ({**TINY, "budgets": [-5]}, "budgets"),
        ({**TINY, "suites": ["nc-foggy"]}, "suites"),
        ({**TINY, "refurbish": [1.5]}, "refurbish"),
        ({**TINY, "colour": "red"}, "colour"),
        ({**TINY, "train": {"seed": 3}}, "grid-set training field(s) seed"),
        ({**TINY, "train": {"keep_stopped": 5}}, "keep_stopped must be in (0, 1]"),
        ({**TINY, "train": {"watched_loss": "mine"}}, "watched_loss: Input should be"),
        ({**TINY, "data_seed": -1}, "data_seed"),
        ({**TINY, "controller": {"gain": 2}}, "unknown controller field(s) gain"),
        ({**TINY, "controller": {"lateral": "teleport"}}, "lateral: Input should be"),
    ]:
        with pytest.raises(pydantic.ValidationError) as exc:
            AblationSpec.model_validate(bad)
        assert field in str(exc.value)
    with pytest.raises(ValueError, match="unknown preset 'huge'"):
        preset("huge")


def test_expansion_shares_data_and_ego_models() -> None:
    spec = AblationSpec(
        variants=["ego", "lbw", "lbw-late"], budgets=[10, 60], seeds=[0, 1], refurbish=[None, 0.5]
    )
    steps = expand(spec)
    keys = [s.key for s in steps]
    assert len(keys) == len(set(keys))
    position = {k: i for i, k in enumerate(keys)}
    assert all(position[d] < position[s.key] for s in steps for d in s.deps)  # dependency order
    kinds = [s.kind for s in steps]
    assert kinds.count(StepKind.COLLECT) == 3  # two budgets + the validation drive
    # ego: 2 budgets x 2 seeds; lbw and lbw-late with and without refurbishment: 2 x 2 x 2 x 2
    assert kinds.count(StepKind.TRAIN) == 4 + 16
    refurbished = [s for s in steps if s.kind == StepKind.TRAIN and s.config.refurbish is not None]
    ego_keys = {s.key for s in steps if s.kind == StepKind.TRAIN and s.config.variant == "ego"}
    assert all(set(s.deps) & ego_keys for s in refurbished)
    benches = [s for s in steps if s.kind == StepKind.BENCH]
    assert len(benches) == (4 + 16 + 2) * 3  # every model, the expert and the oracle on three suites
    assert {s.tags["table"] for s in benches} == {"table1", "table3", "expert", "oracle"}
    assert len(expand(PRESETS["paper"])) > len(expand(PRESETS["quick"])) > 0


SPECS = Path(__file__).parents[1] / "docs" / "specs"


@pytest.mark.parametrize(
    ("name", "steps"), [("paper_table1_ego_late", 57), ("paper_table1_10min", 56), ("paper_table1", 154)]
)
def test_the_documented_paper_parts_are_made_of_paper_preset_steps_only(name: str, steps: int) -> None:
    """The specs in docs/specs (docs/results.md) run parts of the paper preset: their every step has
    a paper step's key, so a later paper run in the same runs folder reuses them."""
    part = expand(AblationSpec.model_validate_json((SPECS / f"{name}.json").read_text()))
    paper = {s.key for s in expand(PRESETS["paper"])}
    assert len(part) == steps and all(s.key in paper for s in part)
    assert sorted(p.stem for p in SPECS.glob("*.json")) == [
        "paper_table1",
        "paper_table1_10min",
        "paper_table1_ego_late",
    ]


def test_training_options_and_the_data_seed_reach_every_step_they_concern() -> None:
    plain = AblationSpec(variants=["ego", "lbw"], budgets=[10], refurbish=[None, 0.5], suites=["ob", "t3-ob"])
    tuned = plain.model_copy(update={"train": {"epochs": 3, "speed_input": True}, "data_seed": 7})
    before, after = expand(plain), expand(tuned)
    for step in after:
        if step.kind == StepKind.TRAIN:  # every model, the refurbishing ego and the fine-tuned ones too
            cfg = step.config.train_config()
            assert (cfg.epochs, cfg.speed_input) == (3, True), step.label
        if step.kind == StepKind.COLLECT and "validation" not in step.label:
            assert step.config.seed == 7, step.label
    # every collect, train and model bench key moved; the validation and the reference benches not
    assert [s.label for s in before] == [s.label for s in after]
    for b, a in zip(before, after, strict=True):
        fixed = a.label == "collect validation" or a.tags.get("variant") in ("expert", "oracle")
        assert (a.key == b.key) == fixed, a.label
    assert all(not s.config.options for s in before if s.kind == StepKind.TRAIN)  # keys as before


def test_a_controller_setting_reaches_the_model_and_oracle_benches_only() -> None:
    plain = AblationSpec.model_validate(TINY)
    tuned = AblationSpec.model_validate(
        {**TINY, "controller": {"lookahead_min": 4.0, "lateral": "tangent-arc"}}
    )
    for b, a in zip(expand(plain), expand(tuned), strict=True):
        if a.kind != StepKind.BENCH:
            assert a.key == b.key, a.label
            continue
        cfg = a.config.bench_config()
        if a.tags["variant"] == "expert":  # the expert drives without the waypoint controller
            assert (a.key, cfg.controller) == (b.key, None)
        else:
            assert a.key != b.key and b.config.bench_config().controller is None, a.label
            assert (cfg.controller.lookahead_min, str(cfg.controller.lateral)) == (4.0, "tangent-arc")
            assert cfg.controller.speed_gain == ControllerConfig().speed_gain  # the rest as it was


def test_town03_suites_bench_fine_tuned_models() -> None:
    spec = AblationSpec(variants=["ego", "lbw"], budgets=[10, 30], suites=["nc-regular", "t3-ob"])
    steps = expand(spec)
    tuned = [s for s in steps if s.kind == StepKind.TRAIN and s.config.init]
    assert len(tuned) == 2 and all(s.config.data.held_out and s.config.init.data.minutes == 30 for s in tuned)
    base_keys = {s.key for s in steps if s.kind == StepKind.TRAIN and not s.config.init}
    assert all(set(s.deps) & base_keys for s in tuned)
    t2 = [s for s in steps if s.kind == StepKind.BENCH and s.tags["table"] == "table2"]
    assert {s.tags["suite"] for s in t2} == {"t3-ob"} and {s.deps[0] for s in t2} == {s.key for s in tuned}
    t1 = [s for s in steps if s.kind == StepKind.BENCH and s.tags["table"] == "table1"]
    assert {s.tags["suite"] for s in t1} == {"nc-regular"} and len(t1) == 4


def test_town03_suites_bench_the_noise_study_fine_tuned_with_its_own_refurbishing_ego(
    tmp_path, monkeypatch
) -> None:
    """Table 3's Town03 half: each noisy model, refurbished or not, fine-tuned on the adaptation
    data; the refurbished one waits for the Town03-fine-tuned ego model that its training will
    use to relabel (the same key as Table 2's fine-tuned ego)."""
    monkeypatch.setenv("LBW_RUNS_DIR", str(tmp_path))
    spec = AblationSpec(
        variants=["ego"], budgets=[60], suites=["t3-ob"], noise_study={"budget": 60, "wp_noise": 1.0}
    )
    steps = expand(spec)
    by_key = {s.key: s for s in steps}
    t3 = [s for s in steps if s.kind == StepKind.BENCH and s.tags["table"] == "table3"]
    assert sorted(s.tags["refurbish"] is not None for s in t3) == [False, True]
    assert {s.tags["suite"] for s in t3} == {"t3-ob"}
    table2_ego = {s.deps[0] for s in steps if s.kind == StepKind.BENCH and s.tags["table"] == "table2"}
    for bench in t3:
        tuned = by_key[bench.deps[0]].config
        assert tuned.data.town == "Town03" and tuned.init.data.town == "Town01"
        assert (tuned.wp_noise, tuned.refurbish) == (1.0, bench.tags["refurbish"])
        if tuned.refurbish is None:
            continue
        (ego_dep,) = set(by_key[bench.deps[0]].deps) & table2_ego
        # the ego stage training will compute, from the init model's record of its ego model
        town01_ego = next(
            s for s in steps if s.kind == StepKind.TRAIN and s.label == "train ego 60 min seed 0"
        )
        meta = tuned.init.path() / "meta.json"
        meta.parent.mkdir(parents=True)
        meta.write_text(json.dumps({"refurbish": {"ego_model": str(town01_ego.config.path())}}))
        (meta.parent / "model.pt").touch()  # a stored model is its meta and its weights
        cfg = tuned.train_config()
        ego_stage = cfg.ego_stage(ego_stage_init(cfg))
        assert model_key_for(ego_stage, tuned.data.key(), tuned.val.key()) == ego_dep


def test_tiny_plan_runs_end_to_end_and_fills_the_tables(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("LBW_RUNS_DIR", str(tmp_path))
    spec = AblationSpec.model_validate(TINY)
    steps = expand(spec)
    assert not any(is_done(s) for s in steps)
    seen: list[str] = []
    results = run_plan(steps, workers=2, on_step=lambda s, status, r: seen.append(status))
    assert set(results) == {s.key for s in steps} and all(is_done(s) for s in steps)
    assert seen.count("done") == len(steps)
    bench = [results[s.key] for s in steps if s.kind == StepKind.BENCH]
    assert len(bench) == 4 and all(r["episodes"] == 1 and len(r["episode_results"]) == 1 for r in bench)
    by_table = {
        (s.tags["table"], s.tags.get("variant")): results[s.key] for s in steps if s.kind == StepKind.BENCH
    }
    references = [by_table[r, r]["episode_results"] for r in ("expert", "oracle")]
    for learned in (by_table["table1", "ego"], by_table["table1", "lbw"]):
        # each model drove its own episode: none reused a reference's (a bench key without the
        # model gives the learned models the oracle's folder: both go through the controller)
        assert all(learned["episode_results"] != episodes for episodes in references)
    table = tables(bench_rows(steps, results))
    assert set(table["table1"]) == {"ego", "lbw"}
    cell = table["table1"]["ego"]["0.1"]["nc-empty"]
    assert cell["n"] == 1 and 0 <= cell["mean"] <= 100 and cell["ci95"] in ([0.0, 0.0], [100.0, 100.0])
    assert table["expert"] == {"nc-empty": {"mean": 100.0, "std": 0.0, "n": 1, "ci95": [100.0, 100.0]}}
    assert set(table["oracle"]) == {"nc-empty"} and table["oracle"]["nc-empty"]["n"] == 1
    (lbw_vs_ego,) = table["comparisons"]  # one episode: the paired difference is that episode's
    assert (lbw_vs_ego["a"], lbw_vs_ego["b"], lbw_vs_ego["episodes"]) == ("lbw", "ego", 1)
    assert lbw_vs_ego["ci95"] == [lbw_vs_ego["diff"]] * 2
    text = markdown(table)
    assert "| Ego |" in text and "Expert (reference)" in text and "Oracle (reference)" in text
    assert "**Paired comparisons**" in text
    # the CLI runs the same plan again: every step is reused and the tables are the same
    spec_file = tmp_path / "spec.json"
    spec_file.write_text(json.dumps(TINY))
    out = tmp_path / "results.json"
    result = CliRunner().invoke(app, ["ablate", "--spec", str(spec_file), "--out", str(out), "--json"])
    assert result.exit_code == 0, result.output
    lines = [ln.strip() for ln in result.stderr.splitlines() if ln.strip().startswith("done ")]
    assert len(lines) == len(steps) and lines[-1].endswith(f"[{len(steps)}/{len(steps)}]")
    assert all("(reused)" in ln for ln in lines), lines  # every step was stored already
    written = json.loads(out.read_text())
    assert written["table1"] == table["table1"] and written["expert"] == table["expert"]
    assert written["oracle"] == table["oracle"] and written["comparisons"] == table["comparisons"]
    # lbw tables: the same tables from the stored artifacts alone, the same bytes every time
    rebuilt, written_bytes = tmp_path / "tables.json", []
    for _ in range(2):
        result = CliRunner().invoke(app, ["tables", "--spec", str(spec_file), "--out", str(rebuilt)])
        assert result.exit_code == 0, result.output
        written_bytes.append(rebuilt.read_bytes())
    assert written_bytes[0] == written_bytes[1]
    report = json.loads(rebuilt.read_text())
    assert report["table1"] == table["table1"] and report["comparisons"] == table["comparisons"]
    assert report["commands"] == [f"lbw tables --spec {spec_file} --out {rebuilt}"]
    assert [m["step"] for m in report["models"]] == [s.label for s in steps if s.kind == StepKind.TRAIN]
    assert report["artifact_code"] and "wall_s" not in report
    # a model folder without its weights is not done: lbw tables says so and trains nothing
    weights = next(tmp_path.glob("models/*/model.pt"))
    weights.unlink()
    result = CliRunner().invoke(app, ["tables", "--spec", str(spec_file)])
    assert result.exit_code == 2 and "2 of 7 steps are not done (train" in result.output  # and its bench
    assert not weights.exists()


def test_ablate_cli_errors(tmp_path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**TINY, "budgets": "lots"}))
    runner = CliRunner()
    result = runner.invoke(app, ["ablate", "--spec", str(bad)])
    assert result.exit_code == 2 and "budgets" in result.output
    result = runner.invoke(app, ["ablate"])
    assert result.exit_code == 2 and "exactly one of --preset and --spec" in result.output


def test_tables_refuses_an_ablation_that_has_not_run(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("LBW_RUNS_DIR", str(tmp_path))
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps(TINY))
    out = tmp_path / "results.json"
    result = CliRunner().invoke(app, ["tables", "--spec", str(spec), "--out", str(out)])
    assert result.exit_code == 2 and "steps are not done" in result.output
    assert "lbw ablate --spec" in result.output and not out.exists()
