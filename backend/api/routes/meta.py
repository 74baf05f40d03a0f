"""``/api/meta``: what the dashboard builds its forms and tables from: the variants, suites and
presets of ablation specs, the paper's published numbers, display names."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from lbw.ablation import NoiseStudy
from lbw.bench.suites import SUITES
from lbw.pipeline import PRESETS, TOWN02_SUITES, TOWN03_SUITES, AblationSpec
from lbw.sim.world_types import Traffic
from lbw.tables import PAPER_TABLE1, PAPER_TABLE2, PAPER_TABLE3, SUITE_NAMES, SUITE_ORDER, VARIANT_NAMES
from lbw.train.bc import Variant

router = APIRouter(prefix="/meta", tags=["meta"])

T3_NAMES = {"t3-nc-regular": "NC-R", "t3-nc-dense": "NC-D", "t3-ob": "OB"}


def _cells(cells: dict[str, tuple[int, int]]) -> dict[str, dict[str, int]]:
    return {suite: {"mean": mean, "std": std} for suite, (mean, std) in cells.items()}


@router.get("")
def meta() -> dict[str, Any]:
    """Choices of an ablation spec (with its JSON schema), the presets, and the paper's Table 1
    (success % mean and std per variant, budget, suite) and Table 2 (success %)."""
    return {
        "variants": [v.value for v in Variant],
        "suites": list(SUITES),
        "table1_suites": list(TOWN02_SUITES),
        "table2_suites": list(TOWN03_SUITES),
        "traffic": [t.value for t in Traffic],
        "suite_names": {**SUITE_NAMES, **T3_NAMES},
        "suite_order": list(SUITE_ORDER),  # the dashboard orders columns by it (lbw.tables)
        "variant_names": VARIANT_NAMES,
        "presets": {name: spec.model_dump(mode="json") for name, spec in PRESETS.items()},
        "spec_defaults": AblationSpec(variants=[Variant.EGO], budgets=[10]).model_dump(mode="json"),
        "spec_schema": AblationSpec.model_json_schema(),
        "paper": {
            "table1": {
                v: {b: _cells(cells) for b, cells in by_budget.items()}
                for v, by_budget in PAPER_TABLE1.items()
            },
            "table2": {v: {s: {"mean": m} for s, m in cells.items()} for v, cells in PAPER_TABLE2.items()},
            # the paper's noise study: one variant and budget, its rows with and without refurbishment
            "table3": {
                "variant": NoiseStudy().variant.value,
                "budget": NoiseStudy().budget,
                "rows": {row: _cells(cells) for row, cells in PAPER_TABLE3.items()},
            },
        },
    }
