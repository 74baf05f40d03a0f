"""One benchmark episode, fast: the records of its collisions (in the ego's frame) and its result
(route completion, the JSON round trip), on the scripted stand-in world of
tests/bench/episode_fakes.py."""

from __future__ import annotations

import json
import math

import pytest
from episode_fakes import BRAKE, PEDESTRIAN, STATIC, VEHICLE, ZIGZAG, _two_steps, ev, make_route

from lbw.bench.episode import CollisionRecord, EpisodeResult, EpisodeRun, Outcome
from lbw.bench.suites import EpisodeSpec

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
