"""``/api/results`` counts each episode once, carries CIs and paired comparisons; episodes keep
their collision diagnostics; a database file of the previous schema keeps working."""

from __future__ import annotations

import itertools
import sqlite3
import time
from typing import Any

import pytest
from fastapi.testclient import TestClient

from backend import crud, queue
from backend.core.config import Settings
from backend.db import init_db, make_engine, read_session, write_session
from backend.main import create_app
from backend.models import JobKind
from backend.synthetic import seed_scale
from lbw.stats import Outcomes, cell_summary, paired_difference

_keys = itertools.count()


@pytest.fixture
def engine():
    return make_engine("sqlite://")


@pytest.fixture
def client(engine, tmp_path):
    app = create_app(Settings(runs_dir=tmp_path / "runs", workers=0), engine=engine)
    with TestClient(app) as c:
        yield c


def _tags(variant: str, seed: int | None = 0, suite: str = "nc-regular", **extra: Any) -> dict[str, Any]:
    if variant in ("expert", "oracle"):
        return {"variant": variant, "suite": suite, "table": variant}
    tags = {
        "variant": variant,
        "budget": 10.0,
        "seed": seed,
        "suite": suite,
        "refurbish": None,
        "wp_noise": 0.0,
    }
    return {**tags, "table": "table1", **extra}


def _episode(k: int, ok: int, suite: str = "nc-regular") -> dict[str, Any]:
    return {"episode": f"{suite}-Town02-r{k:02d}-s0", "route": k, "outcome": "success" if ok else "collision"}


def _record(engine, tags: dict[str, Any], outcomes: dict[int, int], **extra: Any) -> None:
    """One bench result of the pipeline's shape with these (episode index: success) outcomes."""
    episodes = [{**_episode(k, ok, tags["suite"]), **extra} for k, ok in outcomes.items()]
    rate = sum(outcomes.values()) / len(outcomes)
    result = {"success_rate": rate, "episodes": len(outcomes), "episode_results": episodes}
    with write_session(engine) as s:
        job = queue.enqueue(s, kind=JobKind.BENCH, key=f"k{next(_keys)}", params={}, tags=tags)
        crud.record_bench(s, job, result)


def _cells(client, **params) -> dict[tuple, dict]:
    table = client.get("/api/results", params=params).json()
    return {(c["table"], c["variant"], c["suite"]): c for c in table["cells"]}


def test_a_cell_never_counts_an_episode_twice(client, engine) -> None:
    """Seed 0 benched on 3 episodes, then the same config on 5 (a re-run of the first 3 whose
    episode 1 came out otherwise), then seed 1 on 5: the cell is 2 seeds over 5 episodes."""
    _record(engine, _tags("ego", 0), {0: 1, 1: 0, 2: 1})
    _record(engine, _tags("ego", 0), {0: 1, 1: 1, 2: 1, 3: 0, 4: 0})
    _record(engine, _tags("ego", 1), {0: 0, 1: 0, 2: 1, 3: 1, 4: 0})
    cell = _cells(client)[("table1", "ego", "nc-regular")]
    seed0 = {"e0": True, "e1": True, "e2": True, "e3": False, "e4": False}  # the later run's episode 1
    seed1 = {"e0": False, "e1": False, "e2": True, "e3": True, "e4": False}
    expected = cell_summary(Outcomes.from_seeds([seed0, seed1]))
    assert (cell["n"], cell["episodes"], len(cell["runs"])) == (2, 5, 3)
    assert {k: cell[k] for k in ("mean", "std", "n", "ci95")} == expected
    assert (cell["mean"], cell["std"]) == (50.0, 10.0)  # seeds at 60 and 40 %; pooling runs: 55.6 ± 11.3


