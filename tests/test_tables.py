"""lbw.tables on a plan's bench results made up per episode: cells with CIs, the reference rows,
the paired comparisons and the markdown."""

from __future__ import annotations

from typing import Any

from lbw.pipeline import AblationSpec, StepKind, bench_rows, expand
from lbw.stats import Outcomes, cell_summary, paired_difference
from lbw.tables import CellKey, comparison_pairs, markdown, paper_cells, tables

SPEC = AblationSpec(
    variants=["ego", "lbw", "lbw-late"],
    budgets=[10],
    seeds=[0, 1],
    suites=["nc-regular", "ob"],
    refurbish=[None, 0.5],
    episodes=6,
    validate_models=False,
)
# success per episode (6 episodes) by (variant, refurbish, seed) on nc-regular; OB at the ceiling
NC_R = {
    ("ego", None, 0): [1, 0, 0, 1, 0, 0],
    ("ego", None, 1): [0, 0, 1, 1, 0, 0],
    ("lbw", None, 0): [1, 1, 0, 1, 0, 1],
    ("lbw", None, 1): [1, 0, 1, 1, 1, 0],
    ("lbw-late", None, 0): [1, 1, 1, 1, 0, 1],
    ("lbw-late", None, 1): [1, 1, 1, 1, 1, 0],
    ("lbw", 0.5, 0): [1, 1, 1, 1, 0, 1],
    ("lbw", 0.5, 1): [1, 1, 1, 1, 1, 1],
    ("lbw-late", 0.5, 0): [1, 1, 1, 1, 0, 1],
    ("lbw-late", 0.5, 1): [1, 1, 1, 1, 1, 0],
    ("expert", None, None): [1, 1, 1, 1, 1, 0],
    ("oracle", None, None): [1, 1, 1, 1, 0, 0],
}


def _episodes(suite: str, outcomes: list[int]) -> list[dict[str, Any]]:
    return [
        {"episode": f"{suite}-Town02-r{k:02d}-s0", "outcome": "success" if ok else "collision"}
        for k, ok in enumerate(outcomes)
    ]


def _results(with_episodes: bool = True) -> tuple[list, dict[str, dict[str, Any]]]:
    steps = expand(SPEC)
    results = {}
    for s in steps:
        if s.kind != StepKind.BENCH:
            continue
        t = s.tags
        outcomes = (
            NC_R[(t["variant"], t.get("refurbish"), t.get("seed"))] if t["suite"] == "nc-regular" else [1] * 6
        )
        result: dict[str, Any] = {"success_rate": sum(outcomes) / 6, "episodes": 6}
        if with_episodes:
            result["episode_results"] = _episodes(t["suite"], outcomes)
        results[s.key] = result
    return steps, results


def _cell(*rows: list[int]) -> Outcomes:
    return Outcomes.from_seeds({f"e{j}": bool(v) for j, v in enumerate(r)} for r in rows)


def test_cells_carry_a_ci_computed_from_the_episodes() -> None:
    steps, results = _results()
    out = tables(bench_rows(steps, results))
    ego = out["table1"]["ego"]["10"]["nc-regular"]
    expected = cell_summary(_cell(NC_R[("ego", None, 0)], NC_R[("ego", None, 1)]))
    assert ego == expected and set(ego) == {"mean", "std", "n", "ci95"}
    assert (ego["mean"], ego["std"], ego["n"]) == (33.3, 0.0, 2)
    lo, hi = ego["ci95"]
    assert lo < 33.3 < hi
    assert out["table1"]["lbw"]["10"]["ob"] == {"mean": 100.0, "std": 0.0, "n": 2, "ci95": [100.0, 100.0]}
    assert out["expert"]["nc-regular"]["mean"] == 83.3 and out["expert"]["nc-regular"]["n"] == 1
    assert out["oracle"]["nc-regular"]["mean"] == 66.7 and out["oracle"]["ob"]["ci95"] == [100.0, 100.0]
    assert set(out["table3"]) == {
        "lbw 10 min, noise 0 m, refurbish 0.5",
        "lbw-late 10 min, noise 0 m, refurbish 0.5",
    }


