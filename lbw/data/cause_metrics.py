"""Figures over a labelled dataset (:mod:`lbw.data.hidden`): row masks of the samples whose label
brakes, for a cause the ego did or did not perceive (:func:`hidden_cause_rows`), and the
collection's shares (:func:`cause_metrics`, ``meta.json`` ``causes``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from lbw.data.causes import Cause, CauseConfig
from lbw.data.sample_arrays import EGO, LBW, Samples


@dataclass(frozen=True)
class CauseRows:
    """Boolean masks over a dataset's sample rows ``(S,)``, restricted to one source."""

    rows: np.ndarray  # the samples of the source
    braking: np.ndarray  # ... whose label brakes
    hidden_cause: np.ndarray  # ... whose label brakes with no perceived cause
    perceived_cause: np.ndarray  # ... whose label brakes for a perceived cause
    true_cause_hidden: np.ndarray  # hidden cause, and the truth has a cause in the corridor
    no_true_cause: np.ndarray  # hidden cause, and the truth has none either


class HasSamples(Protocol):
    """A stored dataset (:class:`lbw.data.store.StoredDataset`), as far as the metrics need it."""

    @property
    def samples(self) -> Samples: ...


def hidden_cause_rows(dataset: HasSamples | Samples, source: int | None = 1) -> CauseRows:
    """Row masks of a stored dataset (or its ``Samples``) for metrics on subsets, e.g. a
    trainer's loss on the LbW samples whose label brakes for a cause the ego did not see:
    ``m = hidden_cause_rows(data); loss[m.hidden_cause[rows]]``. ``source``: ``LBW`` (1, the
    default), ``EGO`` (0) or ``None`` for every sample."""
    s = dataset if isinstance(dataset, Samples) else dataset.samples
    rows = np.ones(len(s), np.bool_) if source is None else s.source == source
    hidden = rows & s.hidden_cause
    return CauseRows(
        rows,
        rows & s.brakes,
        hidden,
        rows & s.brakes & ~s.hidden_cause,
        hidden & (s.true_cause != Cause.NONE),
        hidden & (s.true_cause == Cause.NONE),
    )


def cause_metrics(samples: Samples, cfg: CauseConfig) -> dict[str, object]:
    """The collection's figures (``meta.json`` ``causes``): shares of LbW samples whose label
    brakes (and of those, stands: at rest and staying so) and whose cause is hidden, the mean
    perceived fraction of the region ahead, the truth's split of the hidden ones (over samples
    whose true vehicle was not respawned within the horizon), and the ego's own samples'
    figures as a reference."""

    def share(mask: np.ndarray, of: np.ndarray) -> float | None:
        return round(float(mask[of].mean()), 4) if of.any() else None

    def mean(values: np.ndarray, of: np.ndarray) -> float | None:
        return round(float(values[of].mean()), 4) if of.any() else None

    lbw, ego = samples.source == LBW, samples.source == EGO
    m, e = hidden_cause_rows(samples, LBW), hidden_cause_rows(samples, EGO)
    ahead = samples.ahead_perceived.astype(np.float64)
    standing = samples.brakes & (samples.speed < cfg.standing)  # stands and stays standing
    known = lbw & samples.truth_valid & m.hidden_cause
    kinds = {k.name.lower(): share(samples.true_cause == k, known) for k in Cause if k != Cause.NONE}
    return {
        "lbw_brakes": share(m.braking, lbw),
        "lbw_standing": share(standing, lbw),
        "lbw_hidden_cause": share(m.hidden_cause, lbw),
        "lbw_hidden_of_braking": share(m.hidden_cause, m.braking),
        "lbw_hidden_standing": share(standing, m.hidden_cause),
        "lbw_ahead_perceived": mean(ahead, lbw),
        "lbw_ahead_perceived_braking": mean(ahead, m.braking),
        "lbw_hidden_mostly_unperceived": share(ahead < cfg.mostly_hidden, m.hidden_cause),
        "lbw_hidden_true_cause": share(samples.true_cause != Cause.NONE, known),
        "lbw_hidden_true_cause_kind": kinds,
        "lbw_braking_no_true_cause": share(samples.true_cause == Cause.NONE, m.braking & samples.truth_valid),
        "ego_brakes": share(e.braking, ego),
        "ego_hidden_of_braking": share(e.hidden_cause, e.braking),
        "ego_ahead_perceived": mean(ahead, ego),
    }
