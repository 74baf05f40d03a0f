"""A suite's aggregates from hand-built episode results: every rate and per-km figure exact."""

from __future__ import annotations

import pytest

from lbw.bench.episode import EpisodeResult, Outcome
from lbw.bench.summary import summarize


def _episode(i: int, outcome: Outcome, km: float, completion: float, **kw) -> EpisodeResult:
    return EpisodeResult(
        episode=f"nc-regular-Town02-r{i:02d}-s0",
        suite="nc-regular",
        town="Town02",
        route=i,
        traffic_seed=0,
        outcome=outcome,
        reason=str(outcome),
        steps=100,
        sim_seconds=10.0,
        route_length=1000.0 * km / max(completion, 1e-9),
        route_completion=completion,
        km_driven=km,
        **kw,
    )


EPISODES = [
    _episode(0, Outcome.SUCCESS, 0.5, 1.0),
    _episode(1, Outcome.SUCCESS, 0.5, 1.0, red_lights=1),
    _episode(2, Outcome.COLLISION, 0.2, 0.4, collisions={"collision_vehicle": 1}),
    _episode(3, Outcome.COLLISION, 0.3, 0.6, collisions={"collision_pedestrian": 1, "collision_static": 2}),
    _episode(4, Outcome.TIMEOUT, 0.1, 0.2, red_lights=2),
]


def test_summary_rates_counts_and_per_km_figures_are_exact() -> None:
    s = summarize(EPISODES)
    assert s["episodes"] == 5
    # 2 successes, 2 collisions, 1 time-out out of 5: each rate from its own outcome
    assert (s["success_rate"], s["collision_rate"], s["timeout_rate"]) == (0.4, 0.4, 0.2)
    assert s["collisions"] == {
        "collision_pedestrian": 1,
        "collision_static": 2,
        "collision_vehicle": 1,
    }
    assert s["red_lights"] == 3
    assert s["km_driven"] == pytest.approx(1.6)
    assert s["collisions_per_km"] == pytest.approx(4 / 1.6, abs=1e-3)  # 2.5
    assert s["route_completion"] == pytest.approx((1 + 1 + 0.4 + 0.6 + 0.2) / 5)


def test_rates_follow_their_outcome_when_the_mix_changes() -> None:
    only_timeouts = [_episode(i, Outcome.TIMEOUT, 0.1, 0.1) for i in range(3)]
    s = summarize(only_timeouts + [_episode(3, Outcome.COLLISION, 0.1, 0.1)])
    assert (s["success_rate"], s["collision_rate"], s["timeout_rate"]) == (0.0, 0.25, 0.75)
    assert s["collisions_per_km"] == 0.0  # a collision outcome with no recorded contact


def test_no_episodes_and_no_distance_give_no_per_km_figure() -> None:
    assert summarize([])["success_rate"] == 0.0
    assert summarize([_episode(0, Outcome.TIMEOUT, 0.0, 0.0)])["collisions_per_km"] is None


def test_figures_are_rounded_as_stored() -> None:
    """The summary is what bench meta files store: rates to 4 places, km and per-km to 3."""
    s = summarize(
        [
            _episode(0, Outcome.SUCCESS, 0.12345, 1.0),
            _episode(1, Outcome.TIMEOUT, 0.0, 0.123456),
            _episode(2, Outcome.COLLISION, 0.0, 0.5, collisions={"collision_static": 1}),
        ]
    )
    assert (s["success_rate"], s["timeout_rate"], s["collision_rate"]) == (0.3333, 0.3333, 0.3333)
    assert s["km_driven"] == 0.123 and s["collisions_per_km"] == 8.1  # 1 / 0.12345 = 8.1004
    assert s["route_completion"] == 0.5412  # (1 + 0.123456 + 0.5) / 3
    empty = summarize([])
    assert (empty["episodes"], empty["route_completion"], empty["km_driven"]) == (0, 0.0, 0.0)
