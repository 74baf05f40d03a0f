"""The PID controller, the policy interface and the learned agent in the closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
from untrained import untrained_agent

from lbw.bench.episode import EpisodeRun, Outcome, run_episode, run_episodes
from lbw.bench.suites import EpisodeSpec
from lbw.control.pid import (
    ControllerConfig,
    Lateral,
    Longitudinal,
    PidController,
    arc_curvature,
    fit_circle,
    path_point,
    point_on_arc,
    project_on_circle,
    speed_plan,
    target_speed,
)
from lbw.control.policy import ExpertPolicy, OraclePolicy, RouteFollower, oracle_waypoints
from lbw.sim.expert import ExpertConfig, planned_distances
from lbw.sim.routes_table import RouteTable
from lbw.sim.town import Movement, load_town
from lbw.sim.vehicles import VehicleParams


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


LBC = ControllerConfig(lateral=Lateral.TANGENT_ARC, longitudinal=Longitudinal.LBC, aim_left=3)


def test_pid_brakes_below_one_metre_per_second() -> None:
    for cfg in (LBC, ControllerConfig()):
        pid = PidController(cfg)
        steer, throttle, brake = pid.control(straight(0.3), speed=4.0, command=Movement.FOLLOW)
        assert brake == 1.0 and throttle == 0.0
        steer, throttle, brake = pid.control(straight(6.0), speed=2.0, command=Movement.FOLLOW)
        assert brake == 0.0 and throttle > 0.0
    steer, throttle, brake = PidController(LBC).control(straight(3.0), speed=9.0, command=Movement.FOLLOW)
    assert throttle == 0.0 and 0.0 < brake < 1.0  # well above the target: brake gently


def test_plan_longitudinal_brakes_in_proportion_and_follows_the_planned_acceleration() -> None:
    """The plan fit reads (v, a) off the waypoints; the pedals give that acceleration through the
    vehicle's own limits, braking in proportion when too fast (LBC coasted up to +2 m/s)."""
    cfg = ControllerConfig(longitudinal=Longitudinal.PLAN, speed_gain=1.0)
    t = cfg.waypoint_dt * np.arange(1, 6)
    accelerating = np.stack([4.0 * t + 0.5 * 1.5 * t**2, np.zeros(5)], -1)
    v, a = speed_plan(accelerating, cfg)
    assert v == pytest.approx(4.0, abs=1e-9) and a == pytest.approx(1.5, abs=1e-9)
    vp = cfg.vehicle
    _, throttle, brake = PidController(cfg).control(accelerating, speed=4.0, command=Movement.FOLLOW)
    assert brake == 0.0 and throttle == pytest.approx((1.5 + vp.rolling_decel) / vp.max_accel)
    _, throttle, brake = PidController(cfg).control(straight(5.0), speed=6.0, command=Movement.FOLLOW)
    assert throttle == 0.0 and brake == pytest.approx((1.0 - vp.rolling_decel) / vp.max_brake)


def test_circle_fit_projection_and_path_point() -> None:
    r = 10.0
    phi = np.linspace(0.0, 1.0, 6)
    pts = np.stack([r * np.sin(phi), r - r * np.cos(phi)], -1)  # through the origin, centre (0, 10)
    centre, radius = fit_circle(pts)
    assert np.allclose(centre, [0.0, 10.0], atol=1e-6) and radius == pytest.approx(10.0, abs=1e-6)
    assert fit_circle(straight(5.0)) is None
    off = np.array([5.0, 0.0])
    assert np.linalg.norm(project_on_circle(off, (centre, radius)) - centre) == pytest.approx(10.0)
    wp = np.array([[1.0, 0.0], [2.0, 0.0], [2.0, 1.0], [2.0, 2.0], [2.0, 2.0]])
    assert np.allclose(path_point(wp, 2.5), [2.0, 0.5])
    assert np.allclose(path_point(wp, 5.0), [2.0, 3.0])  # past the end: along the last real segment
    assert np.allclose(path_point(np.zeros((5, 2)), 3.0), [3.0, 0.0])  # standing: straight ahead


def test_pid_steers_towards_the_waypoints() -> None:
    left = np.stack([np.linspace(2, 10, 5), np.linspace(0.2, 3.0, 5)], -1)
    for lateral in Lateral:
        cfg = ControllerConfig(lateral=lateral)
        assert PidController(cfg).control(left, 5.0, Movement.LEFT)[0] > 0.05, lateral
        assert PidController(cfg).control(left * [1, -1], 5.0, Movement.RIGHT)[0] < -0.05, lateral
        assert abs(PidController(cfg).control(straight(5.0), 5.0, Movement.FOLLOW)[0]) < 1e-9, lateral


def test_pid_follows_route_waypoints_in_the_simulator() -> None:
    """Waypoints read off the true route, through the PID: the ego reaches the goal of an
    nc-empty episode without touching anything or leaving the road."""
    run = EpisodeRun(EpisodeSpec("nc-empty", "Town02", 4, 0))  # 156 m: straights and a left turn
    policy = RouteFollower(speed=6.0, controller=LBC)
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


def _max_deviation_and_result(policy, spec: EpisodeSpec):  # noqa: ANN001, ANN202
    run = EpisodeRun(spec)
    state = policy.start(run.world, run.seed)
    worst = 0.0
    while not run.done:
        run.step(policy.act([run.world], [state])[0])
        worst = max(worst, abs(run.lateral_deviation()))
    return worst, run.result()


