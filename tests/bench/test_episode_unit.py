"""One benchmark episode, fast: the suite's rules, the tallies and the records of
:mod:`lbw.bench.episode` on hand-built routes and a scripted stand-in for the world.

The world is replaced by :class:`FakeWorld`: the test puts every agent where it wants and says
which events each step reports, so every expectation below is worked out by hand. One smoke test
drives the real world for two steps to keep the stand-in honest about the interface.
"""

from __future__ import annotations

import json
import math
import sys
import types
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from lbw.bench import episode, suites
from lbw.bench.episode import (
    CollisionRecord,
    EpisodeResult,
    EpisodeRun,
    Outcome,
    run_episode,
    run_episodes,
)
from lbw.bench.suites import EpisodeSpec, RouteSpec, Suite
from lbw.sim.planner import Route
from lbw.sim.world_types import DT, Event, EventType, Traffic, WorldConfig

BRAKE = np.array([0.0, 0.0, 1.0])
VEHICLE, PEDESTRIAN, STATIC = (
    EventType.COLLISION_VEHICLE,
    EventType.COLLISION_PEDESTRIAN,
    EventType.COLLISION_STATIC,
)
# a route heading 0.6435 rad everywhere (cos 0.8, sin 0.6) through points that zig-zag, so the
# lateral deviation -dx * 0.6 + dy * 0.8 from the interpolated point is easy to work out by hand
YAW = math.atan2(0.6, 0.8)


def make_route(xy, command=None, junction=None, yaw=None) -> Route:
    xy = np.asarray(xy, dtype=float)
    n = len(xy)
    return Route(
        lanes=[0],
        xy=xy,
        yaw=np.full(n, YAW) if yaw is None else np.asarray(yaw, dtype=float),
        curvature=np.zeros(n),
        lane=np.zeros(n, dtype=int),
        command=np.zeros(n, dtype=int) if command is None else np.asarray(command),
        stop_group=np.full(n, -1),
        yield_zone=np.full(n, -1),
        junction=np.zeros(n, dtype=bool) if junction is None else np.asarray(junction, dtype=bool),
    )


ZIGZAG = [(0.0, 0.0), (10.0, 10.0), (20.0, 30.0), (30.0, 60.0)]  # 4 points: 3 m long


class FakeWorld:
    """Stands in for :class:`lbw.sim.world.World`: agents where the test puts them, events as the
    test's script says (``{step: (move, events)}``, steps counted from 1)."""

    sim: Sim

    def __init__(self, config: WorldConfig, *, ego_route: Route, town) -> None:
        self.config, self.ego_route, self.town = config, ego_route, town
        n = len(ego_route)
        # the ego at the route's start; two other vehicles far away, moving
        self.pose = np.array([[*ego_route.xy[0], ego_route.yaw[0]], [50.0, -40.0, 1.0], [-30.0, 25.0, -2.0]])
        self.speed = np.array([0.0, 6.0, 3.0])
        # every agent has its own route; only row 0 is the ego's
        self.routes = SimpleNamespace(
            progress=np.array([0.0, 2.0, 1.0]),
            size=np.array([n, n + 5, n + 9]),
            xy=np.stack([ego_route.xy, ego_route.xy + 100.0, ego_route.xy - 100.0]),
            yaw=np.stack([ego_route.yaw, ego_route.yaw + 1.0, ego_route.yaw - 1.0]),
        )
        self.peds = SimpleNamespace(
            xy=np.array([[100.0, 100.0], [10.5, 7.1234]]), speed=np.array([0.7, 1.23456])
        )
        self.t = 0.0
        self.controls: list = []
        self.script = self.sim.scripts.get(config.seed, {})
        self.sim.worlds.append(self)

    def step(self, control):
        self.controls.append(control)
        self.t += DT  # as the world does: ten steps make 0.9999999999999999 s
        move, events = self.script.get(len(self.controls), (None, ()))
        if move is not None:
            move(self)
        return list(events)


class Sim:
    """What the stand-ins saw and what they should do."""

    def __init__(self) -> None:
        self.route = make_route(ZIGZAG)
        self.scripts: dict[int, dict] = {}  # by world seed (1000 * traffic seed + route)
        self.worlds: list[FakeWorld] = []
        self.loaded: list[str] = []  # towns
        self.route_sets: list[tuple] = []  # load_routes calls
        self.planned: list[tuple] = []  # route_for calls


