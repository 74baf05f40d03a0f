"""The Gymnasium env as the learned agent and the benchmark see it (lbw.bench.gym_env): the
perceived BEV observation and a suite's episodes as resets (Town02: small and quick)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from untrained import untrained_agent

import lbw.bench.gym_env  # noqa: F401  (registers obs="bev" and suite=)
import lbw.sim.env_hooks as hooks
from lbw.bench.episode import EpisodeRun, run_episodes
from lbw.bench.suites import SuiteError, get_suite, load_routes, route_for, suite_episodes
from lbw.bev.render import NUM_PLANES, BevRenderer, Channel, Scene
from lbw.geometry import box_corners
from lbw.sim.env import DrivingEnv, StateObservation
from lbw.sim.world import World

SUITE = "nc-dense"
EPISODE = 6  # route 3, traffic seed 0: other cars in view from the first step
CRUISE = np.array([0.0, 0.4, 0.0], np.float32)


def _suite_env(seed: int, episode: int = EPISODE, **kw) -> tuple[gym.Env, dict]:
    env = gym.make("lbw/Town02-v0", obs="bev", suite=SUITE, **kw)
    obs, _ = env.reset(seed=seed, options={"episode": episode})
    return env, obs


def _truth(world: World, renderer: BevRenderer, radius: float) -> np.ndarray:
    """The planes of what is there (every other car, every pedestrian, every light), not of what
    the ego perceived."""
    vp = world.config.vehicle
    boxes = box_corners(world.pose[1:], vp.length, vp.width).reshape(-1, 4, 2)
    scene = Scene(boxes, world.peds.xy, radius, world.light_states)
    return renderer.render(world.pose[0], scene)


def test_check_env_bev() -> None:
    check_env(DrivingEnv(town="Town02", traffic="empty", obs="bev"), skip_render_check=True)
    check_env(DrivingEnv(town="Town02", obs="bev", suite="nc-empty"), skip_render_check=True)


def test_bev_space() -> None:
    space = DrivingEnv(town="Town02", traffic="empty", obs="bev").observation_space
    assert set(space.spaces) == {"bev", "speed", "command"}
    bev = space["bev"]
    assert bev.shape == (NUM_PLANES, 96, 96) and bev.dtype == np.uint8
    assert space["speed"].shape == (1,) and space["speed"].dtype == np.float32
    assert space["command"].n == 4


def test_bev_is_the_learned_agents_input() -> None:
    """Step by step, the observation is what LearnedAgent.observe renders for the same world from
    the generator the benchmark gives the agent (run_episodes' seed); the truth looks otherwise."""
    seed = 2
    env, obs = _suite_env(seed)
    episode = env.unwrapped.episode
    world = episode.world
    agent = untrained_agent()
    state = agent.start(world, episode.run.seed + 1_000_000 * seed)
    renderer = BevRenderer(world.town, agent.bev)
    planes = np.empty((NUM_PLANES, agent.bev.size, agent.bev.size), np.uint8)
    differs_from_truth = []
    for _ in range(4):
        agent.observe(world, state, planes)
        np.testing.assert_array_equal(obs["bev"], planes)
        assert obs["speed"][0] == np.float32(world.speed[0])
        assert obs["command"] == world.ego_command()
        dynamic = [Channel.VEHICLE, Channel.PEDESTRIAN]
        truth = _truth(world, renderer, agent.perception.pedestrian_radius)
        differs_from_truth.append(not np.array_equal(obs["bev"][dynamic], truth[dynamic]))
        obs, *_ = env.step(CRUISE)
    assert any(differs_from_truth)


def test_suite_reset_is_the_suites_episode() -> None:
    env, _ = _suite_env(seed=0)
    spec = suite_episodes(get_suite(SUITE), "Town02")[EPISODE]
    run = EpisodeRun(spec)
    world = env.unwrapped.world
    expected = route_for(world.town, load_routes("Town02", get_suite(SUITE).route_set)[spec.route])
    np.testing.assert_array_equal(env.unwrapped.route.xy, expected.xy)
    assert world.config.seed == run.seed
    assert world.config.traffic == get_suite(SUITE).traffic
    np.testing.assert_array_equal(world.pose, run.world.pose)  # the same traffic
    _, info = env.reset(options={"episode": EPISODE})
    assert info["episode"] == spec.id


def test_resets_go_through_the_suite_and_a_seed_starts_again() -> None:
    env = gym.make("lbw/Town02-v0", suite="nc-empty")
    ids = [env.reset(seed=0)[1]["episode"]] + [env.reset()[1]["episode"] for _ in range(2)]
    specs = suite_episodes(get_suite("nc-empty"), "Town02")
    assert ids == [s.id for s in specs[:3]]
    assert env.reset(seed=1)[1]["episode"] == specs[0].id
    assert env.reset(options={"episode": 9})[1]["episode"] == specs[9].id
    assert env.reset()[1]["episode"] == specs[10].id


def _bev_rollout(seed: int) -> list[np.ndarray]:
    env, obs = _suite_env(seed)
    out = [obs["bev"]]
    for _ in range(3):
        obs, *_ = env.step(CRUISE)
        out.append(obs["bev"])
    return out


def test_suite_resets_deterministic_for_a_seed() -> None:
    a, b, c = _bev_rollout(5), _bev_rollout(5), _bev_rollout(6)
    for pa, pb in zip(a, b, strict=True):
        np.testing.assert_array_equal(pa, pb)
    assert any(not np.array_equal(pa, pc) for pa, pc in zip(a, c, strict=True))  # other perception noise


def test_driving_the_env_is_running_the_benchmark() -> None:
    """The learned agent fed the env's observations ends its episode with the benchmark's record."""
    seed, steps = 1, 30
    env, obs = _suite_env(seed, max_steps=steps)
    agent = untrained_agent()
    state = agent.start(env.unwrapped.world, 0)  # its controller; its perception is the env's
    done, info = False, {}
    while not done:
        wp = agent.predict(obs["bev"][None], obs["speed"], np.array([obs["command"]]))[0]
        control = state.controller.control(wp, float(env.unwrapped.world.speed[0]), int(obs["command"]))
        obs, _, terminated, truncated, info = env.step(control)
        done = terminated or truncated
    spec = suite_episodes(get_suite(SUITE), "Town02")[EPISODE]
    bench = run_episodes([spec], untrained_agent(), seed=seed, max_seconds=steps * 0.1)[0]
    assert info["result"] == bench.to_json()
    assert info["outcome"] == str(bench.outcome)
    assert info["is_success"] == (bench.outcome == "success")
    assert truncated == (bench.outcome == "timeout")


def test_step_after_the_end_raises() -> None:
    env, _ = _suite_env(seed=0, max_steps=1)
    *_, truncated, info = env.step(CRUISE)
    assert truncated and info["outcome"] == "timeout"
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(CRUISE)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"obs": "rgb"}, ValueError, "unknown obs 'rgb'; available: state, bev"),
        ({"suite": "nc-nope"}, SuiteError, "unknown suite 'nc-nope'"),
        ({"suite": "t3-nc-dense"}, SuiteError, "cannot run in Town02.*t3-nocrash.*its town is Town03"),
        ({"suite": "dev-nc-dense"}, SuiteError, "cannot run in Town02"),
        ({"suite": "nc-dense", "traffic": "empty"}, ValueError, "drives its own traffic"),
        ({"obs": "bev", "obs_config": {"colour": True}}, TypeError, "colour"),
    ],
)
def test_bad_arguments_raise(kwargs: dict, error: type[Exception], match: str) -> None:
    with pytest.raises(error, match=match):
        gym.make("lbw/Town02-v0", **kwargs)


@pytest.mark.parametrize("options", [{"episode": 50}, {"episode": -1}, {"episode": "3"}, {"route": 3}])
def test_bad_reset_options_raise(options: dict) -> None:
    env = gym.make("lbw/Town02-v0", suite="nc-empty")
    with pytest.raises(ValueError, match="episode"):
        env.reset(seed=0, options=options)


def test_random_routes_take_no_options() -> None:
    env = gym.make("lbw/Town02-v0", traffic="empty")
    with pytest.raises(ValueError, match="no reset options"):
        env.reset(seed=0, options={"episode": 1})


def test_without_the_bench_module_the_errors_say_what_to_import(monkeypatch) -> None:
    monkeypatch.setattr(hooks, "OBSERVATIONS", {"state": StateObservation})
    monkeypatch.setattr(hooks, "SUITE_SOURCES", {})
    with pytest.raises(ValueError, match="import lbw.bench.gym_env"):
        DrivingEnv(town="Town02", obs="bev")
    with pytest.raises(ValueError, match="import lbw.bench.gym_env"):
        DrivingEnv(town="Town02", suite="nc-dense")
