"""lbw.stats against hand-computed cases: exact bootstrap distributions of tiny cells, enumerated."""

from __future__ import annotations

import itertools
from collections import Counter

import numpy as np
import pytest

from lbw.stats import (
    RESAMPLES,
    Outcomes,
    bootstrap_rates,
    cell_summary,
    excludes_zero,
    merge_runs,
    paired_difference,
    resample_counts,
)


def cell(*rows: list[int]) -> Outcomes:
    """Seeds x episodes, every seed on the same episodes e0, e1, ..."""
    return Outcomes.from_seeds({f"e{j}": bool(v) for j, v in enumerate(row)} for row in rows)


def exact_cell(rows: list[list[int]]) -> Counter[float]:
    """The bootstrap distribution of a full cell, by enumerating every equally likely draw: a seed
    index tuple and an episode index tuple (the same episodes for every seed)."""
    x = np.array(rows, dtype=float)
    s, e = x.shape
    dist: Counter[float] = Counter()
    for seeds in itertools.product(range(s), repeat=s):
        for eps in itertools.product(range(e), repeat=e):
            dist[round(float(x[np.ix_(seeds, eps)].mean()), 9)] += 1
    return dist


def exact_paired(a: list[list[int]], b: list[list[int]]) -> Counter[float]:
    """A - B over one shared episode tuple, each arm's seeds drawn on their own."""
    xa, xb = np.array(a, dtype=float), np.array(b, dtype=float)
    e = xa.shape[1]
    dist: Counter[float] = Counter()
    for eps in itertools.product(range(e), repeat=e):
        for sa in itertools.product(range(len(xa)), repeat=len(xa)):
            for sb in itertools.product(range(len(xb)), repeat=len(xb)):
                diff = xa[np.ix_(sa, eps)].mean() - xb[np.ix_(sb, eps)].mean()
                dist[round(float(diff), 9)] += 1
    return dist


def quantile(dist: Counter[float], q: float) -> float:
    """The smallest value whose cumulative probability reaches ``q``."""
    total, acc = sum(dist.values()), 0
    for value in sorted(dist):
        acc += dist[value]
        if acc / total >= q:
            return value
    return max(dist)


def assert_matches(draws: np.ndarray, dist: Counter[float], tol: float = 0.03) -> None:
    """The draws' distribution is the enumerated one: the same support, each probability within
    ``tol`` (about 4 standard errors at 4,000 draws)."""
    total = sum(dist.values())
    seen = Counter(round(float(d), 6) for d in draws)
    support = {round(v, 6) for v in dist}
    assert set(seen) <= support, set(seen) - support
    for value, count in dist.items():
        assert abs(seen[round(value, 6)] / len(draws) - count / total) < tol, value


def draws_of(o: Outcomes) -> np.ndarray:
    return bootstrap_rates(
        o.success,
        o.valid,
        resample_counts(len(o.episodes), RESAMPLES, 0),
        resample_counts(o.n_seeds, RESAMPLES, 1),
    )


def test_all_equal_outcomes_give_a_zero_width_interval_at_the_mean() -> None:
    full = {"mean": 100.0, "std": 0.0, "n": 2, "ci95": [100.0, 100.0]}
    assert cell_summary(cell([1, 1, 1, 1], [1, 1, 1, 1])) == full
    assert cell_summary(cell([0, 0, 0])) == {"mean": 0.0, "std": 0.0, "n": 1, "ci95": [0.0, 0.0]}


def test_one_seed_three_episodes_matches_the_enumerated_bootstrap() -> None:
    """[1, 1, 0]: the mean of 3 draws of p = 2/3 is 0, 1/3, 2/3, 1 with probabilities 1, 6, 12,
    8 in 27, so the 2.5 % point is 0 (P = 0.037) and the 97.5 % point is 1 (P(<1) = 0.70)."""
    o = cell([1, 1, 0])
    dist = exact_cell([[1, 1, 0]])
    assert dict(dist) == {0.0: 1, round(1 / 3, 9): 6, round(2 / 3, 9): 12, 1.0: 8}
    assert_matches(draws_of(o), dist)
    assert cell_summary(o) == {"mean": 66.7, "std": 0.0, "n": 1, "ci95": [0.0, 100.0]}


def test_seeds_and_episodes_are_resampled_as_enumerated() -> None:
    """Two seeds x three episodes: 4 seed draws x 27 episode draws, the same episodes for both
    seeds. Drawing each seed's episodes on their own would give another distribution."""
    rows = [[1, 0, 1], [0, 0, 1]]
    o = cell(*rows)
    dist = exact_cell(rows)
    assert_matches(draws_of(o), dist)
    lo, hi = cell_summary(o)["ci95"]
    assert 100 * quantile(dist, 0.015) <= lo <= 100 * quantile(dist, 0.035) + 0.05
    assert 100 * quantile(dist, 0.965) - 0.05 <= hi <= 100 * quantile(dist, 0.985)
    assert cell_summary(o)["mean"] == 50.0 and cell_summary(o)["std"] == 16.7


