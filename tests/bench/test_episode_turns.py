"""One benchmark episode, fast: the lateral deviation from the interpolated route point and the
largest deviation kept of each turn, on hand-built zig-zag routes (tests/bench/episode_fakes.py)."""

from __future__ import annotations

import pytest
from episode_fakes import BRAKE, make_route, move_ego

from lbw.bench.episode import EpisodeRun
from lbw.bench.suites import EpisodeSpec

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
