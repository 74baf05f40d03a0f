"""The Gymnasium environment as the learned agent and the benchmark see it.

Importing this module registers, on :class:`lbw.sim.env.DrivingEnv` (the ids ``lbw/TownXX-v0``):

- ``obs="bev"`` (:class:`BevObservation`): what the learned agent's network is fed at test time
  (:meth:`lbw.control.agent.LearnedAgent.act`): the ego's own perception (LiDAR, noisy
  detections, the lights it sees; :func:`lbw.perception.ego.perceive`) drawn as its BEV with the
  visibility plane (:func:`lbw.perception.ego.scene`, :class:`lbw.bev.render.BevRenderer`), with
  its speed and the route command;
- ``suite=NAME`` (:class:`SuiteEpisodes`): each reset is one of the suite's episodes in the env's
  town (:func:`lbw.bench.suites.suite_episodes`), run by :class:`lbw.bench.episode.EpisodeRun`
  as the benchmark runs it: the same route, traffic and seed, the suite's success radius,
  collision rule and time-out. ``reset(options={"episode": i})`` picks the ``i``-th; without it
  the resets go through the suite in order (a ``seed`` starts again at episode 0). The ``seed``
  is the benchmark's policy seed (``run_episodes(..., seed=)``): it draws the perception noise.

::

    import gymnasium as gym
    import lbw.bench.gym_env  # noqa: F401  (registers the ids, obs="bev" and suite=)

    env = gym.make("lbw/Town02-v0", obs="bev", suite="nc-dense")
    obs, info = env.reset(seed=0, options={"episode": 3})
    # obs["bev"] (8, 96, 96) uint8 0/1, obs["speed"] (1,) float32 [m/s], obs["command"] int
    ...
    obs, reward, terminated, truncated, info = env.step(action)
    # at the end: info["outcome"] "success" | "collision" | "timeout", info["is_success"],
    # info["result"] the EpisodeResult record the benchmark writes

A suite's episode ends as the benchmark's does: the goal reached (``terminated``, success), a
collision where the suite ends on one (NoCrash; ``terminated``), or its time-out (``truncated``);
``max_steps`` replaces the time-out by ``max_steps`` steps, as the runner's ``max_seconds``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from lbw.bench.episode import EpisodeRun, Outcome, policy_seed
from lbw.bench.suites import EpisodeSpec, SuiteError, get_suite, suite_episodes
from lbw.bev.render import NUM_PLANES, BevConfig, BevRenderer
from lbw.control.agent import perceived_planes, perception_rng
from lbw.perception.ego import EgoPerception
from lbw.sim.env import DrivingEnv, register_envs
from lbw.sim.env_hooks import Episode, EpisodeStep, register_episode_source, register_observation
from lbw.sim.planner import Route
from lbw.sim.town import Movement
from lbw.sim.world import World
from lbw.sim.world_types import DT


class BevObservation:
    """``obs="bev"``, ``Dict``:

    - ``"bev"`` ``Box((8, H, W), uint8)`` 0/1: the 7 BEV channels of :class:`lbw.bev.render.Channel`
      and the visibility plane, of what the ego perceived this step, in its own frame (H = W =
      ``BevConfig.size``, 96 by default);
    - ``"speed"`` ``Box((1,), float32)`` [m/s] in [0, max_speed]: the ego's speed;
    - ``"command"`` ``Discrete(4)``: the route command (:class:`lbw.sim.town.Movement`).

    Perception draws its noise from ``default_rng([episode seed, 23])`` as the learned agent's
    does, so a suite's episode under seed ``s`` is perceived as ``run_episodes(..., seed=s)``
    perceives it. ``perception`` and ``bev`` default to the configs a default collection uses; pass
    a checkpoint's to see what its model was trained on.
    """

    def __init__(
        self, env: DrivingEnv, perception: EgoPerception | None = None, bev: BevConfig | None = None
    ):
        self.max_speed = env.max_speed
        self.perception = perception or EgoPerception()
        self.renderer = BevRenderer(env.town, bev)
        n = self.renderer.config.size
        self.space = spaces.Dict(
            {
                "bev": spaces.Box(0, 1, shape=(NUM_PLANES, n, n), dtype=np.uint8),
                "speed": spaces.Box(0.0, self.max_speed, shape=(1,), dtype=np.float32),
                "command": spaces.Discrete(len(Movement)),
            }
        )
        self.rng = np.random.default_rng()

    def start(self, episode: Episode) -> None:
        self.rng = perception_rng(episode.seed)

    def observe(self, episode: Episode) -> dict[str, Any]:
        world = episode.world
        planes = perceived_planes(world, self.rng, self.perception, self.renderer)
        speed = np.array([min(float(world.speed[0]), self.max_speed)], np.float32)
        return {"bev": planes, "speed": speed, "command": int(world.ego_command())}


class SuiteEpisode:
    """One suite episode stepped by the benchmark's :class:`EpisodeRun` (its rules, its tallies)."""

    def __init__(self, run: EpisodeRun, seed: int):
        self.run = run
        self.seed = seed

    @property
    def world(self) -> World:
        return self.run.world

    @property
    def route(self) -> Route:
        return self.run.route

    def step(self, action: np.ndarray) -> EpisodeStep:
        run = self.run
        if run.done:
            raise RuntimeError(f"episode {run.spec.id} is over ({run.outcome}): call reset()")
        done = run.step(action)
        timed_out = done and run.outcome == Outcome.TIMEOUT
        return EpisodeStep(list(run.world.events), done and not timed_out, timed_out)

    def info(self) -> dict[str, Any]:
        run = self.run
        out: dict[str, Any] = {"episode": run.spec.id}
        if run.done:
            out |= {
                "outcome": str(run.outcome),
                "reason": run.reason,
                "is_success": run.outcome == Outcome.SUCCESS,
                "result": run.result().to_json(),
            }
        return out


class SuiteEpisodes:
    """A suite's episodes in the env's town, one per reset (see the module's docstring)."""

    def __init__(self, env: DrivingEnv, suite: str):
        self.specs = _suite_specs(suite, env.town_name)
        self.max_seconds = None if env.max_steps is None else env.max_steps * DT
        self.seed = 0  # the benchmark's policy seed
        self.next = 0

    def episode(self, seed: int | None, options: dict[str, Any]) -> SuiteEpisode:
        unknown = sorted(set(options) - {"episode"})
        if unknown:
            raise ValueError(f"unknown reset options {unknown}; a suite's reset takes 'episode'")
        if seed is not None:
            self.seed, self.next = int(seed), 0
        index = self._index(options.get("episode", self.next))
        self.next = (index + 1) % len(self.specs)
        run = EpisodeRun(self.specs[index], max_seconds=self.max_seconds)
        return SuiteEpisode(run, policy_seed(run, self.seed))

    def _index(self, value: Any) -> int:
        n = len(self.specs)
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or not 0 <= value < n:
            raise ValueError(f"options['episode'] must be an int in [0, {n}) (got {value!r})")
        return int(value)


def _suite_specs(name: str, town: str) -> list[EpisodeSpec]:
    suite = get_suite(name)  # SuiteError (a ValueError) names the suites
    try:
        return suite_episodes(suite, town)
    except SuiteError as err:
        raise SuiteError(
            f"suite {name!r} cannot run in {town}: {err} (its town is {suite.default_town})"
        ) from err


register_observation("bev", BevObservation)
register_episode_source(SuiteEpisodes)
register_envs()
