"""Run one closed-loop episode of a suite and score it by the suite's rules.

Besides the outcome an episode keeps what explains it:
- collisions are counted once per contact (the world reports a contact when the ego starts
  touching something it did not touch with any part the step before), and each contact's
  circumstances are kept (:class:`CollisionRecord`): what was hit, its speed and pose in
  the ego's frame, the ego's speed and its lateral deviation from the route;
- the largest lateral deviation from the route in every left and right turn it drove
  (``turn_deviation``), the measure the controller was chosen by (docs/policy.md).
"""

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
from lbw.geometry import world_to_local, wrap_angle
from lbw.sim.town import Movement, load_town
from lbw.sim.world import World
from lbw.sim.world_types import COLLISIONS, DT, Event, EventType, WorldConfig


class Outcome(enum.StrEnum):
    SUCCESS = "success"
    COLLISION = "collision"
    TIMEOUT = "timeout"


@dataclass(frozen=True)
class CollisionRecord:
    """One contact of the ego with something, at its first step."""

    t: float  # [s] episode time
    type: str  # EventType value
    counterpart: int  # vehicle / pedestrian / static index (buildings first, then light poles)
    other_kind: str  # "vehicle", "pedestrian" or "static"
    other_speed: float | None  # [m/s]; None for static objects
    other_pose: list[float] | None  # [x, y, yaw] [m, m, rad] in the ego frame; None for static
    ego_speed: float  # [m/s]
    ego_lateral_deviation: float  # [m] from the route's centre line, + = left of it

    def describe(self) -> str:
        what = self.other_kind if self.other_kind != "static" else "a static object"
        text = f"hit {what} #{self.counterpart} at {self.ego_speed:.1f} m/s"
        if self.other_pose is not None:
            x, y, _ = self.other_pose
            where = "ahead" if x > 0 else "behind"
            side = "left" if y > 0 else "right"
            text += f" ({abs(x):.1f} m {where}, {abs(y):.1f} m {side}, moving {self.other_speed:.1f} m/s)"
        return text + f", {self.ego_lateral_deviation:+.1f} m off the route"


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
    collision_events: list[dict[str, Any]] = field(default_factory=list)  # CollisionRecord fields
    # [m] largest |lateral deviation| from the route in each left / right turn driven through
    turn_deviation: dict[str, list[float]] = field(default_factory=dict)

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
            # the world decides when the goal is reached: by the suite's radius, the one rule
            WorldConfig(
                town=spec.town, traffic=suite.traffic, seed=self.seed, goal_radius=suite.success_radius
            ),
            ego_route=self.route,
            town=town,
        )
        self.timeout = suite.timeout(self.route.length) if max_seconds is None else max_seconds
        self.collisions: Counter[str] = Counter()
        self.contacts: list[CollisionRecord] = []
        self.turns: dict[str, list[float]] = {"left": [], "right": []}
        self._turn: tuple[str, int] | None = None  # (side, first route point) of the turn being driven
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
        hit = [e for e in ego_events if e.type in COLLISIONS]  # the world reports each contact once
        deviation = self.lateral_deviation()
        self._track_turns(deviation)
        for e in hit:
            self.collisions[str(e.type)] += 1
            self.contacts.append(self._contact(e, deviation))
        self.red += sum(e.type == EventType.RED_LIGHT for e in ego_events)
        self.off_road += any(e.type == EventType.OFF_ROAD for e in ego_events)
        self.opposite += any(e.type == EventType.OPPOSITE_LANE for e in ego_events)
        if hit and self.suite.end_on_collision:
            e = hit[0]
            self.outcome, self.reason = (
                Outcome.COLLISION,
                f"{e.type} with #{e.counterpart} at t={world.t:.1f} s: {self.contacts[-len(hit)].describe()}",
            )
            self.done = True
        elif any(e.type == EventType.GOAL_REACHED for e in ego_events):
            self.outcome, self.reason = Outcome.SUCCESS, f"goal reached at t={world.t:.1f} s"
            self.done = True
        elif world.t >= self.timeout - 1e-9:
            self.done = True
        return self.done

    def lateral_deviation(self) -> float:
        """[m] the ego's signed distance from its route's centre line (+ = left of it)."""
        routes, world = self.world.routes, self.world
        size = int(routes.size[0])
        k = min(int(routes.progress[0]), size - 2)
        frac = min(max(float(routes.progress[0]) - k, 0.0), 1.0)
        a, b = routes.xy[0, k], routes.xy[0, k + 1]
        point = a + frac * (b - a)
        yaw = float(routes.yaw[0, k])
        d = world.pose[0, :2] - point
        return float(-d[0] * np.sin(yaw) + d[1] * np.cos(yaw))

    def _track_turns(self, deviation: float) -> None:
        """Keep the largest |deviation| of each left or right turn (the junction stretch of the
        route under that command) the ego drives through."""
        k = min(int(self.world.routes.progress[0]), len(self.route) - 1)
        command = int(self.route.command[k])
        side = {int(Movement.LEFT): "left", int(Movement.RIGHT): "right"}.get(command)
        if side is None or not self.route.junction[k]:
            self._turn = None
            return
        if self._turn is None or self._turn[0] != side:
            self._turn = (side, k)
            self.turns[side].append(0.0)
        self.turns[side][-1] = max(self.turns[side][-1], round(abs(deviation), 3))

    def _contact(self, e: Event, deviation: float) -> CollisionRecord:
        world = self.world
        ego = world.pose[0]
        other_speed: float | None = None
        other_pose: list[float] | None = None
        if e.type == EventType.COLLISION_VEHICLE:
            kind = "vehicle"
            pose = world.pose[e.counterpart]
            other_speed = float(world.speed[e.counterpart])
            xy = world_to_local(pose[None, :2], ego)[0]
            other_pose = [float(xy[0]), float(xy[1]), float(wrap_angle(pose[2] - ego[2]))]
        elif e.type == EventType.COLLISION_PEDESTRIAN:
            kind = "pedestrian"
            xy = world_to_local(world.peds.xy[e.counterpart][None], ego)[0]
            other_speed = float(world.peds.speed[e.counterpart])
            other_pose = [float(xy[0]), float(xy[1]), 0.0]
        else:
            kind = "static"
        return CollisionRecord(
            t=round(world.t, 2),
            type=str(e.type),
            counterpart=int(e.counterpart),
            other_kind=kind,
            other_speed=None if other_speed is None else round(other_speed, 3),
            other_pose=None if other_pose is None else [round(v, 3) for v in other_pose],
            ego_speed=round(float(world.speed[0]), 3),
            ego_lateral_deviation=round(deviation, 3),
        )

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
            collision_events=[asdict(c) for c in self.contacts],
            turn_deviation={k: list(v) for k, v in self.turns.items()},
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
            active.append((i, run, policy.start(run.world, policy_seed(run, seed))))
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


def policy_seed(run: EpisodeRun, seed: int) -> int:
    """The seed a policy starts an episode with under the benchmark's ``seed`` (its perception
    noise): one per episode and benchmark seed."""
    return run.seed + 1_000_000 * seed


def _recorder(record_dir: Path, run: EpisodeRun, policy: Policy) -> Any:
    from lbw.record.episode import EpisodeRecorder

    path = record_dir / f"{run.spec.id}.rrd"
    bev = getattr(policy, "bev", None)
    return EpisodeRecorder(path, run.spec.id, run.world, run.route.xy, bev, seed=run.seed)


def run_episode(
    spec: EpisodeSpec, policy: Policy | None = None, *, max_seconds: float | None = None
) -> EpisodeResult:
    """Drive one suite episode with ``policy`` as the ego (default: the expert)."""
    return run_episodes([spec], policy, batch=1, max_seconds=max_seconds)[0]
