"""The Gymnasium wrapper lbw.sim.env.DrivingEnv (Town02: small and quick)."""

from __future__ import annotations

import importlib

import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import check_env

import lbw.sim.env as lbw_env
from lbw.sim.env import DrivingEnv


def test_check_env() -> None:
    env = DrivingEnv(town="Town02", traffic="empty")
    check_env(env, skip_render_check=True)


def test_registered_and_idempotent() -> None:
    importlib.reload(lbw_env)  # a second registration must not fail
    lbw_env.register_envs()
    for town in ("Town01", "Town02", "Town03"):
        spec = gym.spec(f"lbw/{town}-v0")
        assert spec.entry_point == "lbw.sim.env:DrivingEnv"
        assert spec.kwargs["town"] == town


def test_make_random_steps() -> None:
    env = gym.make("lbw/Town02-v0", traffic="regular")
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    assert info["route_length"] >= 150.0
    env.action_space.seed(3)
    for _ in range(50):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
        assert np.isfinite(reward)
        assert isinstance(info["events"], list)
        for e in info["events"]:
            assert set(e) == {"type", "agent", "counterpart"}
        assert info["distance_to_goal"] >= 0.0
        if terminated or truncated:
            obs, info = env.reset()
    env.close()


def _rollout(seed: int, steps: int) -> list[dict]:
    env = DrivingEnv(town="Town02", traffic="regular")
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [obs]
    for _ in range(steps):
        action = rng.uniform([-0.2, 0.0, 0.0], [0.2, 1.0, 0.2]).astype(np.float32)
        obs, _, terminated, truncated, _ = env.step(action)
        out.append(obs)
        if terminated or truncated:
            break
    return out


def test_same_seed_same_observations() -> None:
    a, b = _rollout(11, 30), _rollout(11, 30)
    assert len(a) == len(b)
    for oa, ob in zip(a, b, strict=True):
        assert oa["command"] == ob["command"]
        for key in ("ego", "route", "goal"):
            np.testing.assert_array_equal(oa[key], ob[key])
    c = _rollout(12, 0)
    assert not np.array_equal(a[0]["goal"], c[0]["goal"])  # another seed, another route


def test_full_brake_stays_still() -> None:
    env = DrivingEnv(town="Town02", traffic="empty")
    obs, info = env.reset(seed=5)
    np.testing.assert_allclose(obs["route"][:, 0], [0.0, 2.0, 4.0, 6.0, 8.0], atol=1e-4)  # on the route
    np.testing.assert_allclose(obs["route"][:, 1], 0.0, atol=1e-4)
    start_goal = info["distance_to_goal"]
    for _ in range(20):
        obs, reward, terminated, truncated, info = env.step(np.array([0.0, 0.0, 1.0], np.float32))
        assert obs["ego"][0] == 0.0
        assert reward == 0.0
        assert not terminated and not truncated
    np.testing.assert_allclose(obs["ego"], [0.0, 0.0, 0.0, 1.0])
    assert info["distance_to_goal"] == start_goal
    assert info["route_remaining"] == info["route_length"]


def test_throttle_makes_progress_and_truncates() -> None:
    env = DrivingEnv(town="Town02", traffic="empty", max_steps=40)
    env.reset(seed=2)
    total, truncated, steps = 0.0, False, 0
    while not truncated:
        _, reward, terminated, truncated, info = env.step(np.array([0.0, 0.6, 0.0], np.float32))
        total += reward
        steps += 1
        if terminated:
            break
    assert steps == 40 and truncated
    assert total > 5.0
    assert abs(total - (info["route_length"] - info["route_remaining"])) < 1e-6
