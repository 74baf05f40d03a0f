"""Run one closed-loop episode of a suite and score it by the suite's rules."""

from __future__ import annotations

import enum
from collections import Counter
from dataclasses import asdict, dataclass, field

import numpy as np

from lbw.bench.suites import EpisodeSpec, get_suite, load_routes, route_for
from lbw.sim.town import load_town
from lbw.sim.world import COLLISIONS, DT, EventType, World, WorldConfig


class Outcome(enum.StrEnum):
    SUCCESS = "success"
    COLLISION = "collision"
    TIMEOUT = "timeout"


@dataclass
class EpisodeResult:
    episode: str
    suite: str
    town: str
    route: int
    traffic_seed: int
    outcome: Outcome
    reason: str
    steps: int
    sim_seconds: float
    route_length: float  # [m]
    route_completion: float  # 0..1
    km_driven: float
    collisions: dict[str, int] = field(default_factory=dict)
    red_lights: int = 0
    off_road_steps: int = 0
    opposite_lane_steps: int = 0

    def to_json(self) -> dict:
        d = asdict(self)
        d["outcome"] = str(self.outcome)
        return d


def run_episode(spec: EpisodeSpec, *, max_seconds: float | None = None) -> EpisodeResult:
    """Drive the suite episode with the expert as the ego (the learned agent arrives with the
    policy issue through the same loop)."""
    suite = get_suite(spec.suite)
    town = load_town(spec.town)
    route_spec = load_routes(spec.town, suite.route_set)[spec.route]
    route = route_for(town, route_spec)
    world = World(
        WorldConfig(town=spec.town, traffic=suite.traffic, seed=1000 * spec.traffic_seed + spec.route),
        ego_route=route,
        town=town,
    )
    timeout = suite.timeout(route.length) if max_seconds is None else max_seconds
    collisions: Counter[str] = Counter()
    red, off_road, opposite = 0, 0, 0
    km = 0.0
    prev_xy = world.pose[0, :2].copy()
    outcome, reason = Outcome.TIMEOUT, f"time-out after {timeout:.0f} s"
    steps = 0
    while world.t < timeout - 1e-9:
        events = world.step()
        steps += 1
        km += float(np.linalg.norm(world.pose[0, :2] - prev_xy)) / 1000.0
        prev_xy = world.pose[0, :2].copy()
        ego_events = [e for e in events if e.agent == 0]
        hit = [e for e in ego_events if e.type in COLLISIONS]
        for e in hit:
            collisions[str(e.type)] += 1
        red += sum(e.type == EventType.RED_LIGHT for e in ego_events)
        off_road += any(e.type == EventType.OFF_ROAD for e in ego_events)
        opposite += any(e.type == EventType.OPPOSITE_LANE for e in ego_events)
        if hit and suite.end_on_collision:
            e = hit[0]
            outcome, reason = Outcome.COLLISION, f"{e.type} with #{e.counterpart} at t={world.t:.1f} s"
            break
        if any(e.type == EventType.GOAL_REACHED for e in ego_events):
            outcome, reason = Outcome.SUCCESS, f"goal reached at t={world.t:.1f} s"
            break
    completion = float(np.clip(world.routes.progress[0] / max(len(route) - 1, 1), 0.0, 1.0))
    return EpisodeResult(
        episode=spec.id,
        suite=spec.suite,
        town=spec.town,
        route=spec.route,
        traffic_seed=spec.traffic_seed,
        outcome=outcome,
        reason=reason,
        steps=steps,
        sim_seconds=steps * DT,
        route_length=route.length,
        route_completion=completion,
        km_driven=km,
        collisions=dict(collisions),
        red_lights=red,
        off_road_steps=off_road,
        opposite_lane_steps=opposite,
    )
