"""The paper's tables from a plan's benchmark results: JSON cells and markdown beside the paper.

A cell is success % as ``{"mean", "std", "n"}`` over training seeds (population std, 0 for one
seed). ``table1[variant][budget][suite]``; ``table2[variant][suite]`` (Town03 suites);
``table3[row][suite]`` (waypoint noise with and without refurbishment); ``expert[suite]``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from lbw.pipeline import Step

SUITE_NAMES = {"nc-regular": "NC-R", "nc-dense": "NC-D", "ob": "OB", "nc-empty": "NC-E"}
VARIANT_NAMES = {
    "ego": "Ego",
    "lbw": "LbW",
    "lbw-early": "LbW + vis early",
    "lbw-late": "LbW + vis late",
    "expert": "Expert",
}
# PROTOCOL.md: the paper's Table 1, success % (mean, std) per variant, budget and suite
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


def success_cell(rates: list[float]) -> dict[str, Any]:
    """``{"mean", "std", "n"}`` of success rates (0..1) in percent: population std, 0 for one run."""
    pct = [100.0 * r for r in rates]
    mean = math.fsum(pct) / len(pct)  # plain floats: statistics.pstdev's exact fractions cost
    std = math.sqrt(math.fsum((p - mean) ** 2 for p in pct) / len(pct))  # a quarter of /api/results
    return {"mean": round(mean, 1), "std": round(std, 1), "n": len(pct)}


def table3_row(tags: dict[str, Any]) -> str:
    row = f"{tags['variant']} {tags['budget']:g} min, noise {tags['wp_noise']:g} m"
    return row + (f", refurbish {tags['refurbish']:g}" if tags["refurbish"] is not None else "")


def tables(steps: list[Step], results: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The tables of every bench step that has a result."""
    groups: dict[tuple[str, ...], list[float]] = {}
    expert: dict[str, float] = {}
    for s in steps:
        if s.kind != "bench" or s.key not in results:
            continue
        t, rate = s.tags, float(results[s.key]["success_rate"])
        if t["table"] == "expert":
            expert[t["suite"]] = round(100.0 * rate, 1)
        elif t["table"] == "table3":
            groups.setdefault(("table3", table3_row(t), t["suite"]), []).append(rate)
        elif t["suite"].startswith("t3-"):
            groups.setdefault(("table2", t["variant"], t["suite"]), []).append(rate)
        else:
            groups.setdefault(("table1", t["variant"], f"{t['budget']:g}", t["suite"]), []).append(rate)
    out: dict[str, Any] = {"table1": {}, "table2": {}, "table3": {}, "expert": expert}
    for key, rates in groups.items():
        node = out[key[0]]
        for part in key[1:-1]:
            node = node.setdefault(part, {})
        node[key[-1]] = success_cell(rates)
    return out


def _fmt(cell: dict[str, Any] | None) -> str:
    if cell is None:
        return "-"
    return f"{cell['mean']:.0f} ± {cell['std']:.0f}" + (f" (n={cell['n']})" if cell["n"] != 1 else "")


def _suites_of(rows: dict[str, dict[str, Any]]) -> list[str]:
    seen: list[str] = []
    for cells in rows.values():
        for suite in cells:
            if suite not in seen:
                seen.append(suite)
    return seen


def markdown(result: dict[str, Any]) -> str:
    """Table 1 (ours and the paper's per cell), Table 2, Table 3 and the expert row."""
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
        parts.append("**Table 1** (Town02, success %, ours / paper)\n")
        parts.append("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
        for variant, by_budget in t1.items():
            cells = []
            for b in budgets:
                for s in suites:
                    paper = PAPER_TABLE1.get(variant, {}).get(b, {}).get(s)
                    ours = _fmt(by_budget.get(b, {}).get(s))
                    cells.append(ours + (f" / {paper[0]} ± {paper[1]}" if paper else ""))
            parts.append(f"| {VARIANT_NAMES.get(variant, variant)} | " + " | ".join(cells) + " |")
        expert = result["expert"]
        cells = [f"{expert[s]:.0f}" if s in expert else "-" for b in budgets for s in suites]
        parts.append("| Expert (reference) | " + " | ".join(cells) + " |")
    for name, title in (
        ("table2", "**Table 2** (Town03 after adaptation, ours / paper)"),
        ("table3", "**Table 3** (waypoint noise)"),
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
            published = PAPER_TABLE2.get(row, {}) if name == "table2" else {}
            shown = [_fmt(cells.get(s)) + (f" / {published[s]}" if s in published else "") for s in cols]
            parts.append(f"| {VARIANT_NAMES.get(row, row)} | " + " | ".join(shown) + " |")
    if result["expert"]:
        parts.append("\nExpert success %: " + ", ".join(f"{s} {v:.0f}" for s, v in result["expert"].items()))
    return "\n".join(parts) + "\n"