def test_comparisons_are_paired_over_the_same_episodes() -> None:
    steps, results = _results()
    rows = tables(bench_rows(steps, results))["comparisons"]
    pairs = [(c["a"], c["b"], c["suite"]) for c in rows]
    assert pairs == [
        ("lbw", "ego", "nc-regular"),
        ("lbw-late", "ego", "nc-regular"),
        ("lbw", "ego", "ob"),
        ("lbw-late", "ego", "ob"),
        ("lbw 10 min, noise 0 m, refurbish 0.5", "lbw 10 min, noise 0 m", "nc-regular"),
        ("lbw-late 10 min, noise 0 m, refurbish 0.5", "lbw-late 10 min, noise 0 m", "nc-regular"),
        ("lbw 10 min, noise 0 m, refurbish 0.5", "lbw 10 min, noise 0 m", "ob"),
        ("lbw-late 10 min, noise 0 m, refurbish 0.5", "lbw-late 10 min, noise 0 m", "ob"),
    ]  # no late vs early: the plan has no lbw-early
    late = rows[1]
    expected = paired_difference(
        _cell(NC_R[("lbw-late", None, 0)], NC_R[("lbw-late", None, 1)]),
        _cell(NC_R[("ego", None, 0)], NC_R[("ego", None, 1)]),
    )
    assert expected is not None and late == {
        "budget": 10.0,
        "budget_b": 10.0,
        "a": "lbw-late",
        "b": "ego",
        "suite": "nc-regular",
        **expected,
    }
    assert late["diff"] == 50.0 and late["episodes"] == 6 and late["ci95"][0] > 0
    assert rows[2]["diff"] == 0.0 and rows[2]["ci95"] == [0.0, 0.0]  # OB: everyone at 100


def test_comparison_pairs_cover_the_papers_comparisons() -> None:
    def key(
        variant: str, table: str = "table1", refurbish: float | None = None, noise: float = 0.0
    ) -> CellKey:
        return CellKey(table, variant, 60.0, "nc-dense", refurbish, noise)

    keys = [key(v) for v in ("ego", "lbw", "lbw-early", "lbw-late")]
    keys += [
        key("lbw-late", "table3", None, 1.0),
        key("lbw-late", "table3", 0.5, 1.0),
        key("ego", "table3", None, 1.0),
    ]
    keys += [CellKey("expert", "expert", None, "nc-dense", None, 0.0)]
    names = [(a.variant, b.variant, a.refurbish, a.wp_noise) for a, b in comparison_pairs(keys)]
    assert names == [
        ("lbw", "ego", None, 0.0),
        ("lbw-early", "ego", None, 0.0),
        ("lbw-late", "ego", None, 0.0),
        ("lbw-late", "lbw-early", None, 0.0),
        ("lbw-late", "lbw-late", 0.5, 1.0),  # refurbished vs not, at the same noise
    ]


def test_markdown_shows_cis_references_comparisons_and_the_ob_ceiling() -> None:
    steps, results = _results()
    text = markdown(tables(bench_rows(steps, results)))
    assert "| Ego | 33 [" in text and " / 24 ± 1 |" in text  # ours [CI] / the paper's
    assert "| Expert (reference) | 83 [" in text and "| Oracle (reference) | 67 [" in text
    assert "**Paired comparisons**" in text
    assert "| LbW + vis late - Ego | 10 min | NC-R | +50 [" in text and "| yes: A better |" in text
    assert "| LbW - Ego | 10 min | OB | +0 [+0, +0] | 6 | no |" in text
    assert "Note: ob is not discriminating here" in text


def test_results_without_episodes_keep_mean_and_std_without_a_ci() -> None:
    steps, results = _results(with_episodes=False)
    out = tables(bench_rows(steps, results))
    assert out["table1"]["ego"]["10"]["nc-regular"] == {"mean": 33.3, "std": 0.0, "n": 2, "ci95": None}
    assert out["comparisons"] == []
    assert "| Ego | 33 ± 0 (n=2) / 24 ± 1 |" in markdown(out)


def test_the_papers_numbers_stand_beside_the_cells_the_paper_has() -> None:
    """Table 1 by variant, budget and suite; Table 2 by variant and Town03 suite; Table 3 only for
    the paper's rows (late fusion on the hour with noise, with or without refurbishment); cells
    the paper lacks (NC-Empty, a 20-minute budget, a noise-free refurbished row) get nothing."""
    cell = {"mean": 50.0, "std": 0.0, "n": 3, "ci95": [40.0, 60.0]}
    out = {
        "table1": {"lbw-late": {"10": {"nc-regular": cell, "nc-empty": cell}, "20": {"ob": cell}}},
        "table2": {"ego": {"t3-ob": cell}, "expert": {"t3-ob": cell}},
        "table3": {
            "lbw-late 60 min, noise 1 m, refurbish 0.5": {"t3-nc-dense": cell, "nc-empty": cell},
            "lbw-late 60 min, noise 1 m": {"ob": cell},
            "lbw-late 10 min, noise 0 m, refurbish 0.5": {"ob": cell},
        },
    }
    assert paper_cells(out) == {
        "table1": {"lbw-late": {"10": {"nc-regular": {"mean": 52, "std": 1}}}},
        "table2": {"ego": {"t3-ob": {"mean": 60}}},
        "table3": {
            "lbw-late 60 min, noise 1 m, refurbish 0.5": {"t3-nc-dense": {"mean": 40, "std": 0}},
            "lbw-late 60 min, noise 1 m": {"ob": {"mean": 86, "std": 1}},
        },
    }
