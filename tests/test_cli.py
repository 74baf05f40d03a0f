"""The `lbw` command: --json output contract and clear errors for bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from lbw.cli import app

runner = CliRunner()


def _last_json(output: str) -> dict:
    return json.loads(output.strip().splitlines()[-1])


def test_sim_bench_json_last_line() -> None:
    result = runner.invoke(
        app, ["sim-bench", "--town", "Town02", "--traffic", "regular", "--seconds", "2", "--json"]
    )
    assert result.exit_code == 0, result.output
    out = _last_json(result.stdout)
    assert set(out) == {
        "town",
        "traffic",
        "vehicles",
        "pedestrians",
        "steps",
        "steps_per_s",
        "sim_s_per_wall_s",
    }
    assert (
        out["town"] == "Town02" and out["steps"] == 20 and out["vehicles"] == 15 and out["pedestrians"] == 50
    )


def test_expert_json_on_two_episodes() -> None:
    result = runner.invoke(
        app,
        ["expert", "--suite", "nc-empty", "--town", "Town02", "--episodes", "2", "--workers", "1", "--json"],
    )
    assert result.exit_code == 0, result.output
    out = _last_json(result.stdout)
    assert out["suite"] == "nc-empty" and out["town"] == "Town02" and out["episodes"] == 2
    assert out["success_rate"] == 1.0 and out["failures"] == []
    assert {"collisions", "timeouts", "red_lights"} <= set(out)


def test_bench_json_contract() -> None:
    result = runner.invoke(
        app, ["bench", "--model", "expert", "--suite", "nc-empty", "--episodes", "1", "--json"]
    )
    assert result.exit_code == 0, result.output
    out = _last_json(result.stdout)
    for key in ("suite", "model", "seed", "episodes", "success_rate", "collision_rate", "timeout_rate"):
        assert key in out
    assert {"red_lights", "wall_s"} <= set(out)
    assert out["episodes"] == 1 and out["success_rate"] == 1.0


def test_bench_takes_the_controller_an_ablation_would_give() -> None:
    from lbw.ablation import AblationSpec
    from lbw.pipeline import StepKind, expand

    settings = {"lookahead_min": 4.0, "lateral": "tangent-arc"}
    args = ["bench", "--model", "oracle", "--suite", "nc-empty", "--episodes", "1", "--json"]
    result = runner.invoke(app, [*args, "--controller", json.dumps(settings)])
    assert result.exit_code == 0, result.output
    spec = AblationSpec(variants=["ego"], budgets=[1], suites=["nc-empty"], episodes=1, controller=settings)
    oracle = next(s for s in expand(spec) if s.kind == StepKind.BENCH and s.tags["variant"] == "oracle")
    assert Path(_last_json(result.stdout)["path"]).name == oracle.config.bench_config().key()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["sim-bench", "--town", "Atlantis"], "unknown town 'Atlantis'"),
        (["sim-bench", "--traffic", "gridlock"], "unknown traffic 'gridlock'"),
        (["expert", "--suite", "nc-foggy"], "unknown suite 'nc-foggy'"),
        (["expert", "--suite", "nc-empty", "--town", "Atlantis"], "unknown town 'Atlantis'"),
        (["expert", "--suite", "nc-empty", "--episodes", "0"], "--episodes must be >= 1"),
        (["figure", "sky", "--out", "x.png"], "unknown figure 'sky'"),
        (["bench", "--model", "expert", "--suite", "nc-foggy"], "unknown suite 'nc-foggy'"),
        (["bench", "--model", "/no/such/model", "--suite", "nc-empty"], "no model checkpoint"),
        (["bench", "--model", "expert", "--suite", "nc-empty", "--batch", "0"], "--batch must be >= 1"),
        (
            ["bench", "--model", "oracle", "--suite", "nc-empty", "--controller", "{lookahead"],
            "--controller: ",
        ),
        (
            ["bench", "--model", "oracle", "--suite", "nc-empty", "--controller", '{"gain": 1}'],
            "field(s) gain",
        ),
        (["bench", "--model", "oracle", "--suite", "nc-empty", "--controller", "[1]"], "a JSON object"),
        (["bench", "--model", "expert", "--suite", "nc-empty", "--controller", "{}"], "without the waypoint"),
    ],
)
def test_bad_input_is_named(args: list[str], message: str) -> None:
    result = runner.invoke(app, args)
    assert result.exit_code == 2
    assert message in result.output


def test_malformed_town_file_is_named(tmp_path: Path) -> None:
    bad = tmp_path / "Broken.json"
    bad.write_text('{"format": "lbw-town", "version": 1, "name": "Broken", "bounds": [0, 0, 10]}')
    result = runner.invoke(app, ["sim-bench", "--town", str(bad)])
    assert result.exit_code == 2
    assert "bounds must be [xmin, ymin, xmax, ymax]" in result.output and "Broken.json" in result.output


def test_figure_town_writes_a_png(tmp_path: Path) -> None:
    out = tmp_path / "town.png"
    result = runner.invoke(app, ["figure", "town", "--town", "Town02", "--seconds", "1", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