def test_comparisons_are_paired_over_shared_episodes(client, engine) -> None:
    rows = {
        "ego": [[1, 0, 0, 1, 0, 0], [0, 0, 1, 1, 0, 0]],
        "lbw-early": [[1, 1, 0, 1, 0, 0], [0, 1, 1, 1, 0, 0]],
        "lbw-late": [[1, 1, 1, 1, 0, 1], [1, 1, 1, 1, 1, 0]],
    }
    for variant, seeds in rows.items():
        for seed, outcomes in enumerate(seeds):
            _record(engine, _tags(variant, seed), dict(enumerate(outcomes)))
    _record(engine, _tags("lbw-late", 0, refurbish=0.5, table="table3"), dict(enumerate([1] * 6)))
    _record(engine, _tags("expert"), dict(enumerate([1] * 6)))
    _record(engine, _tags("oracle"), dict(enumerate([1, 1, 1, 1, 1, 0])))
    table = client.get("/api/results").json()
    pairs = [(c["a"], c["b"], c["a_cell"]["table"], c["b_cell"]["table"]) for c in table["comparisons"]]
    assert pairs == [
        ("lbw-early", "ego", "table1", "table1"),
        ("lbw-late", "ego", "table1", "table1"),
        ("lbw-late", "lbw-early", "table1", "table1"),
        ("lbw-late 10 min, noise 0 m, refurbish 0.5", "lbw-late 10 min, noise 0 m", "table3", "table1"),
    ]

    def outcomes(variant: str) -> Outcomes:
        return Outcomes.from_seeds({f"e{k}": bool(v) for k, v in enumerate(r)} for r in rows[variant])

    late_vs_ego = table["comparisons"][1]
    expected = paired_difference(outcomes("lbw-late"), outcomes("ego"))
    assert expected is not None and {k: late_vs_ego[k] for k in expected} == expected
    assert late_vs_ego["diff"] == 50.0 and late_vs_ego["episodes"] == 6 and late_vs_ego["budget"] == 10.0
    cells = _cells(client)
    assert cells[("oracle", "oracle", "nc-regular")]["mean"] == 83.3  # a reference row like the expert's
    assert cells[("expert", "expert", "nc-regular")]["ci95"] == [100.0, 100.0]
    # the dashboard's seed filter: seed 1 left out of every cell and comparison; references stay
    without = _cells(client, exclude_seed=[1])
    assert without[("table1", "ego", "nc-regular")]["n"] == 1
    assert (
        without[("table1", "ego", "nc-regular")]["mean"] == 33.3
        and ("oracle", "oracle", "nc-regular") in without
    )
    late = client.get("/api/results", params={"exclude_seed": 1}).json()["comparisons"][1]
    assert late["diff"] == round(100 * (5 / 6 - 2 / 6), 1)


def test_two_runs_are_compared_over_the_episodes_both_ran(client, engine) -> None:
    """GET /api/results/{a}/paired/{b}: two models' benches side by side (the Compare page)."""
    _record(engine, _tags("lbw-late", 0), {k: 1 for k in range(20)})
    _record(engine, _tags("ego", 0), {**{k: 0 for k in range(10)}, **{k: 1 for k in range(10, 25)}})
    _record(engine, _tags("ego", 0, suite="ob"), {0: 1})
    paired = client.get("/api/results/1/paired/2").json()
    expected = paired_difference(
        Outcomes.from_seeds([{_episode(k, 1)["episode"]: True for k in range(20)}]),
        Outcomes.from_seeds([{_episode(k, 1)["episode"]: k >= 10 for k in range(20)}]),
    )
    assert paired["diff"] == expected["diff"] == 50.0 and paired["ci95"] == expected["ci95"]
    assert paired["episodes"] == 20 and paired["excludes_zero"] is True  # episodes 20-24: ego's alone
    apart = client.get("/api/results/1/paired/3").json()  # another suite: no episode in common
    assert apart["diff"] is None and apart["episodes"] == 0 and not apart["excludes_zero"]
    assert client.get("/api/results/1/paired/99").status_code == 404


def test_results_without_episodes_have_no_interval(client, engine) -> None:
    with write_session(engine) as s:
        for seed, rate in ((0, 0.5), (1, 0.7)):
            job = queue.enqueue(s, kind=JobKind.BENCH, key=f"bare{seed}", params={}, tags=_tags("ego", seed))
            crud.record_bench(s, job, {"success_rate": rate, "episodes": 10})
    cell = _cells(client)[("table1", "ego", "nc-regular")]
    assert (cell["mean"], cell["std"], cell["n"], cell["ci95"], cell["episodes"]) == (60.0, 10.0, 2, None, 0)
    assert client.get("/api/results").json()["comparisons"] == []


COLLISION = {
    "t": 12.3,
    "type": "collision_vehicle",
    "counterpart": 4,
    "other_kind": "vehicle",
    "other_speed": 3.2,
    "other_pose": [2.1, 1.0, 3.1],
    "ego_speed": 5.0,
    "ego_lateral_deviation": 0.4,
}