@pytest.fixture
def sim(monkeypatch) -> Sim:
    s = Sim()
    towns: dict[str, SimpleNamespace] = {}

    def load_town(name):
        s.loaded.append(name)
        return towns.setdefault(name, SimpleNamespace(name=name))

    def load_routes(town, route_set):
        s.route_sets.append((town, route_set))
        return [RouteSpec(i, (float(i), 0.0, 0.0), (float(i), 100.0, 0.0)) for i in range(12)]

    def route_for(town, spec):
        s.planned.append((town, spec))
        return s.route

    world = type("World", (FakeWorld,), {"sim": s})
    monkeypatch.setattr(episode, "World", world)
    monkeypatch.setattr(episode, "load_town", load_town)
    monkeypatch.setattr(episode, "load_routes", load_routes)
    monkeypatch.setattr(episode, "route_for", route_for)
    # a NoCrash suite whose success radius is not the world's default one
    monkeypatch.setitem(
        suites.SUITES,
        "nc-unit",
        Suite("nc-unit", "nocrash", Traffic.EMPTY, True, 5 / 3.6, 20.0, "Town02", 12.5),
    )
    return s


def ev(kind: EventType, counterpart: int = -1, agent: int = 0) -> Event:
    return Event(kind, agent, counterpart)


def move_ego(x: float, y: float, yaw: float | None = None, speed: float | None = None):
    def move(w: FakeWorld) -> None:
        w.pose[0, :2] = (x, y)
        if yaw is not None:
            w.pose[0, 2] = yaw
        if speed is not None:
            w.speed[0] = speed

    return move


# -- setting up an episode ----------------------------------------------------------------------


def test_an_episode_builds_its_world_by_the_suites_rules(sim) -> None:
    run = EpisodeRun(EpisodeSpec("nc-unit", "Town02", 3, 2))
    assert sim.loaded == ["Town02"]
    assert sim.route_sets == [("Town02", "nocrash")]  # the suite's route set, the episode's town
    ((town, route_spec),) = sim.planned
    assert town.name == "Town02" and route_spec.index == 3  # route 3 of the set
    assert run.route is sim.route and run.suite.name == "nc-unit" and run.spec.route == 3
    assert run.seed == 2003  # 1000 x traffic seed + route
    (world,) = sim.worlds
    assert run.world is world and world.ego_route is sim.route and world.town is town
    # the world ends the episode at the goal by the suite's radius
    assert world.config == WorldConfig(town="Town02", traffic=Traffic.EMPTY, seed=2003, goal_radius=12.5)
    # NoCrash: 3 m at 5 km/h (2.16 s) + 20 s
    assert run.timeout == pytest.approx(22.16)
    assert run.reason == "time-out after 22 s" and run.outcome == Outcome.TIMEOUT and not run.done
    assert (run.steps, run.red, run.off_road, run.opposite, run.km) == (0, 0, 0, 0, 0.0)
    assert run.collisions == {} and run.contacts == [] and run.turns == {"left": [], "right": []}


def test_ob_times_out_by_its_own_rule_and_max_seconds_overrides_it(sim) -> None:
    ob = EpisodeRun(EpisodeSpec("ob", "Town02", 0, 0))
    assert sim.route_sets == [("Town02", "ob")]
    assert ob.timeout == pytest.approx(11.08)  # 3 m at 10 km/h (1.08 s) + 10 s
    assert ob.world.config.traffic == Traffic.REGULAR and ob.world.config.goal_radius == 5.0
    short = EpisodeRun(EpisodeSpec("ob", "Town02", 0, 0), max_seconds=7.0)
    assert short.timeout == 7.0 and short.reason == "time-out after 7 s"


@pytest.mark.parametrize(
    "max_seconds, done",
    [(0.0, True), (1e-9, True), (0.5, False)],  # 1e-9: within the tolerance of t = 0
)
def test_an_episode_with_no_time_is_over_before_its_first_step(sim, max_seconds, done) -> None:
    assert EpisodeRun(EpisodeSpec("nc-unit", "Town02", 0, 0), max_seconds=max_seconds).done is done


# -- the rules of a step ------------------------------------------------------------------------


