"""Two ablation specs that differ in something the tables do not split on (the network's widths,
a training option, the controller), compared suite by suite on the episodes both ran.

    LBW_RUNS_DIR=<runs> python benchmarks/compare_specs.py A.json B.json [--json]

Both specs must have run in that runs folder (``lbw ablate --spec``); nothing is run here. Per
suite: each spec's success rate (mean over its training seeds, with the bootstrap 95 % CI over
episodes and seeds, as the tables do), A - B paired by episode (``lbw.stats.paired_difference``),
and each spec's models' validation L1 (the held-out Town01 collection). A step that is not stored
is an error naming it.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path
from typing import Any

from lbw.ablation import AblationSpec
from lbw.pipeline import StepKind, expand, stored_results
from lbw.stats import Outcomes, cell_summary, paired_difference
from lbw.tables import episode_outcomes


def _outcomes(spec: AblationSpec) -> tuple[dict[str, Outcomes], list[float]]:
    steps = expand(spec)
    try:
        results = stored_results(steps)
    except ValueError as exc:
        sys.exit(f"{exc}: run the spec in this runs folder first (lbw ablate --spec)")
    per_suite: dict[str, list[dict[str, bool]]] = {}
    for s in steps:
        if s.kind == StepKind.BENCH:
            per_suite.setdefault(s.tags["suite"], []).append(dict(episode_outcomes(results[s.key]) or []))
    val = [v for s in steps if s.kind == StepKind.TRAIN and (v := results[s.key].get("val_l1")) is not None]
    return {suite: Outcomes.from_seeds(seeds) for suite, seeds in per_suite.items()}, val


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a", type=Path, help="spec A (JSON)")
    ap.add_argument("b", type=Path, help="spec B (JSON)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    specs = []
    for path in (args.a, args.b):
        try:
            specs.append(AblationSpec.model_validate_json(path.read_text()))
        except (OSError, ValueError) as exc:  # pydantic's ValidationError is a ValueError
            sys.exit(f"error: {path}: {exc}")
    (a, val_a), (b, val_b) = (_outcomes(s) for s in specs)
    rows: dict[str, Any] = {}
    for suite in a:
        if suite not in b:
            continue
        rows[suite] = {
            "a": cell_summary(a[suite]),
            "b": cell_summary(b[suite]),
            "a_minus_b": paired_difference(a[suite], b[suite]),
        }
    out = {
        "a": str(args.a),
        "b": str(args.b),
        "val_l1": {"a": val_a, "b": val_b},
        "suites": rows,
    }
    if args.json:
        print(json.dumps(out, indent=1))
        return
    print(f"A = {args.a}, B = {args.b}")
    for name, v in (("A", val_a), ("B", val_b)):
        print(f"val L1 {name}: {' / '.join(f'{x:.3f}' for x in v)} (mean {statistics.mean(v):.3f})")
    for suite, r in rows.items():
        d = r["a_minus_b"]
        print(
            f"{suite}: A {r['a']['mean']} {r['a']['ci95']}, B {r['b']['mean']} {r['b']['ci95']}, "
            f"A - B {d['diff']:+} {d['ci95']} over {d['episodes']} episodes"
        )


if __name__ == "__main__":
    main()