def test_episodes_serve_their_collision_diagnostics(client, engine) -> None:
    _record(
        engine,
        _tags("ego"),
        {0: 0},
        collision_events=[COLLISION],
        turn_deviation={"left": [0.5], "right": []},
        reason="collision_vehicle with #4 at t=12.3 s: hit vehicle #4 at 5.0 m/s",
    )
    (ep,) = client.get("/api/episodes", params={"result": 1}).json()["data"]
    assert ep["collision_events"] == [COLLISION] and ep["turn_deviation"] == {"left": [0.5], "right": []}
    assert "collision_events" not in ep["extra"] and ep["reason"].startswith("collision_vehicle")


def test_a_database_of_the_previous_schema_keeps_working(tmp_path) -> None:
    """A file whose episode table predates the diagnostics columns: init_db adds them, its rows
    read as having none (or those they kept in ``extra``), and new results record them."""
    db = tmp_path / "lbw.db"
    url = f"sqlite:///{db}"
    init_db(make_engine(url))
    with sqlite3.connect(db) as conn:
        conn.execute("ALTER TABLE episode DROP COLUMN collision_events")
        conn.execute("ALTER TABLE episode DROP COLUMN turn_deviation")
        conn.execute(
            "INSERT INTO job (kind, label, params, tags, status, progress, message, attempts, max_attempts, "
            "cancel_requested, created_at) VALUES ('bench', '', '{}', '{}', 'succeeded', 1, '', 1, 3, 0, "
            "'2024-01-01 00:00:00')"
        )
        conn.execute(
            'INSERT INTO benchresult (key, job_id, "table", variant, suite, episodes, success_rate, '
            "created_at) VALUES ('old', 1, 'table1', 'ego', 'nc-regular', 2, 0.5, '2024-01-01 00:00:00')"
        )
        for k, (outcome, extra) in enumerate(
            [("success", "{}"), ("collision", '{"collision_events": [{"t": 1.0}]}')]
        ):
            conn.execute(
                "INSERT INTO episode (episode, outcome, collisions, extra, result_id) "
                "VALUES (?, ?, '{}', ?, 1)",
                (f"nc-regular-Town02-r0{k}-s0", outcome, extra),
            )
    app = create_app(Settings(runs_dir=tmp_path / "runs", workers=0, database_url=url))
    with TestClient(app) as c:
        episodes = c.get("/api/episodes", params={"result": 1}).json()["data"]
        assert [e["collision_events"] for e in episodes] == [[], [{"t": 1.0}]]
        assert episodes[0]["turn_deviation"] == {}
        cell = c.get("/api/results").json()["cells"][0]
        assert (cell["mean"], cell["episodes"], cell["ci95"]) == (50.0, 2, [0.0, 100.0])
        engine = make_engine(url)
        _record(engine, _tags("lbw"), {0: 0}, collision_events=[COLLISION])
        new = c.get("/api/episodes", params={"result": 2}).json()["data"]
        assert new[0]["collision_events"] == [COLLISION]
        engine.dispose()
    with sqlite3.connect(db) as conn:
        columns = {row[1] for row in conn.execute("PRAGMA table_info(episode)")}
    assert {"collision_events", "turn_deviation"} <= columns
    init_db(make_engine(url))  # idempotent


def test_a_thousand_results_stay_fast(tmp_path) -> None:
    """The dashboard's scale: 1,000 results of 50 episodes each (200 cells of 5 seeds). The first
    table pays for every bootstrap; a recomputation after one new result only for what changed."""
    url = f"sqlite:///{tmp_path / 'lbw.db'}"
    seed_scale(url, results=1000, jobs=10, finished_only=True)
    engine = make_engine(url)
    with read_session(engine) as s:
        t0 = time.perf_counter()
        table = crud.results_table(s, crud.ResultFilter())
        first = time.perf_counter() - t0
    assert table.count == 200 and all(c.n == 5 and c.episodes == 50 and c.ci95 for c in table.cells)
    # 3 LbW variants vs Ego + late vs early, 50 budget x suite; and each LbW variant of the 9
    # smaller budgets vs Ego on the largest, on the 4 Table 1 suites (the data-efficiency pairs)
    assert len(table.comparisons) == 200 + 3 * 9 * 4
    _record(engine, _tags("ego", 9, suite="ob"), dict(enumerate([1] * 50)))
    with read_session(engine) as s:
        t0 = time.perf_counter()
        crud.results_table(s, crud.ResultFilter())
        again = time.perf_counter() - t0
    print(f"results table of 1,000 runs: first {first:.2f} s, after one new result {again:.2f} s")
    assert first < 20 and again < 5  # generous: two shared cores
    engine.dispose()
