"""Benchmark episodes run in batches, fast: the policies' calls, the seeds, the recordings, with
stand-in policies and recorder on the scripted world of tests/bench/episode_fakes.py. One smoke
test drives the real world for two steps to keep the stand-in honest about the interface."""

from __future__ import annotations

import sys
import types
from dataclasses import replace

import numpy as np
import pytest
from episode_fakes import BRAKE, Sim, ev

from lbw.bench import episode, suites
from lbw.bench.episode import EpisodeRun, Outcome, run_episode, run_episodes
from lbw.bench.suites import EpisodeSpec
from lbw.sim.world_types import EventType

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

    def __init__(self, path, episode_id, world, route_xy, bev, seed) -> None:
        self.args = (path, episode_id, world, route_xy, bev, seed)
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
    assert first.args[5] == 1000 * specs[0].traffic_seed + specs[0].route  # the episode's own seed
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
