"""Run one closed-loop episode of a suite and score it by the suite's rules."""

from __future__ import annotations

import enum
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lbw.bench.suites import EpisodeSpec, get_suite, load_routes, route_for
from lbw.control.policy import ExpertPolicy, Policy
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
    recording: str | None = None  # the episode's .rrd when recorded

    def to_json(self) -> dict:
        d = asdict(self)
        d["outcome"] = str(self.outcome)
        return d


class EpisodeRun:
    """One episode in progress: its world, the suite's rules and the running tallies."""

    def __init__(self, spec: EpisodeSpec, *, max_seconds: float | None = None):
        self.spec = spec
        self.suite = suite = get_suite(spec.suite)
        town = load_town(spec.town)
        route_spec = load_routes(spec.town, suite.route_set)[spec.route]
        self.route = route_for(town, route_spec)
        self.seed = 1000 * spec.traffic_seed + spec.route
        self.world = World(
            WorldConfig(town=spec.town, traffic=suite.traffic, seed=self.seed),
            ego_route=self.route,
            town=town,
        )
        self.timeout = suite.timeout(self.route.length) if max_seconds is None else max_seconds
        self.collisions: Counter[str] = Counter()
        self.red = self.off_road = self.opposite = self.steps = 0
        self.km = 0.0
        self.outcome, self.reason = Outcome.TIMEOUT, f"time-out after {self.timeout:.0f} s"
        self.done = self.world.t >= self.timeout - 1e-9

    def step(self, control: np.ndarray | None) -> bool:
        """Advance one step with the ego's ``control`` (``None``: the expert drives); returns
        whether the episode is over."""
        world = self.world
        prev_xy = world.pose[0, :2].copy()
        events = world.step(control)
        self.steps += 1
        self.km += float(np.linalg.norm(world.pose[0, :2] - prev_xy)) / 1000.0
        ego_events = [e for e in events if e.agent == 0]
        hit = [e for e in ego_events if e.type in COLLISIONS]
        for e in hit:
            self.collisions[str(e.type)] += 1
        self.red += sum(e.type == EventType.RED_LIGHT for e in ego_events)
        self.off_road += any(e.type == EventType.OFF_ROAD for e in ego_events)
        self.opposite += any(e.type == EventType.OPPOSITE_LANE for e in ego_events)
        if hit and self.suite.end_on_collision:
            e = hit[0]
            self.outcome, self.reason = (
                Outcome.COLLISION,
                f"{e.type} with #{e.counterpart} at t={world.t:.1f} s",
            )
            self.done = True
        elif any(e.type == EventType.GOAL_REACHED for e in ego_events):
            self.outcome, self.reason = Outcome.SUCCESS, f"goal reached at t={world.t:.1f} s"
            self.done = True
        elif world.t >= self.timeout - 1e-9:
            self.done = True
        return self.done

    def result(self) -> EpisodeResult:
        spec, world = self.spec, self.world
        completion = float(np.clip(world.routes.progress[0] / max(len(self.route) - 1, 1), 0.0, 1.0))
        return EpisodeResult(
            episode=spec.id,
            suite=spec.suite,
            town=spec.town,
            route=spec.route,
            traffic_seed=spec.traffic_seed,
            outcome=self.outcome,
            reason=self.reason,
            steps=self.steps,
            sim_seconds=self.steps * DT,
            route_length=self.route.length,
            route_completion=completion,
            km_driven=self.km,
            collisions=dict(self.collisions),
            red_lights=self.red,
            off_road_steps=self.off_road,
            opposite_lane_steps=self.opposite,
        )


def run_episodes(
    specs: Sequence[EpisodeSpec],
    policy: Policy | None = None,
    *,
    batch: int = 8,
    seed: int = 0,
    max_seconds: float | None = None,
    on_result: Callable[[EpisodeResult], None] | None = None,
    record_dir: Path | None = None,
) -> list[EpisodeResult]:
    """Run ``specs`` with ``policy`` driving the ego (default: the expert), ``batch`` episodes
    stepping together so the policy acts on all of them at once. ``seed`` varies the policy's
    own randomness (its perception noise); the traffic is fixed by each episode. Results come
    back in ``specs`` order; ``on_result`` sees each as it finishes. With ``record_dir`` each
    episode is recorded to ``<record_dir>/<episode id>.rrd`` (:mod:`lbw.record`); without it
    nothing of the recorder is imported or run."""
    policy = policy or ExpertPolicy()
    pending = list(enumerate(specs))[::-1]
    active: list[tuple[int, EpisodeRun, Any]] = []
    results: dict[int, EpisodeResult] = {}
    recorders: dict[int, Any] = {}
    while pending or active:
        while pending and len(active) < batch:
            i, spec = pending.pop()
            run = EpisodeRun(spec, max_seconds=max_seconds)
            active.append((i, run, policy.start(run.world, run.seed + 1_000_000 * seed)))
            if record_dir is not None:
                recorders[i] = _recorder(Path(record_dir), run, policy)
        controls = policy.act([r.world for _, r, _ in active], [s for _, _, s in active])
        still = []
        for (i, run, state), control in zip(active, controls, strict=True):
            if recorders and not run.done:
                recorders[i].log_step(run.world, state, control)
            if run.done or run.step(control):
                results[i] = run.result()
                if recorders:
                    recorder = recorders.pop(i)
                    path = recorder.close(run.world, f"{run.outcome}: {run.reason}")
                    results[i].recording = str(path)
                if on_result is not None:
                    on_result(results[i])
            else:
                still.append((i, run, state))
        active = still
    return [results[i] for i in range(len(specs))]


def _recorder(record_dir: Path, run: EpisodeRun, policy: Policy) -> Any:
    from lbw.record.episode import EpisodeRecorder

    path = record_dir / f"{run.spec.id}.rrd"
    return EpisodeRecorder(path, run.spec.id, run.world, run.route.xy, getattr(policy, "bev", None))


def run_episode(
    spec: EpisodeSpec, policy: Policy | None = None, *, max_seconds: float | None = None
) -> EpisodeResult:
    """Drive one suite episode with ``policy`` as the ego (default: the expert)."""
    return run_episodes([spec], policy, batch=1, max_seconds=max_seconds)[0]
