"""What :class:`lbw.sim.env.DrivingEnv` is made of, and how the layers above the simulator add to it.

An env steps one :class:`Episode` at a time, made by an :class:`EpisodeSource` at each reset, and
reads its observation off it with an :class:`Observation`. The simulator brings random-route
episodes and the low-dimensional ``"state"`` observation (:mod:`lbw.sim.env`); what needs
perception or the benchmark is registered here from above (:mod:`lbw.bench.gym_env`: the
``"bev"`` observation and a suite's episodes), so that lbw.sim imports nothing above it. The
registries live in this module of their own so that reloading :mod:`lbw.sim.env` keeps them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lbw.sim.planner import Route
from lbw.sim.world import World
from lbw.sim.world_types import Event

EXTENSION_MODULE = "lbw.bench.gym_env"  # registers the observation and episodes above the simulator


@dataclass(frozen=True)
class EpisodeStep:
    """What one step of an episode reports: the world's events and whether the episode ended."""

    events: list[Event]
    terminated: bool
    truncated: bool


class Episode(Protocol):
    """One episode in progress: its world, the ego's route and the rules that end it."""

    @property
    def world(self) -> World: ...

    @property
    def route(self) -> Route: ...

    @property
    def seed(self) -> int: ...  # the episode's own seed, for an observation's randomness (perception noise)

    def step(self, action: np.ndarray) -> EpisodeStep: ...

    def info(self) -> dict[str, Any]: ...  # what the episode adds to the env's ``info``


class EpisodeSource(Protocol):
    """Makes the episode of each :meth:`lbw.sim.env.DrivingEnv.reset`."""

    def episode(self, seed: int | None, options: dict[str, Any]) -> Episode: ...


class Observation(Protocol):
    """One kind of observation of the env: its space, and how it is read off an episode."""

    space: spaces.Dict

    def start(self, episode: Episode) -> None: ...  # a new episode begins

    def observe(self, episode: Episode) -> dict[str, Any]: ...


ObservationFactory = Callable[..., Observation]  # (env, **obs_config) -> the observation
SourceFactory = Callable[..., EpisodeSource]  # (env, suite name) -> its episodes

OBSERVATIONS: dict[str, ObservationFactory] = {}
SUITE_SOURCES: dict[str, SourceFactory] = {}  # the one key "suite", once registered


def register_observation(name: str, factory: ObservationFactory) -> None:
    """Make ``obs=name`` build its observation with ``factory(env, **obs_config)`` (idempotent)."""
    OBSERVATIONS[name] = factory


def register_episode_source(factory: SourceFactory) -> None:
    """Make ``suite=NAME`` draw each reset's episode from ``factory(env, NAME)`` (idempotent)."""
    SUITE_SOURCES["suite"] = factory


def observation(env: gym.Env, name: str, config: dict[str, Any]) -> Observation:
    """The registered observation ``name`` of ``env``."""
    if name not in OBSERVATIONS:
        hint = "" if SUITE_SOURCES else f" (more come with `import {EXTENSION_MODULE}`)"
        raise ValueError(f"unknown obs {name!r}; available: {', '.join(OBSERVATIONS)}{hint}")
    return OBSERVATIONS[name](env, **config)


def suite_source(env: gym.Env, suite: str) -> EpisodeSource:
    """The registered source of ``suite``'s episodes in ``env``'s town."""
    if "suite" not in SUITE_SOURCES:
        raise ValueError(f"suite={suite!r} needs the benchmark's suites: `import {EXTENSION_MODULE}` first")
    return SUITE_SOURCES["suite"](env, suite)
