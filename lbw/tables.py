"""The paper's tables from a plan's benchmark results: JSON cells and markdown beside the paper.

A cell is success % as ``{"mean", "std", "n", "ci95": [lo, hi]}`` over training seeds: the mean of
the seeds' success rates, their population std (0 for one seed), n = seeds, and the 95 % bootstrap
CI over episodes and seeds (``lbw.stats``; ``ci95`` is None for results without per-episode
outcomes). ``table1[variant][budget][suite]``; ``table2[variant][suite]`` (Town03 suites);
``table3[row][suite]`` (waypoint noise with and without refurbishment); the reference rows
``expert[suite]`` (the privileged autopilot) and ``oracle[suite]`` (true-route waypoints at the
expert's speeds through the learned agent's controller) are cells too, with n = 1.

``comparisons``: the paper's comparisons that the plan's cells allow, each a **paired** difference
A - B in percentage points over the episodes both cells ran (``lbw.stats.paired_difference``):
every LbW variant vs Ego at the same budget and suite, LbW + late vs LbW + early, and refurbished
vs not (the same variant, budget and noise with and without a refurbishment beta).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any, NamedTuple

from lbw.stats import Outcomes, cell_summary, excludes_zero, merge_runs, paired_difference

SUITE_NAMES = {
    "nc-regular": "NC-R",
    "nc-dense": "NC-D",
    "ob": "OB",
    "nc-empty": "NC-E",
    "t3-nc-regular": "T3 NC-R",
    "t3-nc-dense": "T3 NC-D",
    "t3-ob": "T3 OB",
}
VARIANT_NAMES = {
    "ego": "Ego",
    "lbw": "LbW",
    "lbw-early": "LbW + vis early",
    "lbw-late": "LbW + vis late",
    "expert": "Expert",
    "oracle": "Oracle",
}
REFERENCES = ("expert", "oracle")
"""Rows benched without a model: the tables (and table tags) of the same names."""
LBW_VARIANTS = ("lbw", "lbw-early", "lbw-late")
VARIANT_ORDER = ("ego", *LBW_VARIANTS)
SUITE_ORDER = ("nc-regular", "nc-dense", "ob", "nc-empty", "t3-nc-regular", "t3-nc-dense", "t3-ob")
OB_SUITES = ("ob", "t3-ob")
CEILING_MARGIN = 5.0
"""[points] a suite whose every row (models, expert, oracle) scores at least 100 - this is marked
as not discriminating."""
# docs/protocol.md: the paper's Table 1, success % (mean, std) per variant, budget and suite
PAPER_TABLE1: dict[str, dict[str, dict[str, tuple[int, int]]]] = {
    "ego": {
        "60": {"nc-regular": (46, 1), "nc-dense": (18, 1), "ob": (56, 1)},
        "30": {"nc-regular": (26, 2), "nc-dense": (12, 1), "ob": (68, 1)},
        "10": {"nc-regular": (24, 1), "nc-dense": (0, 0), "ob": (64, 1)},
    },
    "lbw": {
        "60": {"nc-regular": (64, 1), "nc-dense": (24, 1), "ob": (74, 1)},
        "30": {"nc-regular": (52, 0), "nc-dense": (24, 0), "ob": (68, 1)},
        "10": {"nc-regular": (34, 1), "nc-dense": (6, 1), "ob": (82, 4)},
    },
    "lbw-early": {
        "60": {"nc-regular": (52, 1), "nc-dense": (24, 0), "ob": (76, 1)},
        "30": {"nc-regular": (54, 1), "nc-dense": (18, 1), "ob": (72, 3)},
        "10": {"nc-regular": (28, 1), "nc-dense": (6, 1), "ob": (64, 1)},
    },
    "lbw-late": {
        "60": {"nc-regular": (92, 3), "nc-dense": (24, 0), "ob": (92, 1)},
        "30": {"nc-regular": (74, 2), "nc-dense": (24, 0), "ob": (92, 0)},
        "10": {"nc-regular": (52, 1), "nc-dense": (20, 2), "ob": (68, 1)},
    },
}
PAPER_TABLE2 = {  # Town03 after adaptation, NC-R / NC-D / OB
    "ego": {"t3-nc-regular": 40, "t3-nc-dense": 40, "t3-ob": 60},
    "lbw": {"t3-nc-regular": 60, "t3-nc-dense": 60, "t3-ob": 80},
    "lbw-early": {"t3-nc-regular": 60, "t3-nc-dense": 60, "t3-ob": 60},
    "lbw-late": {"t3-nc-regular": 100, "t3-nc-dense": 40, "t3-ob": 100},
}
PAPER_TABLE3 = {  # late fusion, 60 minutes with waypoint noise (mean, std), Town02 and Town03
    "noisy": {
        "nc-regular": (64, 0), "nc-dense": (32, 3), "ob": (86, 1),
        "t3-nc-regular": (40, 0), "t3-nc-dense": (30, 1), "t3-ob": (60, 0),
    },
    "refurbished": {
        "nc-regular": (80, 1), "nc-dense": (36, 0), "ob": (96, 0),
        "t3-nc-regular": (60, 0), "t3-nc-dense": (40, 0), "t3-ob": (60, 0),
    },
}  # fmt: skip


class CellKey(NamedTuple):
    """What a results cell is a cell of (its bench steps' tags)."""

    table: str  # table1 | table2 | table3 | expert | oracle
    variant: str
    budget: float | None  # [min]; None for the reference rows
    suite: str
    refurbish: float | None  # beta; None = off
    wp_noise: float  # [m]


def table_of(tags: Mapping[str, Any]) -> str:
    """The table a bench result belongs to: its ``table`` tag (Town03 suites make Table 2), or
    for untagged results the reference row of its variant, else Table 2 or 1 by the suite."""
    table, suite = tags.get("table"), str(tags.get("suite") or "")
    if table in (None, "table1") and tags.get("variant") in REFERENCES:
        return str(tags["variant"])
    if table in (None, "table1"):
        return "table2" if suite.startswith("t3-") else "table1"
    return str(table)


def cell_key(tags: Mapping[str, Any]) -> CellKey:
    table = table_of(tags)
    budget = tags.get("budget")
    return CellKey(
        table=table,
        variant=str(tags.get("variant") or table),
        budget=None if budget is None or table in REFERENCES else float(budget),
        suite=str(tags.get("suite") or ""),
        refurbish=None if tags.get("refurbish") is None else float(tags["refurbish"]),
        wp_noise=float(tags.get("wp_noise") or 0.0),
    )


def episode_outcomes(result: Mapping[str, Any]) -> list[tuple[str, bool]] | None:
    """``(episode id, success)`` of a bench result's ``episode_results``; None when it has none."""
    episodes = result.get("episode_results")
    if not episodes:
        return None
    return [(str(e.get("episode", i)), e.get("outcome") == "success") for i, e in enumerate(episodes)]


def success_cell(rates: list[float]) -> dict[str, Any]:
    """A cell from success rates (0..1) alone, for results without per-episode outcomes: mean and
    population std in percent, ``ci95`` None."""
    if not rates:
        return {"mean": None, "std": None, "n": 0, "ci95": None}
    pct = [100.0 * r for r in rates]
    mean = sum(pct) / len(pct)
    std = (sum((p - mean) ** 2 for p in pct) / len(pct)) ** 0.5
    return {"mean": round(mean, 1), "std": round(std, 1), "n": len(pct), "ci95": None}


class SampleSet(NamedTuple):
    """One training seed's runs of a cell: its episodes (merged by id), or only a success rate."""

    episodes: dict[str, bool] | None
    rate: float | None  # 0..1, used when no run has per-episode outcomes


def sample_set(runs: Sequence[tuple[list[tuple[str, bool]] | None, float | None, int]]) -> SampleSet:
    """``runs``: (episode outcomes or None, success rate, episode count) in recording order. The
    runs with outcomes are merged by episode id (a re-run episode counts once); without any, the
    rate of the run with the most episodes stands for the seed."""
    with_episodes = [eps for eps, _, _ in runs if eps]
    if with_episodes:
        return SampleSet(merge_runs(with_episodes), None)
    rated = [(n, i, rate) for i, (_, rate, n) in enumerate(runs) if rate is not None]
    return SampleSet(None, max(rated)[2] if rated else None)


def summarize(sets: Iterable[SampleSet]) -> tuple[dict[str, Any], Outcomes | None]:
    """A cell and its outcomes (None unless every seed has per-episode outcomes)."""
    sets = [s for s in sets if s.episodes or s.rate is not None]
    if sets and all(s.episodes for s in sets):
        outcomes = Outcomes.from_seeds(s.episodes or {} for s in sets)
        return cell_summary(outcomes), outcomes
    rates = [s.rate if s.episodes is None else sum(s.episodes.values()) / len(s.episodes) for s in sets]
    return success_cell([r for r in rates if r is not None]), None


def table3_row(tags: Mapping[str, Any]) -> str:
    row = f"{tags['variant']} {tags['budget']:g} min, noise {tags['wp_noise'] or 0:g} m"
    return row + (f", refurbish {tags['refurbish']:g}" if tags.get("refurbish") is not None else "")


def paper_table3(row: str) -> dict[str, tuple[int, int]]:
    """The paper's Table 3 cells (mean, std) for one of our Table 3 rows (``table3_row``): the
    paper's rows are late fusion on the hour of data with waypoint noise, without and with
    refurbishment; other rows have none."""
    if not row.startswith("lbw-late 60 min, noise ") or row.startswith("lbw-late 60 min, noise 0 m"):
        return {}
    return PAPER_TABLE3["refurbished" if ", refurbish " in row else "noisy"]


def _plain(key: CellKey) -> bool:
    """A row without refurbishment or waypoint noise."""
    return key.refurbish is None and key.wp_noise == 0


def row_label(key: CellKey, detailed: bool = False) -> str:
    """How a comparison names a cell: its variant, or (``detailed``, and for noisy rows) its
    Table 3 row."""
    if not detailed and _plain(key) and key.table != "table3":
        return key.variant
    return table3_row(key._asdict())


def comparison_pairs(keys: Iterable[CellKey]) -> list[tuple[CellKey, CellKey]]:
    """(A, B) for every comparison the paper makes that these cells allow, in table order: each
    LbW variant vs Ego and late vs early fusion (plain rows of Tables 1 and 2: same budget and
    suite), each LbW variant of Table 1 vs Ego on the largest budget of its suite when that is
    larger (the paper's data-efficiency claim: LbW on 10 minutes against Ego on an hour), and each
    refurbished row vs the same variant, budget, suite and noise without (a Table 3 row, or the
    plain Table 1 row when the noise is 0)."""
    present = set(keys)
    most_ego: dict[str, float] = {}  # suite -> the largest budget of a plain Table 1 Ego row
    for k in present:
        if k.table == "table1" and k.variant == "ego" and _plain(k) and k.budget:
            most_ego[k.suite] = max(k.budget, most_ego.get(k.suite, 0.0))
    pairs: list[tuple[CellKey, CellKey]] = []
    for a in sorted(present, key=_sort_key):
        if a.table in REFERENCES:
            continue
        wanted: list[CellKey] = []
        if _plain(a) and a.table != "table3":
            if a.variant in LBW_VARIANTS:
                wanted.append(a._replace(variant="ego"))
                most = most_ego.get(a.suite, 0.0) if a.table == "table1" else 0.0
                if a.budget is not None and most > a.budget:
                    wanted.append(a._replace(variant="ego", budget=most))
            if a.variant == "lbw-late":
                wanted.append(a._replace(variant="lbw-early"))
        elif a.refurbish is not None:
            wanted.append(a._replace(refurbish=None, table="table3" if a.wp_noise else "table1"))
        pairs += [(a, b) for b in wanted if b in present]
    return pairs


def _sort_key(k: CellKey) -> tuple:
    def rank(value: str, order: Sequence[str]) -> int:
        return order.index(value) if value in order else len(order)

    return (
        rank(k.table, ("table1", "table2", "table3")),
        -(k.budget or 0.0),
        rank(k.suite, SUITE_ORDER),
        k.suite,
        rank(k.variant, VARIANT_ORDER),
        k.variant,
        k.wp_noise,
        -1.0 if k.refurbish is None else k.refurbish,
    )


def comparison(a: CellKey, b: CellKey, diff: Mapping[str, Any]) -> dict[str, Any]:
    """``{"a", "b", "budget", "budget_b", "suite", "diff", "ci95": [lo, hi], "episodes"}``:
    ``budget`` is A's, ``budget_b`` B's (they differ in the data-efficiency pairs)."""
    detailed = a.refurbish is not None  # refurbished vs not: both rows named in full
    return {
        "a": row_label(a, detailed),
        "b": row_label(b, detailed),
        "budget": a.budget,
        "budget_b": b.budget,
        "suite": a.suite,
        "diff": diff["diff"],
        "ci95": diff["ci95"],
        "episodes": diff["episodes"],
    }


def comparisons(cells: Mapping[CellKey, Outcomes | None]) -> list[dict[str, Any]]:
    """The paired differences of :func:`comparison_pairs` whose cells both have per-episode
    outcomes and share episodes."""
    out = []
    for a, b in comparison_pairs(cells):
        oa, ob = cells[a], cells[b]
        diff = paired_difference(oa, ob) if oa is not None and ob is not None else None
        if diff is not None:
            out.append(comparison(a, b, diff))
    return out


def tables(rows: Iterable[tuple[Mapping[str, Any], Mapping[str, Any]]]) -> dict[str, Any]:
    """The tables of bench results given as ``(tags, result)`` rows (``lbw.pipeline.bench_rows``
    makes them from a plan), the reference rows and the comparisons; the tags decide the cell
    (:func:`cell_key`) and the training seed."""
    runs: dict[CellKey, dict[Any, list]] = {}
    for tags, result in rows:
        rate = result.get("success_rate")
        run = (
            episode_outcomes(result),
            None if rate is None else float(rate),
            int(result.get("episodes") or 0),
        )
        runs.setdefault(cell_key(tags), {}).setdefault(tags.get("seed"), []).append(run)
    out: dict[str, Any] = {"table1": {}, "table2": {}, "table3": {}, "expert": {}, "oracle": {}}
    outcomes: dict[CellKey, Outcomes | None] = {}
    for key in runs:  # the plan's order
        cell, outcomes[key] = summarize(sample_set(r) for r in runs[key].values())
        if key.table == "table1":
            out["table1"].setdefault(key.variant, {}).setdefault(f"{key.budget:g}", {})[key.suite] = cell
        elif key.table == "table2":
            out["table2"].setdefault(key.variant, {})[key.suite] = cell
        elif key.table == "table3":
            out["table3"].setdefault(table3_row(key._asdict()), {})[key.suite] = cell
        else:
            out.setdefault(key.table, {})[key.suite] = cell
    out["comparisons"] = comparisons(outcomes)
    return out


def paper_cells(out: Mapping[str, Any]) -> dict[str, Any]:
    """The paper's numbers for those cells of ``out`` (:func:`tables`) that the paper has, in the
    shape of the tables: ``table1`` variant -> budget -> suite -> ``{"mean", "std"}``, ``table2``
    variant -> suite -> ``{"mean"}`` (our copy of the paper's Table 2 has its means only),
    ``table3`` row -> suite -> ``{"mean", "std"}``."""
    t1: dict[str, Any] = {}
    for variant, by_budget in out.get("table1", {}).items():
        for budget, by_suite in by_budget.items():
            for suite in by_suite:
                if (cell := PAPER_TABLE1.get(variant, {}).get(budget, {}).get(suite)) is not None:
                    t1.setdefault(variant, {}).setdefault(budget, {})[suite] = {
                        "mean": cell[0],
                        "std": cell[1],
                    }
    t2: dict[str, Any] = {}
    for variant, by_suite in out.get("table2", {}).items():
        for suite in by_suite:
            if (mean := PAPER_TABLE2.get(variant, {}).get(suite)) is not None:
                t2.setdefault(variant, {})[suite] = {"mean": mean}
    t3: dict[str, Any] = {}
    for row, by_suite in out.get("table3", {}).items():
        published = paper_table3(row)
        for suite in by_suite:
            if suite in published:
                t3.setdefault(row, {})[suite] = {"mean": published[suite][0], "std": published[suite][1]}
    return {"table1": t1, "table2": t2, "table3": t3}


# --- markdown -------------------------------------------------------------------------------------


def _num(v: float) -> str:
    return f"{v:.0f}"


def _fmt(cell: Mapping[str, Any] | None) -> str:
    """``48 [38, 58]`` (mean and 95 % CI), ``(n=3)`` when not one seed; ``48 ± 2`` without a CI."""
    if cell is None or cell.get("mean") is None:
        return "-"
    ci = cell.get("ci95")
    text = _num(cell["mean"]) + (f" [{_num(ci[0])}, {_num(ci[1])}]" if ci else f" ± {_num(cell['std'])}")
    return text + (f" (n={cell['n']})" if cell["n"] != 1 else "")


def _suites_of(rows: Mapping[str, Mapping[str, Any]]) -> list[str]:
    seen: list[str] = []
    for cells in rows.values():
        for suite in cells:
            if suite not in seen:
                seen.append(suite)
    return seen


def ceiling_suites(result: Mapping[str, Any], margin: float = CEILING_MARGIN) -> list[str]:
    """OB suites on which the expert, the oracle and every model score within ``margin`` points of
    100 %: they cannot tell the rows apart."""
    out = []
    for suite in OB_SUITES:
        means = [
            c[suite]["mean"] for c in _all_rows(result) if suite in c and c[suite].get("mean") is not None
        ]
        if means and min(means) >= 100.0 - margin:
            out.append(suite)
    return out


def _all_rows(result: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    rows: list[Mapping[str, Any]] = [c for v in result.get("table1", {}).values() for c in v.values()]
    rows += list(result.get("table2", {}).values()) + list(result.get("table3", {}).values())
    return rows + [result.get(r, {}) for r in REFERENCES]


def _reference_rows(result: Mapping[str, Any], columns: list[str], repeat: int = 1) -> list[str]:
    lines = []
    for ref in REFERENCES:
        cells = result.get(ref) or {}
        if any(s in cells for s in columns):
            shown = [_fmt(cells.get(s)) for _ in range(repeat) for s in columns]
            lines.append(f"| {VARIANT_NAMES[ref]} (reference) | " + " | ".join(shown) + " |")
    return lines


def comparisons_markdown(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    if not rows:
        return []
    lines = [
        "\n**Paired comparisons** (A - B in points over the same episodes, 95 % CI)\n",
        "| A - B | budget | suite | diff [95 % CI] | episodes | CI excludes 0 |\n|---|---|---|---|---|---|",
    ]
    for c in rows:
        a, b = VARIANT_NAMES.get(c["a"], c["a"]), VARIANT_NAMES.get(c["b"], c["b"])
        budget = "-" if c["budget"] is None else f"{c['budget']:g} min"
        if c["budget_b"] != c["budget"]:  # a data-efficiency pair
            budget = f"{c['budget']:g} vs {c['budget_b']:g} min"
        lo, hi = c["ci95"]
        verdict = ("yes: A better" if lo > 0 else "yes: B better") if excludes_zero(c["ci95"]) else "no"
        lines.append(
            f"| {a} - {b} | {budget} | {SUITE_NAMES.get(c['suite'], c['suite'])} | "
            f"{c['diff']:+.0f} [{lo:+.0f}, {hi:+.0f}] | {c['episodes']} | {verdict} |"
        )
    return lines


def _paper_mean_std(cells: Mapping[str, tuple[int, int]]) -> dict[str, str]:
    return {s: f"{m} ± {sd}" for s, (m, sd) in cells.items()}


def markdown(result: dict[str, Any]) -> str:
    """Table 1 (ours with the paper's beside each cell), Table 2, Table 3, the expert and oracle
    reference rows, the paired comparisons, and a note on OB suites at the ceiling."""
    parts: list[str] = []
    t1 = result["table1"]
    budgets = sorted({b for v in t1.values() for b in v}, key=float, reverse=True)
    suites = [
        s
        for s in ("nc-regular", "nc-dense", "ob", "nc-empty")
        if any(s in c for v in t1.values() for c in v.values())
    ]
    if t1:
        head = ["variant"] + [f"{b} min {SUITE_NAMES.get(s, s)}" for b in budgets for s in suites]
        parts.append("**Table 1** (Town02, success % [95 % CI] / the paper's mean ± std)\n")
        parts.append("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
        for variant, by_budget in t1.items():
            cells = []
            for b in budgets:
                for s in suites:
                    paper = PAPER_TABLE1.get(variant, {}).get(b, {}).get(s)
                    ours = _fmt(by_budget.get(b, {}).get(s))
                    cells.append(ours + (f" / {paper[0]} ± {paper[1]}" if paper else ""))
            parts.append(f"| {VARIANT_NAMES.get(variant, variant)} | " + " | ".join(cells) + " |")
        parts += _reference_rows(result, suites, repeat=len(budgets))
    for name, title in (
        ("table2", "**Table 2** (Town03 after adaptation, success % [95 % CI] / the paper's)"),
        ("table3", "**Table 3** (waypoint noise, success % [95 % CI] / the paper's mean ± std)"),
    ):
        rows = result[name]
        if not rows:
            continue
        cols = _suites_of(rows)
        parts.append(f"\n{title}\n")
        parts.append(
            "| row | " + " | ".join(SUITE_NAMES.get(s, s) for s in cols) + " |\n|---|" + "---|" * len(cols)
        )
        for row, cells in rows.items():
            published: Mapping[str, Any] = (
                PAPER_TABLE2.get(row, {}) if name == "table2" else _paper_mean_std(paper_table3(row))
            )
            shown = [_fmt(cells.get(s)) + (f" / {published[s]}" if s in published else "") for s in cols]
            parts.append(f"| {VARIANT_NAMES.get(row, row)} | " + " | ".join(shown) + " |")
        if name == "table2":
            parts += _reference_rows(result, cols)
    for ref in REFERENCES:
        if result.get(ref):
            listed = ", ".join(f"{s} {_fmt(c)}" for s, c in result[ref].items())
            parts.append(f"\n{VARIANT_NAMES[ref]} success % [95 % CI]: {listed}")
    parts += comparisons_markdown(result.get("comparisons") or [])
    for suite in ceiling_suites(result):
        parts.append(
            f"\nNote: {suite} is not discriminating here: the expert, the oracle and every model score "
            f"within {CEILING_MARGIN:g} points of 100 % on it."
        )
    return "\n".join(parts) + "\n"
