"""The plan estimate: rates read from stored artifacts, a plan's hours from them, clear errors
where nothing was measured."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from tiny_spec import TINY
from typer.testing import CliRunner

from lbw.cli import app
from lbw.estimate import Rates, RatesError, estimate, measured_rates
from lbw.pipeline import AblationSpec, StepKind, expand


def _write(path: Path, meta: dict) -> None:
    path.mkdir(parents=True, exist_ok=True)
    (path / "meta.json").write_text(json.dumps(meta))


def _bench(runs: Path, name: str, model: str, suite: str, steps: list[int], wall: float, **kw) -> None:
    folder = runs / "bench" / name
    meta = {"config": {"model": model}, "reused_episodes": 0, "workers": 1, "wall_s": wall, **kw}
    _write(folder, meta)
    (folder / "episodes").mkdir()
    for k, n in enumerate(steps):
        (folder / "episodes" / f"{k}.json").write_text(json.dumps({"suite": suite, "steps": n}))


H = 3600.0  # every wall time below is in hours, so the estimates are the plain sums


def _runs(tmp_path: Path) -> Path:
    runs = tmp_path / "runs"
    drive = {"minutes": 10.0, "traffic": "dense"}
    _write(runs / "datasets" / "a", {"config": {"drive": drive}, "wall_s": {"total": 30.0 * H}})
    drive = {"minutes": 5.0, "traffic": "dense"}
    _write(runs / "datasets" / "b", {"config": {"drive": drive}, "wall_s": {"total": 20.0 * H}})
    model = {"samples_per_epoch": 1000, "epochs": 4, "wall_s": 8.0 * H, "config": {"variant": "ego"}}
    _write(runs / "models" / "m", {**model, "dataset": {"config": {"drive": {"minutes": 10.0}}}})
    _bench(runs, "x", "expert", "nc-empty", [100, 300], 0.4 * H)
    _bench(runs, "o", "oracle", "nc-empty", [200], 0.4 * H)
    _bench(runs, "l", "/runs/models/m", "nc-empty", [150, 250], 4.0 * H)
    _bench(runs, "reused", "/runs/models/m", "nc-empty", [10], 100.0, reused_episodes=1)  # no rate
    (runs / "bench" / "broken").mkdir()
    (runs / "bench" / "broken" / "meta.json").write_text("{")  # being written: skipped
    return runs


def test_rates_are_the_artifacts_own_wall_times(tmp_path) -> None:
    rates = measured_rates(_runs(tmp_path))
    assert rates.collect_s_per_minute == {"dense": 3.5 * H}  # the median of 3 and 4 per minute
    assert rates.train_s_per_sample == pytest.approx(8.0 * H / 4000)
    assert rates.bench_s_per_step == pytest.approx(
        {"expert": 0.001 * H, "oracle": 0.002 * H, "model": 0.01 * H}
    )
    assert rates.steps_per_episode[("model", "nc-empty")] == pytest.approx((150 + 250 + 10) / 3)
    assert rates.samples_per_minute == {"ego": 100.0}
    assert rates.measured_from == {"datasets": 2, "models": 1, "benches": 3}


def test_a_plans_hours_are_its_work_over_the_workers_or_its_critical_path(tmp_path, monkeypatch) -> None:
    runs = _runs(tmp_path)
    monkeypatch.setenv("LBW_RUNS_DIR", str(runs))
    rates = measured_rates(runs)
    steps = expand(AblationSpec.model_validate({**TINY, "expert": True, "oracle": True}))
    one, two = estimate(steps, rates, 1), estimate(steps, rates, 2)
    # 64 samples asked of a 0.1-minute collection (10 ego samples an epoch at the measured 100 per
    # minute) are 7 whole epochs: 70 samples drawn
    episode = {"collect": 0.1 * 3.5, "train": 70 * 0.002}
    bench = {"expert": 200 * 0.001, "oracle": 200 * 0.002, "model": (410 / 3) * 0.01}  # one episode each
    total = episode["collect"] + episode["train"] + sum(bench.values())
    assert one["cpu_hours"] == one["hours"] == pytest.approx(total, abs=0.005)
    assert one["parts"]["bench"] == {
        "steps": 3,
        "to_run": 3,
        "cpu_hours": pytest.approx(sum(bench.values()), abs=5e-4),
    }
    critical = episode["collect"] + episode["train"] + bench["model"]  # collect -> train -> bench
    assert two["critical_path_hours"] == pytest.approx(critical, abs=0.005)
    assert two["hours"] == pytest.approx(max(total / 2, critical), abs=0.005) and two["hours"] < one["hours"]
    assert [s.kind for s in steps].count(StepKind.BENCH) == 3
    collect = next(s for s in steps if s.kind == StepKind.COLLECT)
    collect.config.path().mkdir(parents=True)
    (collect.config.path() / "meta.json").write_text("{}")  # a stored step costs nothing
    assert estimate(steps, rates, 1)["parts"]["collect"] == {"steps": 1, "to_run": 0, "cpu_hours": 0.0}


def test_a_sample_budget_costs_whole_epochs_of_the_variants_samples(tmp_path, monkeypatch) -> None:
    """Training rounds a sample budget up to whole epochs (lbw.train.bc), and every LbW variant
    draws the same samples: a variant never measured takes another LbW variant's epoch, and Ego,
    whose samples are fewer, only its own."""
    monkeypatch.setenv("LBW_RUNS_DIR", str(tmp_path / "runs"))
    steps = {("model", "nc-empty"): 1.0, ("expert", "nc-empty"): 1.0, ("oracle", "nc-empty"): 1.0}
    free = {"model": 0.0, "expert": 0.0, "oracle": 0.0}  # only the training costs
    rates = Rates({"dense": 0.0}, 1.0, free, steps, {"lbw-late": 300.0})

    def trained(variant: str) -> float:
        plan = expand(AblationSpec.model_validate({**TINY, "variants": [variant]}))
        return estimate(plan, rates, 1)["parts"]["train"]["cpu_hours"] * 3600

    # 0.1 minutes of LbW-late samples at 300 a minute: epochs of 30; 64 asked are 3 epochs, 90 drawn
    assert trained("lbw") == pytest.approx(90, abs=2) and trained("lbw-early") == pytest.approx(90, abs=2)
    assert trained("ego") == pytest.approx(64, abs=2)  # no Ego epoch measured: the budget as asked


def test_what_is_missing_from_the_rates_is_named(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("LBW_RUNS_DIR", str(tmp_path / "runs"))
    empty = measured_rates(tmp_path / "nothing")
    assert math.isnan(empty.train_s_per_sample) and empty.measured_from == {
        "datasets": 0,
        "models": 0,
        "benches": 0,
    }
    steps = expand(AblationSpec.model_validate(TINY))
    with pytest.raises(RatesError) as raised:
        estimate(steps, empty, 2)
    named = (  # every rate the plan needs, in one message: one smaller run measures them all
        "no stored dense-traffic dataset",
        "no stored model",
        "no stored bench of the model",
        "no stored bench of the expert",
        "no stored bench of the oracle",
    )
    assert all(n in str(raised.value) for n in named), raised.value
    out = CliRunner().invoke(app, ["ablate", "--spec", _spec_file(tmp_path), "--estimate", "--json"])
    text = " ".join(out.output.split())  # rich folds long lines
    assert out.exit_code == 2 and all(n in text for n in named) and "--preset small" in text, out.output


def test_the_cli_prints_the_estimate(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("LBW_RUNS_DIR", str(_runs(tmp_path)))
    out = CliRunner().invoke(app, ["ablate", "--spec", _spec_file(tmp_path), "--estimate", "--json"])
    assert out.exit_code == 0, out.output
    report = json.loads(out.stdout.strip().splitlines()[-1])
    assert set(report) >= {"hours", "parts", "rates", "workers"} and report["hours"] >= 0
    assert not (tmp_path / "runs" / "ablations").exists()  # nothing ran


def _spec_file(tmp_path: Path) -> str:
    path = tmp_path / "spec.json"
    path.write_text(json.dumps(TINY))
    return str(path)
