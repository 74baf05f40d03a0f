"""Confidence intervals for success rates (docs/protocol.md, "Statistics").

A results cell is a success matrix, training seeds x episodes: entry ``[s, e]`` is 1 when seed
``s``'s model succeeded on episode ``e`` (one route under one traffic seed), 0 when it failed. Its
rate is the mean over seeds of each seed's success rate; for a full matrix (every seed ran every
episode, the usual case) that is the mean over all entries. A validity mask marks the entries
that exist when seeds ran different episode sets.

- :func:`cell_summary`: mean, population std over seeds' rates, n (seeds) and a 95 % percentile
  bootstrap CI. One bootstrap draw resamples the seeds with replacement and the episodes with
  replacement, the same episode indices for every seed of the cell.
- :func:`paired_difference`: A - B over the episodes both cells have. One draw resamples the
  episode indices once for both arms (paired: the same routes and traffic seeds) and each arm's
  seeds independently (seed 0 of A and seed 0 of B are unrelated training runs).

Percent, rounded to 0.1. Draws come from fixed RNG streams (:data:`RNG_SEED`), so the same data
always gives the same CI; the resample counts depend only on the matrix shape and are cached, so
all draws of a cell are one product of count matrices (no Python loop per resample), and the
answers are memoised on the data.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

RESAMPLES = 4000
"""Bootstrap draws per interval."""
RNG_SEED = 0
LEVEL = 95.0
"""[%] coverage of the intervals."""
_MEMO = 2048
"""Intervals kept per function (a results table of 1,000 runs has a few hundred cells)."""
# independent RNG streams: the episodes of a draw, the seeds of a cell (or of arm A), arm B's seeds
_EPISODES, _SEEDS, _SEEDS_B = 0, 1, 2


@dataclass(frozen=True)
class Outcomes:
    """Per-episode success of one results cell.

    ``episodes``: (E,) episode ids, the columns, sorted. ``success``: (S, E) float 0/1, one row per
    training seed. ``valid``: (S, E) bool, whether seed ``s`` ran episode ``e`` (all True for a full
    matrix); ``success`` is 0 where ``valid`` is False."""

    episodes: tuple[str, ...]
    success: np.ndarray
    valid: np.ndarray

    @classmethod
    def from_seeds(cls, seeds: Iterable[Mapping[str, bool]]) -> Outcomes:
        """One mapping episode id -> success per training seed; seeds without episodes are left
        out."""
        rows = [dict(s) for s in seeds if s]
        episodes = tuple(sorted({e for row in rows for e in row}))
        column = {e: j for j, e in enumerate(episodes)}
        success = np.zeros((len(rows), len(episodes)))
        valid = np.zeros((len(rows), len(episodes)), dtype=bool)
        for i, row in enumerate(rows):
            for episode, ok in row.items():
                valid[i, column[episode]] = True
                success[i, column[episode]] = float(bool(ok))
        return cls(episodes, success, valid)

    @property
    def n_seeds(self) -> int:
        return int(self.success.shape[0])

    def restrict(self, episodes: Sequence[str]) -> Outcomes:
        """The columns ``episodes`` (each one of ours), in that order; seeds left with none are
        dropped."""
        column = {e: j for j, e in enumerate(self.episodes)}
        idx = np.array([column[e] for e in episodes], dtype=int)
        success, valid = self.success[:, idx], self.valid[:, idx]
        keep = valid.any(axis=1)
        return Outcomes(tuple(episodes), success[keep], valid[keep])

    def key(self) -> tuple[Any, ...]:
        """A hashable identity of the data (what the intervals are memoised on)."""
        success = np.ascontiguousarray(self.success, dtype=np.float64)
        valid = np.ascontiguousarray(self.valid, dtype=bool)
        return self.episodes, success.shape, success.tobytes(), valid.tobytes()

    @classmethod
    def from_key(cls, key: tuple[Any, ...]) -> Outcomes:
        episodes, shape, success, valid = key
        return cls(
            episodes,
            np.frombuffer(success, dtype=np.float64).reshape(shape),
            np.frombuffer(valid, dtype=bool).reshape(shape),
        )


def merge_runs(runs: Iterable[Iterable[tuple[str, bool]]]) -> dict[str, bool]:
    """The episodes of one sample set (one config's runs): the union by episode id, a later run's
    outcome replacing an earlier one's, so a re-run episode counts once."""
    merged: dict[str, bool] = {}
    for run in runs:
        merged.update((str(e), bool(ok)) for e, ok in run)
    return merged


def seed_rates(success: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(S,) each seed's success rate over its valid episodes (0..1; NaN for a seed with none)."""
    ran = valid.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(ran > 0, (success * valid).sum(axis=1) / np.maximum(ran, 1), np.nan)


@lru_cache(maxsize=32)
def resample_counts(
    n: int, resamples: int = RESAMPLES, stream: int = _EPISODES, seed: int = RNG_SEED
) -> np.ndarray:
    """(resamples, n) float32: how often each of ``n`` indices is drawn in each bootstrap sample
    of size ``n`` drawn with replacement. Fixed by (n, resamples, stream, seed); read-only."""
    rng = np.random.default_rng([seed, stream, n])
    idx = rng.integers(0, n, size=(resamples, n))  # (B, n)
    flat = idx + n * np.arange(resamples)[:, None]
    counts = np.bincount(flat.ravel(), minlength=resamples * n).reshape(resamples, n).astype(np.float32)
    counts.setflags(write=False)
    return counts


def bootstrap_rates(
    success: np.ndarray, valid: np.ndarray, episode_counts: np.ndarray, seed_counts: np.ndarray
) -> np.ndarray:
    """(B,) the cell's rate (0..1) in each bootstrap draw.

    ``success``, ``valid``: (S, E); ``episode_counts``: (B, E) how often each episode is drawn
    (the same for every seed); ``seed_counts``: (B, S) how often each seed is drawn. A seed's rate
    in a draw is over its valid drawn episodes; the cell's is the mean over the drawn seeds that
    have any (NaN when none has)."""
    x = (success * valid).astype(np.float32)
    # einsum, not @: BLAS threads on these small products stall for milliseconds on a busy machine
    ran = np.einsum("be,se->bs", episode_counts, valid.astype(np.float32))  # (B, S) episodes it ran
    hits = np.einsum("be,se->bs", episode_counts, x)  # (B, S) successes among them
    has = ran > 0
    rates = np.where(has, hits / np.where(has, ran, 1.0), 0.0)  # (B, S)
    weight = seed_counts * has  # (B, S)
    total = weight.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 0, (weight * rates).sum(axis=1) / np.where(total > 0, total, 1.0), np.nan)


def percent(x: float) -> float:
    """0..1 -> percent rounded to 0.1 (never -0.0)."""
    return round(100.0 * float(x), 1) + 0.0


def percentile_ci(draws: np.ndarray, level: float = LEVEL) -> list[float] | None:
    """``[lo, hi]`` in percent: the percentile interval of the finite draws (0..1 or differences)."""
    finite = draws[np.isfinite(draws)]
    if finite.size == 0:
        return None
    tail = (100.0 - level) / 2
    lo, hi = np.percentile(finite.astype(np.float64), [tail, 100.0 - tail])
    return [percent(lo), percent(hi)]


def cell_summary(o: Outcomes, *, resamples: int = RESAMPLES, seed: int = RNG_SEED) -> dict[str, Any]:
    """``{"mean", "std", "n", "ci95": [lo, hi]}`` in percent: the mean over seeds of their rates,
    the population std of the seeds' rates (0 for one seed), n = seeds; ``ci95`` None and the
    rest None / 0 for a cell without episodes. Memoised on the data (the results table of a
    polled service recomputes only the cells that changed)."""
    return _fresh(_cell_summary(o.key(), resamples, seed))


@lru_cache(maxsize=_MEMO)
def _cell_summary(key: tuple[Any, ...], resamples: int, seed: int) -> dict[str, Any]:
    o = Outcomes.from_key(key)
    rates = seed_rates(o.success, o.valid)
    rates = rates[np.isfinite(rates)]
    if rates.size == 0:
        return {"mean": None, "std": None, "n": 0, "ci95": None}
    draws = bootstrap_rates(
        o.success,
        o.valid,
        resample_counts(len(o.episodes), resamples, _EPISODES, seed),
        resample_counts(o.n_seeds, resamples, _SEEDS, seed),
    )
    return {
        "mean": percent(rates.mean()),
        "std": percent(rates.std()),
        "n": int(rates.size),
        "ci95": percentile_ci(draws),
    }


def _fresh(d: dict[str, Any] | None) -> Any:
    """A copy of a memoised answer that the caller may change."""
    if d is None:
        return None
    return {**d, "ci95": None if d["ci95"] is None else list(d["ci95"])}


def shared_episodes(a: Outcomes, b: Outcomes) -> tuple[str, ...]:
    """The episode ids both cells ran (some seed of each), sorted."""
    ran_a = {a.episodes[j] for j in np.flatnonzero(a.valid.any(axis=0))}
    ran_b = {b.episodes[j] for j in np.flatnonzero(b.valid.any(axis=0))}
    return tuple(sorted(ran_a & ran_b))


def paired_difference(
    a: Outcomes, b: Outcomes, *, resamples: int = RESAMPLES, seed: int = RNG_SEED
) -> dict[str, Any] | None:
    """``{"diff", "ci95": [lo, hi], "episodes"}``: A's rate minus B's in percentage points over
    the ``episodes`` both ran, with its paired bootstrap CI; None when they share no episode.
    Memoised on the data, as :func:`cell_summary`."""
    return _fresh(_paired_difference(a.key(), b.key(), resamples, seed))


@lru_cache(maxsize=_MEMO)
def _paired_difference(
    key_a: tuple[Any, ...], key_b: tuple[Any, ...], resamples: int, seed: int
) -> dict[str, Any] | None:
    a, b = Outcomes.from_key(key_a), Outcomes.from_key(key_b)
    shared = shared_episodes(a, b)
    if not shared:
        return None
    a, b = a.restrict(shared), b.restrict(shared)
    episodes = resample_counts(len(shared), resamples, _EPISODES, seed)  # one draw, both arms
    seeds_a = resample_counts(a.n_seeds, resamples, _SEEDS, seed)
    seeds_b = resample_counts(b.n_seeds, resamples, _SEEDS_B, seed)  # unrelated training runs
    draws_a = bootstrap_rates(a.success, a.valid, episodes, seeds_a)
    draws_b = bootstrap_rates(b.success, b.valid, episodes, seeds_b)
    rate_a, rate_b = seed_rates(a.success, a.valid), seed_rates(b.success, b.valid)
    return {
        "diff": percent(np.nanmean(rate_a) - np.nanmean(rate_b)),
        "ci95": percentile_ci(draws_a - draws_b),
        "episodes": len(shared),
    }


def excludes_zero(ci95: Sequence[float] | None) -> bool:
    """Whether a difference's CI lies wholly above or below 0."""
    return ci95 is not None and (ci95[0] > 0 or ci95[1] < 0)
