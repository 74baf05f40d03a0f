"""The smallest ablation that runs every kind of step (one collection of 6 simulated seconds, one
64-sample training, expert, oracle and model benches of one NC-Empty episode): the one copy the
tests share. Import it as ``from tiny_spec import TINY`` (pytest puts tests/ on the path) and
derive variants with ``{**TINY, ...}``."""

from __future__ import annotations

from typing import Any

TINY: dict[str, Any] = {
    "variants": ["ego"],
    "budgets": [0.1],
    "seeds": [0],
    "suites": ["nc-empty"],
    "episodes": 1,
    "sample_budget": 64,
    "validate_models": False,
}