def _two_steps(sim: Sim, seed: int = 0) -> None:
    """Step 1: the ego drives 5 m to (3, 4), runs two red lights, leaves the road (two reports
    of it), while other agents collide and reach goals. Step 2: it turns to face +y, hits vehicle
    #1 (3.3 m ahead, 1.6 m left) and a building, drives in the opposite lane and reaches its goal,
    all at once."""

    def into_vehicle(w: FakeWorld) -> None:
        move_ego(3.0, 4.0, math.pi / 2, 4.56789)(w)
        w.pose[1] = (1.4, 7.3, 0.0)
        w.speed[1] = 2.34567

    sim.scripts[seed] = {
        1: (
            move_ego(3.0, 4.0),
            [
                ev(EventType.RED_LIGHT),
                ev(EventType.RED_LIGHT),
                ev(EventType.OFF_ROAD),
                ev(EventType.OFF_ROAD),
                ev(VEHICLE, 2, agent=1),  # not the ego's
                ev(EventType.GOAL_REACHED, agent=2),
            ],
        ),
        2: (
            into_vehicle,
            [ev(VEHICLE, 1), ev(STATIC, 4), ev(EventType.OPPOSITE_LANE), ev(EventType.GOAL_REACHED)],
        ),
    }


def test_a_collision_ends_a_nocrash_episode_even_at_the_goal(sim) -> None:
    _two_steps(sim)
    run = EpisodeRun(EpisodeSpec("nc-unit", "Town02", 0, 0))
    assert run.step(BRAKE) is False
    assert (run.steps, run.red, run.off_road, run.opposite) == (1, 2, 1, 0)
    assert run.km == pytest.approx(0.005)  # 3-4-5
    assert run.collisions == {} and run.contacts == []
    assert run.step(BRAKE) is True
    assert run.outcome == Outcome.COLLISION
    # the first contact of the step names it; the lateral deviation from the route's start
    # (0, 0) at (3, 4) is -3 x 0.6 + 4 x 0.8 = +1.4 m
    assert run.reason == (
        "collision_vehicle with #1 at t=0.2 s: hit vehicle #1 at 4.6 m/s "
        "(3.3 m ahead, 1.6 m left, moving 2.3 m/s), +1.4 m off the route"
    )
    assert run.collisions == {"collision_vehicle": 1, "collision_static": 1}  # both counted
    assert [c.counterpart for c in run.contacts] == [1, 4]
    assert (run.steps, run.red, run.off_road, run.opposite) == (2, 2, 1, 1)
    assert run.km == pytest.approx(0.005)
    world = sim.worlds[0]
    assert len(world.controls) == 2 and all(c is BRAKE for c in world.controls)  # the ego's control


def test_ob_counts_collisions_and_reaches_the_goal(sim) -> None:
    _two_steps(sim)
    run = EpisodeRun(EpisodeSpec("ob", "Town02", 0, 0))
    assert run.step(None) is False
    assert run.step(None) is True
    assert run.outcome == Outcome.SUCCESS and run.reason == "goal reached at t=0.2 s"
    assert run.collisions == {"collision_vehicle": 1, "collision_static": 1}
    assert sim.worlds[0].controls == [None, None]  # None: the expert drives


def test_ob_goes_on_after_collisions_counting_every_contact(sim) -> None:
    sim.scripts[0] = {1: (None, [ev(VEHICLE, 1)]), 3: (None, [ev(VEHICLE, 2), ev(PEDESTRIAN, 1)])}
    run = EpisodeRun(EpisodeSpec("ob", "Town02", 0, 0))
    assert [run.step(BRAKE) for _ in range(4)] == [False] * 4
    assert run.outcome == Outcome.TIMEOUT and run.reason == "time-out after 11 s"
    assert run.collisions == {"collision_vehicle": 2, "collision_pedestrian": 1}
    assert [(c.type, c.counterpart) for c in run.contacts] == [
        ("collision_vehicle", 1),
        ("collision_vehicle", 2),
        ("collision_pedestrian", 1),
    ]


def test_events_of_other_kinds_do_not_count_as_red_lights_or_off_road(sim) -> None:
    sim.scripts[0] = {1: (None, [ev(EventType.OPPOSITE_LANE)]), 2: (None, [ev(EventType.RED_LIGHT)])}
    run = EpisodeRun(EpisodeSpec("nc-unit", "Town02", 0, 0))
    run.step(BRAKE)
    run.step(BRAKE)
    assert (run.red, run.off_road, run.opposite) == (1, 0, 1)


