"""Episode rules and records: collisions end NoCrash episodes (not OB ones), each contact is
counted once with its circumstances, turn deviations are kept."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lbw.bench.episode import EpisodeResult, EpisodeRun, Outcome
from lbw.bench.suites import EpisodeSpec
from lbw.geometry import world_to_local

BRAKE = np.array([0.0, 0.0, 1.0])


def _into_the_vehicle_ahead(run: EpisodeRun) -> int:
    """Put the ego 3 m behind a background vehicle, nose to tail (4.5 m cars overlap); returns it."""
    w = run.world
    j = 1
    yaw = w.pose[j, 2]
    w.pose[0] = (*(w.pose[j, :2] - 3.0 * np.array([np.cos(yaw), np.sin(yaw)])), yaw)
    w.speed[0] = 4.0
    return j


@pytest.mark.parametrize("suite, ends", [("nc-regular", True), ("ob", False)])
def test_a_collision_ends_a_nocrash_episode_and_is_only_counted_in_ob(suite: str, ends: bool) -> None:
    run = EpisodeRun(EpisodeSpec(suite, "Town02", 0, 0))
    j = _into_the_vehicle_ahead(run)
    other = run.world.pose[j].copy()
    ego = run.world.pose[0].copy()
    done = run.step(BRAKE)
    assert done == ends
    result = run.result()
    assert result.collisions == {"collision_vehicle": 1}
    assert (result.outcome == Outcome.COLLISION) == ends
    (record,) = result.collision_events
    assert record["other_kind"] == "vehicle" and record["counterpart"] == j
    # the other car is about 3 m straight ahead of the ego (both moved a little in the step)
    x, y, dyaw = record["other_pose"]
    expected = world_to_local(other[None, :2], ego)[0]
    assert x == pytest.approx(expected[0], abs=0.6) and y == pytest.approx(expected[1], abs=0.3)
    assert abs(dyaw) < 0.1 and record["ego_speed"] == pytest.approx(run.world.speed[0], abs=1e-3)
    if ends:
        assert "hit vehicle" in result.reason and "ahead" in result.reason
        return
    for _ in range(10):  # OB: the contact goes on; it is still one collision
        run.step(BRAKE)
    assert run.result().collisions == {"collision_vehicle": 1}


def test_nocrash_time_out_follows_the_suite_rule() -> None:
    run = EpisodeRun(EpisodeSpec("nc-empty", "Town02", 0, 0))
    assert run.timeout == pytest.approx(run.route.length / (5 / 3.6) + 20.0)
    steps = 0
    while not run.step(BRAKE):  # standing still at the start: the time-out ends it
        steps += 1
    result = run.result()
    assert result.outcome == Outcome.TIMEOUT
    assert result.sim_seconds == pytest.approx(run.timeout, abs=0.11)


def test_episode_results_round_trip_with_their_records() -> None:
    run = EpisodeRun(EpisodeSpec("ob", "Town02", 0, 0))
    _into_the_vehicle_ahead(run)
    run.step(BRAKE)
    d = json.loads(json.dumps(run.result().to_json()))
    d["outcome"] = Outcome(d["outcome"])
    again = EpisodeResult(**d)
    assert again.collision_events == run.result().collision_events
    assert set(again.turn_deviation) == {"left", "right"}


def _near_the_goal(run: EpisodeRun, metres: float) -> None:
    """Put the ego on its route ``metres`` before the goal, at rest, heading along the route."""
    r = run.route
    along = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(r.xy, axis=0), axis=1))]
    i = int(np.searchsorted(along, along[-1] - metres))
    run.world.pose[0] = (*r.xy[i], r.yaw[i])
    run.world.speed[0] = 0.0
    run.world.routes.progress[0] = i  # the route's progress follows the car only a few points a step


@pytest.mark.parametrize("radius, reached", [(5.0, False), (20.0, True)])
def test_the_suites_success_radius_decides_when_the_goal_is_reached(monkeypatch, radius, reached) -> None:
    from dataclasses import replace

    from lbw.bench import suites

    monkeypatch.setitem(suites.SUITES, "nc-empty", replace(suites.SUITES["nc-empty"], success_radius=radius))
    run = EpisodeRun(EpisodeSpec("nc-empty", "Town02", 0, 0))
    _near_the_goal(run, 12.0)
    for _ in range(3):
        if run.step(BRAKE):
            break
    result = run.result()
    assert (result.outcome == Outcome.SUCCESS) == reached, result.reason
