"""A Gymnasium environment around :class:`lbw.sim.world.World`: drive the ego along a route.

Importing this module registers ``lbw/Town01-v0``, ``lbw/Town02-v0`` and ``lbw/Town03-v0``::

    import gymnasium as gym
    import lbw.sim.env  # noqa: F401  (registers the ids)

    env = gym.make("lbw/Town02-v0", traffic="regular")
    obs, info = env.reset(seed=0)

The simulator knows nothing of perception or of the benchmark, so the ego's perceived BEV
(``obs="bev"``) and a suite's episodes as resets (``suite="nc-dense"``) are added from above it by
:mod:`lbw.bench.gym_env`, which registers them in :mod:`lbw.sim.env_hooks` when imported::

    import lbw.bench.gym_env  # noqa: F401  (registers the ids, the "bev" observation and suites)

    env = gym.make("lbw/Town02-v0", obs="bev", suite="nc-dense")
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lbw.geometry import world_to_local
from lbw.sim.env_hooks import (
    Episode,
    EpisodeSource,
    EpisodeStep,
    Observation,
    observation,
    register_observation,
    suite_source,
)
from lbw.sim.planner import ROUTE_SPACING, NoRouteError, Route, RouteAnchor, plan_route
from lbw.sim.routes_table import CAPACITY
from lbw.sim.town import Town, load_town
from lbw.sim.world import World
from lbw.sim.world_types import COLLISIONS, DT, Event, EventType, Traffic, WorldConfig

ROUTE_POINTS = 5  # route rows in the observation
ROUTE_STEP = 2.0  # [m] between observed route points
COLLISION_PENALTY = 10.0  # reward lost on an ego collision
ROUTE_TRIES = 50  # random start / goal pairs tried per reset
MAX_STEPS = 1000  # truncation of a random-route episode unless ``max_steps`` says otherwise
DEFAULT_TRAFFIC = Traffic.REGULAR  # of random-route episodes


class DrivingEnv(gym.Env):
    """Drive the ego (vehicle 0 of a :class:`World`) to the goal of its route.

    **Episodes.** Without ``suite``, each :meth:`reset` picks, with the env's ``np_random``, a
    random start (road lane, ``s``) and a random goal (road lane, ``s``), plans a route between
    them of at least ``route_min_length`` metres, and builds a fresh world (``traffic``
    background vehicles and pedestrians, default regular) seeded from ``np_random``; the episode
    is truncated after ``max_steps`` steps (default 1000). With ``suite`` (once
    :mod:`lbw.bench.gym_env` is imported) each reset is one of the suite's episodes in this
    town, with the suite's route, traffic, seeds, time-out and success rules (see that module).
    One step is ``DT`` = 0.1 s of simulated time.

    **Action** ``Box((3,), float32)``: ``(steer, throttle, brake)``; ``steer`` in [-1, 1] (+ = left,
    scales the front-wheel angle up to ``VehicleParams.max_steer``), ``throttle`` and ``brake`` in
    [0, 1] (scale ``max_accel`` / ``max_brake``). Actions are clipped to these bounds.

    **Observation** ``Dict``, by ``obs``: ``"state"`` (the default, :class:`StateObservation`)
    or ``"bev"`` (the ego's perceived BEV, :class:`lbw.bench.gym_env.BevObservation`);
    ``obs_config`` holds keyword arguments of the observation (``"bev"``: ``perception``, ``bev``).

    **Reward**: route progress [m] made this step (the change of the ego's projection on its
    route; slightly negative when the projection slides back), minus ``10`` on a step with an ego
    collision event (vehicle, pedestrian or static).

    **Termination** (random routes): an ego collision event (``EventType.COLLISION_*`` with
    ``agent == 0``) or ``GOAL_REACHED``. **Truncation**: after ``max_steps`` steps.

    **Info** (reset and step): ``"events"`` this step's events of every agent as dicts
    ``{"type": str (EventType value), "agent": int (vehicle index, 0 = ego), "counterpart": int
    (other vehicle / pedestrian / static index, -1 if none)}``; ``"distance_to_goal"`` [m]
    straight-line distance from the ego's centre to the goal; ``"route_remaining"`` [m] route
    length left ahead of the ego; ``"route_length"`` [m] the episode's route length; ``"step"``
    steps taken this episode; and what the episode adds (a suite's episode id and outcome).
    """

    metadata = {"render_modes": [], "render_fps": int(round(1.0 / DT))}

    def __init__(
        self,
        town: str = "Town01",
        traffic: str | Traffic | None = None,
        max_steps: int | None = None,
        route_min_length: float = 150.0,
        render_mode: str | None = None,
        obs: str = "state",
        suite: str | None = None,
        obs_config: dict[str, Any] | None = None,
    ):
        if render_mode is not None:
            raise ValueError(f"DrivingEnv has no render modes (got {render_mode!r})")
        if max_steps is not None and max_steps < 1:
            raise ValueError("max_steps must be >= 1")
        self.render_mode = None
        self.town_name = town
        self.suite = suite
        self.traffic = DEFAULT_TRAFFIC if traffic is None else Traffic(traffic)
        self.max_steps = MAX_STEPS if max_steps is None and suite is None else max_steps
        self.route_min_length = float(route_min_length)
        self.town: Town = load_town(town)
        self.max_route_length = (CAPACITY - 1) * ROUTE_SPACING  # longer routes do not fit a RouteTable row
        if self.route_min_length > self.max_route_length:
            raise ValueError(f"route_min_length must be <= {self.max_route_length} m")
        x0, y0, x1, y1 = self.town.bounds
        self.route_bound = float(np.hypot(x1 - x0, y1 - y0))
        self.max_speed = float(WorldConfig().vehicle.max_speed)
        self.action_low = np.array([-1.0, 0.0, 0.0], np.float32)
        self.action_high = np.array([1.0, 1.0, 1.0], np.float32)
        self.action_space = spaces.Box(low=self.action_low, high=self.action_high, dtype=np.float32)
        self._source = self._episode_source(suite, traffic)
        self._observer: Observation = observation(self, obs, obs_config or {})
        self.observation_space = self._observer.space
        self.world: World | None = None
        self.route: Route | None = None
        self._episode: Episode | None = None
        self._steps = 0
        self._progress = 0.0

    # -- set-up ------------------------------------------------------------------------------------
    def _episode_source(self, suite: str | None, traffic: str | Traffic | None) -> EpisodeSource:
        if suite is None:
            return RandomRoutes(self)
        if traffic is not None:
            raise ValueError(f"suite={suite!r} drives its own traffic: leave traffic= out")
        return suite_source(self, suite)

    @property
    def episode(self) -> Episode | None:
        """The episode in progress (``None`` before the first :meth:`reset`)."""
        return self._episode

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        super().reset(seed=seed)
        self._episode = episode = self._source.episode(seed, dict(options or {}))
        self.world, self.route = episode.world, episode.route
        self._steps = 0
        self._progress = float(self.world.routes.progress[0])
        self._observer.start(episode)
        return self._observer.observe(episode), self._info([])

    # -- stepping ----------------------------------------------------------------------------------
    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        episode = self._episode
        if episode is None:
            raise RuntimeError("call reset() before step()")
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(3), self.action_low, self.action_high)
        result = episode.step(a)
        self._steps += 1
        progress = float(episode.world.routes.progress[0])
        reward = (progress - self._progress) * ROUTE_SPACING
        self._progress = progress
        if any(e.agent == 0 and e.type in COLLISIONS for e in result.events):
            reward -= COLLISION_PENALTY
        obs = self._observer.observe(episode)
        return obs, float(reward), result.terminated, result.truncated, self._info(result.events)

    def _info(self, events: list[Event]) -> dict[str, Any]:
        episode = self._episode
        assert episode is not None
        w = episode.world
        remaining = float(w.routes.size[0] - 1 - w.routes.progress[0]) * ROUTE_SPACING
        return {
            "events": [
                {"type": str(e.type.value), "agent": int(e.agent), "counterpart": int(e.counterpart)}
                for e in events
            ],
            "distance_to_goal": w.distance_to_goal(),
            "route_remaining": max(remaining, 0.0),
            "route_length": float(episode.route.length),
            "step": self._steps,
            **episode.info(),
        }

    def render(self) -> None:
        return None


# -- random-route episodes ---------------------------------------------------------------------------
@dataclass
class RandomEpisode:
    """A random route's episode: it ends on an ego collision or at the goal, or after ``max_steps``."""

    world: World
    route: Route
    seed: int
    max_steps: int
    steps: int = 0

    def step(self, action: np.ndarray) -> EpisodeStep:
        events = self.world.step(action)
        self.steps += 1
        ego = [e for e in events if e.agent == 0]
        ended = any(e.type in COLLISIONS or e.type == EventType.GOAL_REACHED for e in ego)
        return EpisodeStep(events, ended, self.steps >= self.max_steps)

    def info(self) -> dict[str, Any]:
        return {}


class RandomRoutes:
    """Episodes of random routes and traffic, drawn from the env's ``np_random``."""

    def __init__(self, env: DrivingEnv):
        self.env = env

    def episode(self, seed: int | None, options: dict[str, Any]) -> RandomEpisode:
        if options:
            raise ValueError(
                f"random-route episodes take no reset options (got {sorted(options)}); see suite="
            )
        env = self.env
        route = self._random_route()
        world_seed = int(env.np_random.integers(0, 2**31 - 1))
        cfg = WorldConfig(town=env.town_name, traffic=env.traffic, seed=world_seed)
        world = World(cfg, ego_route=route, town=env.town)
        assert env.max_steps is not None
        return RandomEpisode(world, route, world_seed, env.max_steps)

    def _random_route(self) -> Route:
        env = self.env
        rng = env.np_random
        lanes = env.town.road_lanes()
        goal_radius = WorldConfig().goal_radius
        best: Route | None = None
        for _ in range(ROUTE_TRIES):
            start_lane = lanes[int(rng.integers(len(lanes)))]
            goal_lane = lanes[int(rng.integers(len(lanes)))]
            start = RouteAnchor(start_lane.id, float(rng.uniform(0.0, max(start_lane.length - 5.0, 0.0))))
            goal = RouteAnchor(goal_lane.id, float(rng.uniform(0.0, goal_lane.length)))
            try:
                route = plan_route(env.town, start, goal)
            except NoRouteError:
                continue
            if route.length > env.max_route_length or _passes_goal_early(route, goal_radius):
                continue
            if route.length >= env.route_min_length:
                return route
            if best is None or route.length > best.length:
                best = route
        if best is None:
            raise RuntimeError(f"no usable random route in {env.town.name}")
        return best  # the longest found when none reached route_min_length


def _passes_goal_early(route: Route, goal_radius: float) -> bool:
    """Whether the route comes within the goal radius (plus a margin) of its goal well before its
    end (e.g. along the opposite lane), where the world's distance-only goal test would fire."""
    d = np.linalg.norm(route.xy - route.xy[-1], axis=1)
    along_left = route.length - np.arange(len(route.xy)) * ROUTE_SPACING
    early = along_left > 3.0 * goal_radius
    return bool(np.any(d[early] < goal_radius + 1.0))


# -- the low-dimensional observation -----------------------------------------------------------------
class StateObservation:
    """``obs="state"``, ``Dict``:

    - ``"ego"`` ``Box((4,), float32)``: ``(speed [m/s] in [0, max_speed], steer [-1, 1],
      throttle [0, 1], brake [0, 1])``; the controls are those applied on the last step (zeros
      after reset).
    - ``"command"`` ``Discrete(4)``: the route command at the ego's route position
      (0 follow lane, 1 left, 2 right, 3 straight; :class:`lbw.sim.town.Movement`).
    - ``"route"`` ``Box((5, 2), float32)`` [m]: route points in the ego frame (origin at the box
      centre, x forward, y left). Row 0 is the route point at the ego's current route progress
      (its projection on the route); row ``k`` lies ``2 k`` metres further along the route. Rows
      past the goal repeat the goal. Values are clipped to ``+- route_bound`` (the town's bounding
      box diagonal).
    - ``"goal"`` ``Box((2,), float32)`` [m]: the route's end (the goal) in the ego frame, clipped
      like ``"route"``.
    """

    def __init__(self, env: DrivingEnv):
        self.env = env
        b = env.route_bound
        self.space = spaces.Dict(
            {
                "ego": spaces.Box(
                    low=np.array([0.0, -1.0, 0.0, 0.0], np.float32),
                    high=np.array([env.max_speed, 1.0, 1.0, 1.0], np.float32),
                    dtype=np.float32,
                ),
                "command": spaces.Discrete(4),
                "route": spaces.Box(-b, b, shape=(ROUTE_POINTS, 2), dtype=np.float32),
                "goal": spaces.Box(-b, b, shape=(2,), dtype=np.float32),
            }
        )

    def start(self, episode: Episode) -> None:
        return None

    def observe(self, episode: Episode) -> dict[str, Any]:
        env, w = self.env, episode.world
        pose = w.pose[0]
        size = int(w.routes.size[0])
        p = w.routes.progress[0] + np.arange(ROUTE_POINTS) * (ROUTE_STEP / ROUTE_SPACING)
        p = np.clip(p, 0.0, size - 1)
        i0 = np.floor(p).astype(np.int64)
        i1 = np.minimum(i0 + 1, size - 1)
        f = (p - i0)[:, None]
        pts = w.routes.xy[0, i0] * (1.0 - f) + w.routes.xy[0, i1] * f
        b = env.route_bound
        route = np.clip(world_to_local(pts, pose), -b, b).astype(np.float32)
        goal = np.clip(world_to_local(episode.route.xy[-1:], pose)[0], -b, b).astype(np.float32)
        control = np.clip(w.control[0], env.action_low, env.action_high)
        ego = np.array([min(float(w.speed[0]), env.max_speed), *control], np.float32)
        return {"ego": ego, "command": int(w.ego_command()), "route": route, "goal": goal}


register_observation("state", StateObservation)


def register_envs() -> None:
    """Register ``lbw/TownXX-v0`` (idempotent)."""
    for town in ("Town01", "Town02", "Town03"):
        env_id = f"lbw/{town}-v0"
        if env_id not in gym.envs.registry:
            gym.register(id=env_id, entry_point="lbw.sim.env:DrivingEnv", kwargs={"town": town})


register_envs()