def test_oracle_drives_a_town01_route_with_both_turns_inside_its_lane() -> None:
    """The true route at the expert's planned speeds through the default controller: the goal of
    a Town01 development route with left and right turns, never more than 0.5 m outside its lane
    (lane 3.5 m, car 2 m: the centre at most 1.25 m off the centre line), and within 0.2 m of the
    expert's own deviation in every turn."""
    spec = EpisodeSpec("dev-nc-empty", "Town01", 10, 10)  # 268 m: left and right turns
    town = load_town("Town01")
    slack = (town.lane_width - VehicleParams().width) / 2 + 0.5
    worst, oracle = _max_deviation_and_result(OraclePolicy(), spec)
    _, expert = _max_deviation_and_result(ExpertPolicy(), spec)
    assert oracle.outcome == Outcome.SUCCESS, oracle.reason
    assert oracle.turn_deviation["left"] and oracle.turn_deviation["right"]
    assert worst <= slack, worst
    assert oracle.off_road_steps == 0
    # the footprint grazes the opposite lane at tight right-turn exits, the expert's too (12 steps here)
    assert oracle.opposite_lane_steps <= expert.opposite_lane_steps + 5
    for side in ("left", "right"):
        assert len(oracle.turn_deviation[side]) == len(expert.turn_deviation[side])
        for mine, theirs in zip(oracle.turn_deviation[side], expert.turn_deviation[side], strict=True):
            assert mine <= theirs + 0.2, (side, mine, theirs)


def test_the_old_controller_cuts_turns_the_oracle_catches_it() -> None:
    """The same waypoints through the first transplant of LBC (circle tangent to the heading,
    waypoint 3 for left turns) cut the left turn by well over a metre: the oracle test above
    would fail for it."""
    spec = EpisodeSpec("dev-nc-empty", "Town01", 10, 10)
    _, old = _max_deviation_and_result(OraclePolicy(LBC), spec)
    assert max(old.turn_deviation["left"]) > 1.5


def test_oracle_waypoints_follow_the_expert_plan() -> None:
    """At the start line the expert plans to accelerate (the spacings grow at first); at speed
    the first waypoint lies about a half-second's travel ahead."""
    run = EpisodeRun(EpisodeSpec("dev-nc-empty", "Town01", 10, 10))
    wp = oracle_waypoints(run.world)
    steps = np.diff(np.concatenate([np.zeros((1, 2)), wp]), axis=0)
    gaps = np.linalg.norm(steps, axis=1)
    assert gaps[0] < gaps[1] < gaps[2] and abs(wp[:, 1]).max() < 1.0


def test_expert_speed_plan_closed_forms() -> None:
    """The plan on a straight free road at the speed limit keeps the speed (s = v t); towards a
    standing obstacle it stops short of it; from rest it accelerates at IDM's 2 m/s^2."""
    cfg, vp = ExpertConfig(), VehicleParams()
    table = RouteTable(1, 400)
    n = 400
    table.xy[0, :n, 0] = np.arange(n)
    table.size[0] = n
    limit, times = 8.0, np.array([0.5, 1.0, 1.5, 2.0, 2.5])
    free = planned_distances(table, 0, limit, 1e18, 0.0, times, limit, vp, cfg)
    assert np.allclose(free, limit * times, atol=1e-9)
    start = planned_distances(table, 0, 0.0, 1e18, 0.0, np.array([0.1]), limit, vp, cfg)
    assert start[0] == pytest.approx(0.5 * cfg.accel * 0.1**2, rel=1e-6)
    stop = planned_distances(table, 0, limit, 12.0, 0.0, np.arange(1, 101) * 0.1, limit, vp, cfg)
    assert np.all(np.diff(stop) >= -1e-12) and stop[-1] < 12.0 and np.diff(stop)[-1] < 1e-3
    with pytest.raises(ValueError):
        planned_distances(table, 0, limit, 1e18, 0.0, np.array([0.55, 0.5]), limit, vp, cfg)


def test_learned_agent_batches_episodes_and_is_deterministic() -> None:
    specs = [EpisodeSpec("nc-regular", "Town02", r, 0) for r in (0, 1, 2)]
    agent = untrained_agent()
    batched = run_episodes(specs, agent, batch=3, max_seconds=3.0)
    single = [run_episode(s, agent, max_seconds=3.0) for s in specs]
    assert [r.to_json() for r in batched] == [r.to_json() for r in single]
    timed_out = [r for r in batched if r.outcome == Outcome.TIMEOUT]
    assert timed_out, [r.reason for r in batched]  # an untrained model reaches no goal in 3 s
    assert all(r.steps == 30 and r.sim_seconds == pytest.approx(3.0) for r in timed_out)


def test_learned_agent_sees_only_its_perception() -> None:
    """The BEV the agent renders holds the vehicles its LiDAR detected, and its visibility plane
    is not all ones in traffic."""
    agent = untrained_agent()
    run = EpisodeRun(EpisodeSpec("nc-dense", "Town02", 3, 0))
    state = agent.start(run.world, run.seed)
    for _ in range(5):
        run.step(agent.act([run.world], [state])[0])
    assert state.planes is not None and state.planes.shape == (8, 96, 96)
    assert 0 < state.planes[7].mean() < 1
    assert state.waypoints.shape == (5, 2)
    assert math.isfinite(float(state.waypoints.sum()))
