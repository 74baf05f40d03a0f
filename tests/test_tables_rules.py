"""lbw.tables rule by rule on hand-built inputs: which cell a result belongs to, how cells, rows
and comparisons are ordered and computed, and the exact markdown the CLI prints.

The markdown is pinned as a whole (a golden text, read line by line when it was written): a
changed layout must change this file on purpose."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import pytest

from lbw.pipeline import bench_rows
from lbw.stats import Outcomes
from lbw.tables import (
    CellKey,
    SampleSet,
    ceiling_suites,
    cell_key,
    comparison_pairs,
    comparisons,
    episode_outcomes,
    markdown,
    paper_table3,
    row_label,
    sample_set,
    success_cell,
    summarize,
    table3_row,
    table_of,
    tables,
)


def _c(mean: float | None, lo: float | None = None, hi: float | None = None, n: int = 3, std: float = 2.0):
    return {"mean": mean, "std": std, "n": n, "ci95": None if lo is None else [lo, hi]}


# --- which cell -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("tags", "table"),
    [
        ({"variant": "expert", "suite": "ob"}, "expert"),
        ({"variant": "oracle", "table": "table1", "suite": "nc-dense"}, "oracle"),
        ({"variant": "expert", "table": "table2", "suite": "t3-ob"}, "table2"),
        ({"variant": "ego", "suite": "t3-nc-dense"}, "table2"),
        ({"variant": "ego", "table": "table1", "suite": "t3-ob"}, "table2"),
        ({"variant": "ego", "suite": "nc-regular"}, "table1"),
        ({"variant": "ego"}, "table1"),
        ({"variant": "lbw", "table": "table3", "suite": "t3-ob"}, "table3"),
        ({"variant": "lbw", "table": "table9", "suite": "ob"}, "table9"),
    ],
)
def test_the_table_of_a_result(tags: dict[str, Any], table: str) -> None:
    assert table_of(tags) == table


def test_a_cell_key_from_tags() -> None:
    assert cell_key({"variant": "expert", "suite": "ob", "budget": 10}) == CellKey(
        "expert", "expert", None, "ob", None, 0.0
    )
    assert cell_key(
        {"variant": "lbw", "budget": 10, "suite": "nc-dense", "refurbish": 0.5, "wp_noise": 1.5}
    ) == (CellKey("table1", "lbw", 10.0, "nc-dense", 0.5, 1.5))
    assert cell_key({"table": "table2"}) == CellKey("table2", "table2", None, "", None, 0.0)


def test_episode_outcomes_name_unnamed_episodes_by_position() -> None:
    result = {"episode_results": [{"outcome": "success"}, {"episode": "x", "outcome": "collision"}]}
    assert episode_outcomes(result) == [("0", True), ("x", False)]
    assert episode_outcomes({"episode_results": []}) is None


# --- cells ----------------------------------------------------------------------------------------


def test_a_cell_from_rates_alone() -> None:
    assert success_cell([]) == {"mean": None, "std": None, "n": 0, "ci95": None}
    # 20, 25, 30 %: mean 25, population std sqrt(50 / 3) = 4.08 -> 4.1
    assert success_cell([0.2, 0.25, 0.3]) == {"mean": 25.0, "std": 4.1, "n": 3, "ci95": None}


def test_a_seed_without_outcomes_is_its_run_with_the_most_episodes() -> None:
    assert sample_set([(None, None, 0)]) == SampleSet(None, None)
    assert sample_set([(None, 0.8, 10), (None, 0.2, 5)]) == SampleSet(None, 0.8)
    assert sample_set([(None, 0.2, 5), (None, 0.8, 5)]) == SampleSet(None, 0.8)  # a tie: the later


def test_seeds_with_and_without_outcomes_make_a_cell_of_rates() -> None:
    cell, outcomes = summarize(
        [SampleSet({"a": True, "b": False, "c": True, "d": True}, None), SampleSet(None, 0.25)]
    )
    assert (cell, outcomes) == ({"mean": 50.0, "std": 25.0, "n": 2, "ci95": None}, None)


def test_table3_rows_are_named_in_full() -> None:
    assert table3_row({"variant": "lbw", "budget": 10, "wp_noise": 1.5}) == "lbw 10 min, noise 1.5 m"
    assert table3_row({"variant": "lbw", "budget": 2.5, "wp_noise": None, "refurbish": 0.5}) == (
        "lbw 2.5 min, noise 0 m, refurbish 0.5"
    )


def test_the_papers_table3_stands_beside_the_late_fusion_hour_with_noise_only() -> None:
    row = {"variant": "lbw-late", "budget": 60, "wp_noise": 1.0}
    assert paper_table3(table3_row(row))["t3-nc-dense"] == (30, 1)
    assert paper_table3(table3_row({**row, "refurbish": 0.5}))["nc-regular"] == (80, 1)
    assert paper_table3(table3_row({**row, "wp_noise": 0.0, "refurbish": 0.5})) == {}
    assert paper_table3(table3_row({**row, "budget": 10})) == {}
    assert paper_table3(table3_row({**row, "variant": "lbw"})) == {}
    cell = {"mean": 50.0, "std": 1.0, "n": 3, "ci95": [40.0, 60.0]}
    text = markdown(
        {"table1": {}, "table2": {}, "table3": {table3_row({**row, "refurbish": 0.5}): {"t3-ob": cell}}}
    )
    assert "| lbw-late 60 min, noise 1 m, refurbish 0.5 | 50 [40, 60] (n=3) / 60 ± 0 |" in text


def _step(kind: str, key: str, **tags: Any) -> Any:
    return SimpleNamespace(kind=kind, key=key, tags=tags)


def test_bench_rows_are_the_bench_steps_with_a_result_in_plan_order() -> None:
    steps = [
        _step("train", "t"),
        _step("bench", "b2", seed=2),
        _step("bench", "b0"),
        _step("bench", "b1", seed=1),
    ]
    results = {"t": {"path": "m"}, "b1": {"success_rate": 1.0}, "b2": {"success_rate": 0.0}}
    assert bench_rows(steps, results) == [
        ({"seed": 2}, {"success_rate": 0.0}),
        ({"seed": 1}, {"success_rate": 1.0}),
    ]


def test_tables_place_each_result() -> None:
    assert tables([]) == {
        "table1": {},
        "table2": {},
        "table3": {},
        "expert": {},
        "oracle": {},
        "comparisons": [],
    }
    eps = {
        "episode_results": [{"episode": "e0", "outcome": "success"}, {"episode": "e1", "outcome": "timeout"}]
    }
    steps = [
        _step("bench", "b1", variant="ego", budget=10, seed=0, suite="t3-ob"),
        _step("bench", "b2", variant="ego", budget=10, seed=0, suite="ob", table="table9"),
        _step("bench", "b3", variant="ego", budget=10, seed=0, suite="ob"),
        _step("bench", "b4", variant="ego", budget=10, seed=1, suite="ob"),
        _step("bench", "b5", variant="ego", budget=10, seed=1, suite="ob"),
        _step("bench", "b6", variant="ego", budget=10, seed=2, suite="ob"),
        _step("bench", "b7", variant="ego", budget=10, seed=2, suite="ob"),
    ]
    results = {
        "b1": eps,  # no success_rate: the episodes decide
        "b2": {"success_rate": 0.5, "episodes": 2},
        "b3": {"success_rate": 0.4, "episodes": 10},  # seed 0: the run with more episodes
        "b4": {"success_rate": 0.0, "episodes": 5},
        "b5": {"success_rate": 0.6, "episodes": 10},  # seed 1
        "b6": {"success_rate": 0.1, "episodes": 1},  # seed 2: 1 episode beats an unknown count
        "b7": {"success_rate": 0.9},
    }
    out = tables(bench_rows(steps, results))
    assert out["table2"] == {"ego": {"t3-ob": {"mean": 50.0, "std": 0.0, "n": 1, "ci95": [0.0, 100.0]}}}
    assert out["table9"] == {"ob": {"mean": 50.0, "std": 0.0, "n": 1, "ci95": None}}
    # seeds 40, 60 and 10 %: mean 36.7, std sqrt((3.3^2 + 23.3^2 + 26.7^2) / 3) = 20.5
    assert out["table1"] == {"ego": {"10": {"ob": {"mean": 36.7, "std": 20.5, "n": 3, "ci95": None}}}}


# --- comparisons ----------------------------------------------------------------------------------


def _k(table: str, variant: str, budget: float | None, suite: str, refurbish=None, noise=0.0) -> CellKey:
    return CellKey(table, variant, budget, suite, refurbish, noise)


def test_comparison_pairs_come_in_table_order() -> None:
    keys = [
        _k("table3", "lbw", 10, "nc-regular", 0.5, 2.0),
        _k("table3", "lbw", 10, "nc-regular", None, 2.0),
        _k("table3", "lbw", 10, "nc-regular", 0.5, 1.0),
        _k("table3", "lbw", 10, "nc-regular", None, 1.0),
        _k("table2", "lbw", None, "t3-ob"),
        _k("table2", "ego", None, "t3-ob"),
        _k("table2", "lbw", 0.5, "t3-ob"),
        _k("table2", "ego", 0.5, "t3-ob"),
        _k("table2", "lbw", 10, "t3-ob"),
        _k("table2", "ego", 10, "t3-ob"),
        _k("table1", "abc", 10, "nc-regular", 0.5),
        _k("table1", "abc", 10, "nc-regular"),
        _k("table1", "lbw", 10, "nc-regular", 0.5),
        _k("table1", "lbw", 10, "nc-regular", 0.25),
        _k("table1", "lbw", 10, "ob"),
        _k("table1", "lbw", 10, "nc-dense"),
        _k("table1", "lbw", 10, "nc-regular"),
        _k("table1", "ego", 10, "ob"),
        _k("table1", "ego", 10, "nc-dense"),
        _k("table1", "ego", 10, "nc-regular"),
        _k("table1", "lbw", 60, "nc-regular"),
        _k("table1", "ego", 60, "nc-regular"),
        _k("expert", "expert", None, "nc-regular"),
        _k("table9", "lbw", 60, "ob"),
        _k("table9", "ego", 60, "ob"),
        _k("table9", "lbw", None, "ob"),
        _k("table9", "ego", None, "ob"),
    ]
    got = [
        (a.table, a.variant, a.budget, a.suite, a.refurbish, a.wp_noise, b.variant, b.budget)
        for a, b in comparison_pairs(keys)
    ]
    assert got == [
        ("table1", "lbw", 60, "nc-regular", None, 0.0, "ego", 60),
        ("table1", "lbw", 10, "nc-regular", None, 0.0, "ego", 10),
        # the data-efficiency pair: LbW on 10 minutes against Ego on the suite's most data
        ("table1", "lbw", 10, "nc-regular", None, 0.0, "ego", 60),
        ("table1", "lbw", 10, "nc-regular", 0.25, 0.0, "lbw", 10),
        ("table1", "lbw", 10, "nc-regular", 0.5, 0.0, "lbw", 10),
        ("table1", "abc", 10, "nc-regular", 0.5, 0.0, "abc", 10),
        # no 60-minute Ego on NC-D or OB: no data-efficiency pair there
        ("table1", "lbw", 10, "nc-dense", None, 0.0, "ego", 10),
        ("table1", "lbw", 10, "ob", None, 0.0, "ego", 10),
        # Table 2's budgets are not data budgets: no data-efficiency pair
        ("table2", "lbw", 10, "t3-ob", None, 0.0, "ego", 10),
        ("table2", "lbw", 0.5, "t3-ob", None, 0.0, "ego", 0.5),
        ("table2", "lbw", None, "t3-ob", None, 0.0, "ego", None),
        ("table3", "lbw", 10, "nc-regular", 0.5, 1.0, "lbw", 10),
        ("table3", "lbw", 10, "nc-regular", 0.5, 2.0, "lbw", 10),
        # tables of other names come last; the reference rows among them are skipped
        ("table9", "lbw", 60, "ob", None, 0.0, "ego", 60),
        ("table9", "lbw", None, "ob", None, 0.0, "ego", None),
    ]


def test_a_refurbished_row_is_compared_with_its_plain_row_only() -> None:
    plain, refurbished, ego = (
        _k("table1", "lbw", 10, "ob"),
        _k("table1", "lbw", 10, "ob", 0.5),
        _k("table1", "ego", 10, "ob"),
    )
    assert comparison_pairs([refurbished, plain, ego]) == [(plain, ego), (refurbished, plain)]
    # a Table 3 row without noise or refurbishment is no comparison of the paper's
    assert comparison_pairs([_k("table3", "lbw", 10, "ob"), _k("table3", "ego", 10, "ob")]) == []


def test_row_labels_name_noisy_and_table3_rows_in_full() -> None:
    assert row_label(_k("table1", "lbw", 10, "ob")) == "lbw"
    assert row_label(_k("table3", "lbw", 10, "ob")) == "lbw 10 min, noise 0 m"
    assert row_label(_k("table1", "lbw", 10, "ob"), detailed=True) == "lbw 10 min, noise 0 m"


def test_comparisons_skip_cells_without_episode_outcomes() -> None:
    a, b = _k("table1", "lbw", 10, "ob"), _k("table1", "ego", 10, "ob")
    assert comparisons({a: Outcomes.from_seeds([{"e0": True}]), b: None}) == []
    assert comparisons({a: None, b: Outcomes.from_seeds([{"e0": True}])}) == []


# --- the OB ceiling note ----------------------------------------------------------------------------


def _high() -> dict[str, Any]:
    return {
        "table1": {"ego": {"10": {"ob": _c(100)}}},
        "table2": {"ego": {"ob": _c(100)}},
        "table3": {"row": {"ob": _c(100)}},
        "expert": {"ob": _c(100)},
        "oracle": {"ob": _c(100)},
    }


def test_a_suite_is_at_the_ceiling_when_every_row_is_within_the_margin() -> None:
    assert ceiling_suites(_high()) == ["ob"]
    assert ceiling_suites({"expert": {"t3-ob": _c(95.0)}}) == ["t3-ob"]  # the margin is inclusive
    assert ceiling_suites({"expert": {"t3-ob": _c(94.9)}}) == []


@pytest.mark.parametrize(
    "where",
    [("table1", "ego", "10"), ("table2", "ego"), ("table3", "row"), ("expert",), ("oracle",)],
)
def test_any_row_below_the_margin_means_no_ceiling(where: tuple[str, ...]) -> None:
    result = _high()
    cells = result
    for part in where:
        cells = cells[part]
    cells["ob"] = _c(80)
    assert ceiling_suites(result) == []


# --- markdown -------------------------------------------------------------------------------------

FULL: dict[str, Any] = {
    "table1": {
        "ego": {
            "5": {"nc-regular": _c(40, 30, 50), "ob": _c(80, 70, 90)},
            "10": {"nc-regular": _c(44, 34, 54, n=1), "ob": _c(60, std=5.0)},
        },
        "custom": {"10": {"nc-regular": _c(None)}},
    },
    "table2": {
        "ego": {"t3-nc-regular": _c(50, 40, 60), "t3-ob": _c(97, 90, 100)},
        "mine": {"t3-nc-regular": _c(20, 10, 30)},
    },
    "table3": {
        "lbw 10 min, noise 1 m": {"nc-regular": _c(30, 20, 40)},
        "lbw 10 min, noise 1 m, refurbish 0.5": {"ob": _c(99, 95, 100), "nc-regular": _c(35, 25, 45)},
    },
    "expert": {
        "nc-regular": _c(100, 100, 100, n=1),
        "ob": _c(98, 94, 100, n=1),
        "t3-ob": _c(100, 100, 100, n=1),
    },
    "oracle": {"nc-regular": _c(96, 90, 100, n=1)},
    "comparisons": [
        {
            "a": "lbw",
            "b": "ego",
            "budget": 10.0,
            "budget_b": 10.0,
            "suite": "nc-regular",
            "diff": 12.0,
            "ci95": [0.6, 22.0],
            "episodes": 50,
        },
        {
            "a": "lbw",
            "b": "ego",
            "budget": 5.0,
            "budget_b": 10.0,
            "suite": "ob",
            "diff": -4.0,
            "ci95": [-10.0, 2.0],
            "episodes": 50,
        },
        {
            "a": "lbw-late",
            "b": "lbw-early",
            "budget": None,
            "budget_b": None,
            "suite": "t3-ob",
            "diff": -9.0,
            "ci95": [-15.0, -3.0],
            "episodes": 25,
        },
        {
            "a": "lbw 10 min, noise 1 m, refurbish 0.5",
            "b": "lbw 10 min, noise 1 m",
            "budget": 2.5,
            "budget_b": 2.5,
            "suite": "my-suite",
            "diff": 0.4,
            "ci95": [-0.6, 1.4],
            "episodes": 7,
        },
    ],
}

FULL_MARKDOWN = """\
**Table 1** (Town02, success % [95 % CI] / the paper's mean ± std)

| variant | 10 min NC-R | 10 min OB | 5 min NC-R | 5 min OB |
|---|---|---|---|---|
| Ego | 44 [34, 54] / 24 ± 1 | 60 ± 5 (n=3) / 64 ± 1 | 40 [30, 50] (n=3) | 80 [70, 90] (n=3) |
| custom | - | - | - | - |
| Expert (reference) | 100 [100, 100] | 98 [94, 100] | 100 [100, 100] | 98 [94, 100] |
| Oracle (reference) | 96 [90, 100] | - | 96 [90, 100] | - |

**Table 2** (Town03 after adaptation, success % [95 % CI] / the paper's)

| row | T3 NC-R | T3 OB |
|---|---|---|
| Ego | 50 [40, 60] (n=3) / 40 | 97 [90, 100] (n=3) / 60 |
| mine | 20 [10, 30] (n=3) | - |
| Expert (reference) | - | 100 [100, 100] |

**Table 3** (waypoint noise, success % [95 % CI] / the paper's mean ± std)

| row | NC-R | OB |
|---|---|---|
| lbw 10 min, noise 1 m | 30 [20, 40] (n=3) | - |
| lbw 10 min, noise 1 m, refurbish 0.5 | 35 [25, 45] (n=3) | 99 [95, 100] (n=3) |

Expert success % [95 % CI]: nc-regular 100 [100, 100], ob 98 [94, 100], t3-ob 100 [100, 100]

Oracle success % [95 % CI]: nc-regular 96 [90, 100]

**Paired comparisons** (A - B in points over the same episodes, 95 % CI)

| A - B | budget | suite | diff [95 % CI] | episodes | CI excludes 0 |
|---|---|---|---|---|---|
| LbW - Ego | 10 min | NC-R | +12 [+1, +22] | 50 | yes: A better |
| LbW - Ego | 5 vs 10 min | OB | -4 [-10, +2] | 50 | no |
| LbW + vis late - LbW + vis early | - | T3 OB | -9 [-15, -3] | 25 | yes: B better |
| lbw 10 min, noise 1 m, refurbish 0.5 - lbw 10 min, noise 1 m | 2.5 min | my-suite | +0 [-1, +1] | 7 | no |

"""
FULL_MARKDOWN += (
    "Note: t3-ob is not discriminating here: the expert, the oracle and every model score within 5 "
    "points of 100 % on it.\n"
)


def test_the_markdown_of_every_table_is_exact() -> None:
    assert markdown(FULL).splitlines() == FULL_MARKDOWN.splitlines()
    assert markdown(FULL) == FULL_MARKDOWN


def test_the_markdown_of_table3_alone() -> None:
    result = {
        "table1": {},
        "table2": {},
        "table3": {"ego 10 min, noise 2 m": {"nc-dense": _c(10, 0, 20)}},
        "expert": {},
        "oracle": {},
    }
    assert markdown(result) == (
        "\n**Table 3** (waypoint noise, success % [95 % CI] / the paper's mean ± std)\n\n"
        "| row | NC-D |\n|---|---|\n"
        "| ego 10 min, noise 2 m | 10 [0, 20] (n=3) |\n"
    )


def test_the_markdown_names_every_suite_and_keeps_unknown_ones() -> None:
    result = {
        "table1": {"ego": {"10": {"nc-empty": _c(90, 80, 100, n=1), "nc-dense": _c(20, 10, 30, n=1)}}},
        "table2": {},
        "table3": {"ego 10 min, noise 2 m": {"my-suite": _c(10, 0, 20, n=1)}},
        "expert": {},
        "oracle": {},
    }
    lines = markdown(result).splitlines()
    assert "| variant | 10 min NC-D | 10 min NC-E |" in lines  # the paper's suite order
    assert "| ego 10 min, noise 2 m | 10 [0, 20] |" in lines and "| row | my-suite |" in lines