def test_seed_resampling_spreads_the_interval() -> None:
    """Seeds [1] and [0]: one episode, so only the seeds vary: 0, 0.5, 1 with 1/4, 1/2, 1/4."""
    draws = draws_of(cell([1], [0]))
    assert_matches(draws, Counter({0.0: 1, 0.5: 2, 1.0: 1}))
    assert cell_summary(cell([1], [0]))["ci95"] == [0.0, 100.0]


def test_a_paired_difference_of_equal_cells_is_exactly_zero() -> None:
    """A == B episode by episode, outcomes varying over episodes: every paired draw is 0. An
    unpaired bootstrap (episodes drawn for each arm on its own) spreads about +-40 points here."""
    a = cell([1, 0, 1, 1, 0, 0, 1, 0, 1, 1])
    b = cell([1, 0, 1, 1, 0, 0, 1, 0, 1, 1])
    assert paired_difference(a, b) == {"diff": 0.0, "ci95": [0.0, 0.0], "episodes": 10}
    unpaired = draws_of(a) - bootstrap_rates(
        b.success, b.valid, resample_counts(10, RESAMPLES, 5), resample_counts(1, RESAMPLES, 2)
    )
    assert np.percentile(unpaired, 97.5) > 0.3


def test_paired_difference_matches_the_enumerated_bootstrap() -> None:
    """Two seeds per arm, three shared episodes: 27 episode draws x 4 x 4 independent seed draws."""
    a_rows, b_rows = [[1, 1, 0], [1, 0, 0]], [[0, 1, 0], [0, 0, 0]]
    a, b = cell(*a_rows), cell(*b_rows)
    dist = exact_paired(a_rows, b_rows)
    result = paired_difference(a, b)
    assert result is not None and result["diff"] == 33.3 and result["episodes"] == 3
    lo, hi = result["ci95"]
    assert 100 * quantile(dist, 0.015) - 0.05 <= lo <= 100 * quantile(dist, 0.035) + 0.05
    assert 100 * quantile(dist, 0.965) - 0.05 <= hi <= 100 * quantile(dist, 0.985) + 0.05


def test_each_arms_seeds_are_drawn_on_their_own() -> None:
    """Seeds [1, 1] and [0, 0] in both arms: drawing the same seed indices for A and B would make
    every difference 0; independent draws (unrelated training runs) spread it."""
    a = cell([1, 1], [0, 0])
    result = paired_difference(a, cell([1, 1], [0, 0]))
    assert result is not None and result["diff"] == 0.0
    assert result["ci95"][0] <= -50 and result["ci95"][1] >= 50


def test_a_difference_uses_only_the_shared_episodes() -> None:
    a = Outcomes.from_seeds([{"r0": True, "r1": True, "r2": False}])
    b = Outcomes.from_seeds([{"r1": False, "r2": False, "r3": True}])
    result = paired_difference(a, b)
    assert result is not None and result["episodes"] == 2 and result["diff"] == 50.0
    assert paired_difference(a, Outcomes.from_seeds([{"r9": True}])) is None


def test_the_same_data_gives_the_same_interval() -> None:
    rng = np.random.default_rng(7)
    rows = rng.integers(0, 2, size=(3, 50)).tolist()
    first, second = cell_summary(cell(*rows)), cell_summary(cell(*[list(r) for r in rows]))
    assert first == second and first["ci95"][0] < first["mean"] < first["ci95"][1]
    other = [[int(v) for v in r] for r in rng.integers(0, 2, size=(3, 50))]
    assert paired_difference(cell(*rows), cell(*other)) == paired_difference(cell(*rows), cell(*other))


def test_binomial_interval_is_about_the_normal_one() -> None:
    """One seed, 50 episodes at 50 %: the bootstrap CI is about +-1.96 sqrt(.25 / 50) = +-13.9."""
    lo, hi = cell_summary(cell([1, 0] * 25))["ci95"]
    assert lo == pytest.approx(36.1, abs=2.5) and hi == pytest.approx(63.9, abs=2.5)


def test_seeds_with_different_episodes_are_masked() -> None:
    o = Outcomes.from_seeds([{"a": True, "b": False}, {"a": True}, {}])
    assert o.n_seeds == 2 and o.valid.tolist() == [[True, True], [True, False]]
    assert cell_summary(o)["mean"] == 75.0  # (50 + 100) / 2: each seed weighs the same
    assert cell_summary(Outcomes.from_seeds([])) == {"mean": None, "std": None, "n": 0, "ci95": None}


def test_runs_of_one_config_count_each_episode_once() -> None:
    merged = merge_runs([[("r0", True), ("r1", False)], [("r1", True), ("r2", False)]])
    assert merged == {"r0": True, "r1": True, "r2": False}


def test_excludes_zero() -> None:
    assert excludes_zero([0.5, 3.0]) and excludes_zero([-4.0, -0.1])
    assert not excludes_zero([0.0, 3.0]) and not excludes_zero([-1.0, 1.0]) and not excludes_zero(None)