def test_the_time_out_ends_the_step_that_reaches_it(sim) -> None:
    # ten steps of 0.1 s add up to 0.9999999999999999 s: that is 1 s
    run = EpisodeRun(EpisodeSpec("nc-unit", "Town02", 0, 0), max_seconds=1.0)
    done = [run.step(BRAKE) for _ in range(10)]
    assert done == [False] * 9 + [True]
    assert run.outcome == Outcome.TIMEOUT and run.reason == "time-out after 1 s"
    # a step that lands exactly on the time-out ends the episode
    exact = EpisodeRun(EpisodeSpec("nc-unit", "Town02", 0, 0), max_seconds=0.1 + 1e-9)
    assert exact.step(BRAKE) is True
    later = EpisodeRun(EpisodeSpec("nc-unit", "Town02", 0, 0), max_seconds=0.5)
    assert later.step(BRAKE) is False


# -- lateral deviation and turns -----------------------------------------------------------------


@pytest.mark.parametrize(
    "progress, ego, expected",
    [
        (0.5, (4.0, 7.0), 2.2),  # halfway along the first segment: (5, 5); d = (-1, 2)
        (1.25, (14.5, 16.0), -0.4),  # a quarter along the second: (12.5, 15); d = (2, 1)
        (3.0, (30.0, 61.0), 0.8),  # the last point: (30, 60); d = (0, 1)
        (3.5, (30.0, 58.0), -1.6),  # past the end: still the last point; d = (0, -2)
    ],
)
def test_lateral_deviation_is_measured_from_the_interpolated_route_point(
    sim, progress, ego, expected
) -> None:
    run = EpisodeRun(EpisodeSpec("nc-unit", "Town02", 0, 0))
    run.world.routes.progress[0] = progress
    run.world.pose[0, :2] = ego
    assert run.lateral_deviation() == pytest.approx(expected)


def test_the_largest_deviation_of_each_turn_is_kept(sim) -> None:
    #       0  1  2  3  4  5  6  7  8  9   (1 left, 2 right, 3 straight)
    command = [0, 1, 1, 1, 0, 2, 2, 1, 3, 2]
    junction = [0, 0, 1, 1, 0, 1, 1, 1, 1, 1]
    sim.route = make_route([(float(i), 0.0) for i in range(10)], command, junction)
    run = EpisodeRun(EpisodeSpec("nc-unit", "Town02", 0, 0))
    for progress, deviation in [
        (0, 5.0),  # follow the lane: no turn
        (1, 4.0),  # a left command before the junction: not a turn yet
        (2, -0.4),  # a left turn begins
        (2.7, 0.25),
        (3, -0.91234),  # its largest deviation, kept to the millimetre
        (4, 3.0),  # out of the junction: the turn ends
        (5, 0.3),  # a right turn
        (6, 0.1),
        (7, 0.6),  # a left turn right after it: another turn
        (8, 2.0),  # straight through a junction: no turn
        (9, 0.7),  # a right turn at the route's end
        (9.8, 0.2),
        (12, 0.9),  # progress past the end counts as the last point
    ]:
        run.world.routes.progress[0] = progress
        run._track_turns(deviation)
    assert run.turns == {"left": [0.912, 0.6], "right": [0.3, 0.9]}


def test_a_step_tracks_the_turn_it_drives_through(sim) -> None:
    sim.route = make_route([(0.0, 0.0), (10.0, 0.0), (20.0, 0.0)], [1, 1, 1], [1, 1, 1], yaw=[0.0] * 3)
    sim.scripts[0] = {1: (move_ego(5.0, 0.3456), ()), 2: (move_ego(9.0, -0.25), ())}
    run = EpisodeRun(EpisodeSpec("nc-unit", "Town02", 0, 0))
    run.step(BRAKE)
    run.step(BRAKE)
    assert run.result().turn_deviation == {"left": [0.346], "right": []}


# -- collision records ---------------------------------------------------------------------------


@pytest.fixture
def contact_run(sim) -> EpisodeRun:
    run = EpisodeRun(EpisodeSpec("ob", "Town02", 0, 0))
    w = run.world
    w.t = 1.23456
    w.pose[0] = (10.0, 5.0, math.pi / 2)  # facing +y: x ahead = +y, y left = -x
    w.speed[0] = 4.56789
    w.pose[2] = (8.1234, 9.0, -3.0)
    w.speed[2] = 2.34567
    return run


