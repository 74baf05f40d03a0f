"""The PID controller, the policy interface and the learned agent in the closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from lbw.bench.episode import EpisodeRun, Outcome, run_episode, run_episodes
from lbw.bench.suites import EpisodeSpec
from lbw.bev.render import BevConfig
from lbw.control.agent import LearnedAgent
from lbw.control.pid import ControllerConfig, PidController, arc_curvature, point_on_arc, target_speed
from lbw.control.policy import RouteFollower
from lbw.model.checkpoint import Checkpoint
from lbw.model.waypoint_net import ModelConfig, WaypointNet
from lbw.sim.town import Movement


def straight(speed: float, k: int = 5, dt: float = 0.5) -> np.ndarray:
    return np.stack([speed * dt * np.arange(1, k + 1), np.zeros(k)], -1)


def test_arc_fit_and_aim_point() -> None:
    r = 10.0  # a left circle of radius 10 m through the origin, tangent to x
    phi = np.linspace(0.2, 1.0, 5)
    wp = np.stack([r * np.sin(phi), r - r * np.cos(phi)], -1)
    assert arc_curvature(wp) == pytest.approx(0.1, rel=1e-6)
    assert arc_curvature(wp * [1, -1]) == pytest.approx(-0.1, rel=1e-6)
    assert arc_curvature(straight(5.0)) == 0.0
    p = point_on_arc(0.1, float(np.linalg.norm(wp[2])))
    assert np.allclose(p, wp[2], atol=1e-9)
    assert target_speed(straight(6.0), ControllerConfig()) == pytest.approx(6.0)


def test_pid_brakes_below_one_metre_per_second() -> None:
    pid = PidController()
    steer, throttle, brake = pid.control(straight(0.3), speed=4.0, command=Movement.FOLLOW)
    assert brake == 1.0 and throttle == 0.0
    steer, throttle, brake = pid.control(straight(6.0), speed=2.0, command=Movement.FOLLOW)
    assert brake == 0.0 and throttle > 0.0
    steer, throttle, brake = pid.control(straight(3.0), speed=9.0, command=Movement.FOLLOW)
    assert throttle == 0.0 and 0.0 < brake < 1.0  # well above the target: brake gently


def test_pid_steers_towards_the_waypoints() -> None:
    left = np.stack([np.linspace(2, 10, 5), np.linspace(0.2, 3.0, 5)], -1)
    assert PidController().control(left, 5.0, Movement.LEFT)[0] > 0.05
    assert PidController().control(left * [1, -1], 5.0, Movement.RIGHT)[0] < -0.05
    assert abs(PidController().control(straight(5.0), 5.0, Movement.FOLLOW)[0]) < 1e-9


def test_pid_follows_route_waypoints_in_the_simulator() -> None:
    """Waypoints read off the true route, through the PID: the ego reaches the goal of an
    nc-empty episode without touching anything or leaving the road."""
    run = EpisodeRun(EpisodeSpec("nc-empty", "Town02", 4, 0))  # 156 m: straights and a left turn
    policy = RouteFollower(speed=6.0)
    state = policy.start(run.world, run.seed)
    worst = 0.0
    while not run.done:
        run.step(policy.act([run.world], [state])[0])
        gap = np.linalg.norm(run.route.xy - run.world.pose[0, :2], axis=1).min()
        worst = max(worst, float(gap))
    result = run.result()
    assert result.outcome == Outcome.SUCCESS, result.reason
    assert result.collisions == {} and result.off_road_steps == 0
    # [m] from the route's centre line: aiming 1-1.5 s ahead, the controller cuts the tight
    # junction corners of Town02 by about 2 m, but never leaves the road
    assert worst < 2.5


def _untrained_agent() -> LearnedAgent:
    torch.manual_seed(0)
    bev = BevConfig()
    model = WaypointNet(ModelConfig.for_bev(bev)).eval()
    return LearnedAgent(Checkpoint(model, model.config, bev, {"variant": "test"}))


def test_learned_agent_batches_episodes_and_is_deterministic() -> None:
    specs = [EpisodeSpec("nc-regular", "Town02", r, 0) for r in (0, 1, 2)]
    agent = _untrained_agent()
    batched = run_episodes(specs, agent, batch=3, max_seconds=3.0)
    single = [run_episode(s, agent, max_seconds=3.0) for s in specs]
    assert [r.to_json() for r in batched] == [r.to_json() for r in single]
    assert all(r.steps == 30 or r.outcome != Outcome.TIMEOUT for r in batched)


def test_learned_agent_sees_only_its_perception() -> None:
    """The BEV the agent renders holds the vehicles its LiDAR detected, and its visibility plane
    is not all ones in traffic."""
    agent = _untrained_agent()
    run = EpisodeRun(EpisodeSpec("nc-dense", "Town02", 3, 0))
    state = agent.start(run.world, run.seed)
    for _ in range(5):
        run.step(agent.act([run.world], [state])[0])
    assert state.planes is not None and state.planes.shape == (8, 96, 96)
    assert 0 < state.planes[7].mean() < 1
    assert state.waypoints.shape == (5, 2)
    assert math.isfinite(float(state.waypoints.sum()))
