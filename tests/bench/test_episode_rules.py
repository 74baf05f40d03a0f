"""One benchmark episode, fast: how it is set up by the suite's rules, and the rules of a step
(collisions, goals, red lights, off-road, the time-out), on hand-built routes and the scripted
stand-in world of tests/bench/episode_fakes.py."""

from __future__ import annotations

import pytest
from episode_fakes import BRAKE, PEDESTRIAN, VEHICLE, _two_steps, ev

from lbw.bench.episode import EpisodeRun, Outcome
from lbw.bench.suites import EpisodeSpec
from lbw.sim.world_types import EventType, Traffic, WorldConfig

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