def test_a_vehicle_contact_is_recorded_in_the_egos_frame(contact_run) -> None:
    record = contact_run._contact(ev(VEHICLE, 2), 0.98765)
    assert record == CollisionRecord(
        t=1.23,
        type="collision_vehicle",
        counterpart=2,
        other_kind="vehicle",
        other_speed=2.346,
        # 4 m ahead, 1.8766 m left; heading -3 - pi/2 wrapped: 1.7124 rad
        other_pose=[4.0, 1.877, 1.712],
        ego_speed=4.568,
        ego_lateral_deviation=0.988,
    )


def test_a_pedestrian_contact_is_recorded_in_the_egos_frame(contact_run) -> None:
    record = contact_run._contact(ev(PEDESTRIAN, 1), -0.5)
    # pedestrian #1 at (10.5, 7.1234): 2.1234 m ahead, 0.5 m right
    assert (record.other_kind, record.other_speed, record.other_pose) == (
        "pedestrian",
        1.235,
        [2.123, -0.5, 0.0],
    )
    assert (record.type, record.counterpart, record.ego_lateral_deviation) == (
        "collision_pedestrian",
        1,
        -0.5,
    )


def test_a_static_contact_has_no_speed_or_pose(contact_run) -> None:
    record = contact_run._contact(ev(STATIC, 7), 0.0)
    assert (record.other_kind, record.other_speed, record.other_pose) == ("static", None, None)
    assert record.describe() == "hit a static object #7 at 4.6 m/s, +0.0 m off the route"


@pytest.mark.parametrize(
    "kind, pose, text",
    [
        ("vehicle", [0.5, 0.0, 0.1], "hit vehicle #3 at 4.3 m/s (0.5 m ahead, 0.0 m right, moving 2.0 m/s)"),
        ("vehicle", [0.0, 0.5, 0.1], "hit vehicle #3 at 4.3 m/s (0.0 m behind, 0.5 m left, moving 2.0 m/s)"),
        (
            "pedestrian",
            [-2.0, -1.5, 0.0],
            "hit pedestrian #3 at 4.3 m/s (2.0 m behind, 1.5 m right, moving 2.0 m/s)",
        ),
    ],
)
def test_a_contact_describes_where_the_other_was(kind, pose, text) -> None:
    record = CollisionRecord(1.0, "x", 3, kind, 2.0, pose, 4.31, -0.34)
    assert record.describe() == text + ", -0.3 m off the route"


# -- the result ------------------------------------------------------------------------------------


def test_the_result_records_the_episode(sim) -> None:
    _two_steps(sim, seed=2003)
    run = EpisodeRun(EpisodeSpec("nc-unit", "Town02", 3, 2))
    run.step(BRAKE)
    run.step(BRAKE)
    run.world.routes.progress[0] = 1.5
    result = run.result()
    vehicle = {
        "t": 0.2,
        "type": "collision_vehicle",
        "counterpart": 1,
        "other_kind": "vehicle",
        "other_speed": 2.346,
        "other_pose": [3.3, 1.6, -1.571],
        "ego_speed": 4.568,
        "ego_lateral_deviation": 1.4,
    }
    static = {**vehicle, "type": "collision_static", "counterpart": 4, "other_kind": "static"}
    static.update(other_speed=None, other_pose=None)
    assert result == EpisodeResult(
        episode="nc-unit-Town02-r03-s2",
        suite="nc-unit",
        town="Town02",
        route=3,
        traffic_seed=2,
        outcome=Outcome.COLLISION,
        reason=run.reason,
        steps=2,
        sim_seconds=0.2,
        route_length=3.0,
        route_completion=0.5,  # 1.5 of 3 segments
        km_driven=0.005,
        collisions={"collision_vehicle": 1, "collision_static": 1},
        red_lights=2,
        off_road_steps=1,
        opposite_lane_steps=1,
        collision_events=[vehicle, static],
        turn_deviation={"left": [], "right": []},
    )
    assert type(result.collisions) is dict


@pytest.mark.parametrize(
    "points, progress, completion",
    [(4, -1.0, 0.0), (4, 1.5, 0.5), (4, 7.0, 1.0), (2, 1.0, 1.0), (2, 0.25, 0.25), (1, 0.0, 0.0)],
)
def test_route_completion_is_progress_over_the_routes_segments(sim, points, progress, completion) -> None:
    sim.route = make_route(ZIGZAG[:points])
    run = EpisodeRun(EpisodeSpec("nc-unit", "Town02", 0, 0))
    run.world.routes.progress[0] = progress
    assert run.result().route_completion == completion


