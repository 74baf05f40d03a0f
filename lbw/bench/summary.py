"""Suite-level aggregates of episode results (docs/protocol.md: success %, collisions by type,
time-outs, red lights, km driven, infractions per km)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

from lbw.bench.episode import EpisodeResult, Outcome


def summarize(results: Sequence[EpisodeResult]) -> dict[str, Any]:
    n = len(results)
    outcomes = Counter(str(r.outcome) for r in results)
    collisions: Counter[str] = Counter()
    for r in results:
        collisions.update(r.collisions)
    km = sum(r.km_driven for r in results)

    def rate(outcome: Outcome) -> float:
        return round(outcomes[str(outcome)] / n, 4) if n else 0.0

    return {
        "episodes": n,
        "success_rate": rate(Outcome.SUCCESS),
        "collision_rate": rate(Outcome.COLLISION),
        "timeout_rate": rate(Outcome.TIMEOUT),
        "collisions": dict(sorted(collisions.items())),
        "red_lights": sum(r.red_lights for r in results),
        "km_driven": round(km, 3),
        "collisions_per_km": round(sum(collisions.values()) / km, 3) if km > 0 else None,
        "route_completion": round(sum(r.route_completion for r in results) / n, 4) if n else 0.0,
    }