def test_a_result_round_trips_through_json(sim) -> None:
    _two_steps(sim)
    run = EpisodeRun(EpisodeSpec("nc-unit", "Town02", 0, 0))
    run.step(BRAKE)
    run.step(BRAKE)
    result = run.result()
    d = result.to_json()
    assert type(d["outcome"]) is str and d["outcome"] == "collision"
    assert set(d) == set(result.__dataclass_fields__)
    again = json.loads(json.dumps(d))
    again["outcome"] = Outcome(again["outcome"])
    assert EpisodeResult(**again) == result


# -- running episodes ----------------------------------------------------------------------------


class NoBevPolicy:
    """Acts on every world at once; its control names the world and the call. It has no BEV
    (the expert and the oracle have none)."""

    def __init__(self) -> None:
        self.starts: list[tuple[int, int]] = []  # (world seed, policy seed)
        self.acts: list[list[int]] = []  # world seeds of each call

    def start(self, world, seed):
        self.starts.append((world.config.seed, seed))
        return {"world": world.config.seed}

    def act(self, worlds, states):
        if len(self.acts) > 200:
            raise RuntimeError("the episodes never end")
        assert [s["world"] for s in states] == [w.config.seed for w in worlds]
        self.acts.append([w.config.seed for w in worlds])
        return [np.array([w.config.seed, len(self.acts), 0.0]) for w in worlds]


class FakePolicy(NoBevPolicy):
    bev = "the policy's BEV config"


class ShortPolicy(FakePolicy):
    """Forgets the last world's control."""

    def act(self, worlds, states):
        return super().act(worlds, states)[:-1]


def _goal_at(sim: Sim, steps: dict[int, int]) -> None:
    """Episode of world seed s reaches its goal at step steps[s]."""
    for seed, n in steps.items():
        sim.scripts[seed] = {n: (None, [ev(EventType.GOAL_REACHED)])}


def test_episodes_run_in_batches_and_come_back_in_order(sim) -> None:
    _goal_at(sim, {0: 3, 1: 1, 2: 2})
    policy = FakePolicy()
    specs = [EpisodeSpec("nc-unit", "Town02", r, 0) for r in range(3)]
    finished: list[str] = []
    results = run_episodes(specs, policy, batch=2, seed=5, on_result=lambda r: finished.append(r.episode))
    assert [r.episode for r in results] == [s.id for s in specs]
    assert [r.steps for r in results] == [3, 1, 2] and all(r.outcome == Outcome.SUCCESS for r in results)
    assert finished == [specs[1].id, specs[0].id, specs[2].id]  # as they end
    # two at a time, in order; the third takes the place of the first to end
    assert policy.acts == [[0, 1], [0, 2], [0, 2]]
    assert policy.starts == [(0, 5_000_000), (1, 5_000_001), (2, 5_000_002)]  # + 1e6 x seed
    for world in sim.worlds:  # each world got its own control of each call
        assert [c[0] for c in world.controls] == [world.config.seed] * len(world.controls)
    assert [c[1] for c in sim.worlds[2].controls] == [2, 3]


def test_episodes_default_to_batches_of_eight_and_seed_zero(sim) -> None:
    _goal_at(sim, {r: 1 for r in range(9)})
    policy = FakePolicy()
    results = run_episodes([EpisodeSpec("nc-unit", "Town02", r, 0) for r in range(9)], policy)
    assert [len(a) for a in policy.acts] == [8, 1] and len(results) == 9
    assert [s for s, _ in policy.starts] == [p for _, p in policy.starts]  # no offset


def test_an_episode_over_before_it_starts_is_not_stepped(sim) -> None:
    policy = FakePolicy()
    (result,) = run_episodes([EpisodeSpec("nc-unit", "Town02", 0, 0)], policy, max_seconds=0.0)
    assert result.steps == 0 and result.outcome == Outcome.TIMEOUT and sim.worlds[0].controls == []
    assert result.recording is None


def test_the_expert_drives_when_no_policy_is_given(sim, monkeypatch) -> None:
    experts: list[FakePolicy] = []
    monkeypatch.setattr(episode, "ExpertPolicy", lambda: experts.append(FakePolicy()) or experts[-1])
    _goal_at(sim, {0: 2})
    (result,) = run_episodes([EpisodeSpec("nc-unit", "Town02", 0, 0)])
    assert len(experts) == 1 and len(experts[0].acts) == 2 and result.steps == 2
    mine = FakePolicy()
    run_episodes([EpisodeSpec("nc-unit", "Town02", 0, 0)], mine)
    assert len(experts) == 1 and len(mine.acts) == 2  # a given policy is the one that drives


class FakeRecorder:
    made: list[FakeRecorder] = []

    def __init__(self, path, episode_id, world, route_xy, bev) -> None:
        self.args = (path, episode_id, world, route_xy, bev)
        self.steps: list[tuple] = []
        self.closed: list[tuple] = []
        FakeRecorder.made.append(self)

    def log_step(self, world, state, control) -> None:
        self.steps.append((world, state, control))

    def close(self, world, text):
        self.closed.append((world, text))
        return self.args[0]


@pytest.fixture
def recorder(monkeypatch):
    module = types.ModuleType("lbw.record.episode")
    module.EpisodeRecorder = FakeRecorder  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "lbw.record.episode", module)
    FakeRecorder.made = []
    return FakeRecorder.made


def test_recorded_episodes_log_every_step_and_name_the_file(sim, recorder, tmp_path) -> None:
    _goal_at(sim, {0: 2})
    specs = [EpisodeSpec("nc-unit", "Town02", 0, 0), EpisodeSpec("nc-unit", "Town02", 1, 0)]
    policy = FakePolicy()
    results = run_episodes(specs, policy, record_dir=str(tmp_path), max_seconds=0.3)
    first, second = recorder
    assert first.args[0] == tmp_path / "nc-unit-Town02-r00-s0.rrd" and first.args[1] == specs[0].id
    assert first.args[2] is sim.worlds[0] and np.array_equal(first.args[3], sim.route.xy)
    assert first.args[4] == "the policy's BEV config"
    # before each step: the world, the policy's state and the control it steps with
    assert [(w, s, c[1]) for w, s, c in first.steps] == [(sim.worlds[0], {"world": 0}, k) for k in (1, 2)]
    assert first.closed == [(sim.worlds[0], "success: goal reached at t=0.2 s")]
    assert len(second.steps) == 3 and second.closed[0][1] == "timeout: time-out after 0 s"
    assert [r.recording for r in results] == [str(tmp_path / f"{s.id}.rrd") for s in specs]


def test_a_policy_without_a_bev_records_without_one(sim, recorder, tmp_path) -> None:
    run_episodes(
        [EpisodeSpec("nc-unit", "Town02", 0, 0)], NoBevPolicy(), record_dir=tmp_path, max_seconds=0.0
    )
    assert recorder[0].args[4] is None and recorder[0].steps == []  # over before its first step


def test_without_a_record_dir_nothing_is_recorded(sim, recorder) -> None:
    _goal_at(sim, {0: 1})
    (result,) = run_episodes([EpisodeSpec("nc-unit", "Town02", 0, 0)], FakePolicy())
    assert recorder == [] and result.recording is None


def test_a_policy_must_give_every_episode_a_control(sim) -> None:
    with pytest.raises(ValueError, match="zip"):
        run_episodes([EpisodeSpec("nc-unit", "Town02", r, 0) for r in range(2)], ShortPolicy())


def test_run_episode_drives_one_episode(sim) -> None:
    policy = FakePolicy()
    result = run_episode(EpisodeSpec("nc-unit", "Town02", 4, 0), policy, max_seconds=0.3)
    assert result.episode == "nc-unit-Town02-r04-s0" and result.steps == 3 and len(policy.acts) == 3


# -- the real world --------------------------------------------------------------------------------


def test_the_real_world_plays_the_same_part(monkeypatch) -> None:
    """Two steps of a real NoCrash episode: the stand-in's interface is the world's."""
    monkeypatch.setitem(suites.SUITES, "nc-empty", replace(suites.SUITES["nc-empty"], success_radius=7.5))
    run = EpisodeRun(EpisodeSpec("nc-empty", "Town02", 0, 0), max_seconds=0.2)
    assert run.world.config.goal_radius == 7.5 and run.world.config.seed == 0
    assert [run.step(BRAKE), run.step(BRAKE)] == [False, True]
    result = run.result()
    assert (result.outcome, result.reason, result.steps) == (Outcome.TIMEOUT, "time-out after 0 s", 2)
    assert result.sim_seconds == pytest.approx(0.2) and result.collisions == {}
    assert result.route_length == run.route.length > 100 and 0.0 <= result.route_completion < 0.01
    assert abs(run.lateral_deviation()) < 0.5  # at the start, on the route
