"""One ego-perception path (lbw.perception.ego): the collection records how the ego perceived, the
model's checkpoint carries it, and the learned agent perceives with it."""

from __future__ import annotations

import numpy as np

from lbw.bench.episode import EpisodeRun
from lbw.bench.suites import EpisodeSpec
from lbw.bev.render import NUM_PLANES, BevRenderer
from lbw.control.agent import LearnedAgent
from lbw.data.collect import CollectConfig, collect
from lbw.data.drive import DriveConfig
from lbw.data.store import read_dataset
from lbw.model.checkpoint import load_checkpoint
from lbw.perception.ego import EgoPerception, perceive, scene
from lbw.perception.lidar import LidarConfig
from lbw.sim.world_types import Traffic
from lbw.train.bc import TrainConfig, Variant, train


def test_the_agent_perceives_as_its_training_data_was_perceived() -> None:
    coarse = LidarConfig(rays=90)
    drive = DriveConfig(town="Town01", minutes=0.1, seed=5, traffic=Traffic.REGULAR, lidar=coarse)
    data = read_dataset(collect(CollectConfig(drive=drive)).path)
    assert data.log.lidar_ranges.shape[1] == 90  # the drive perceived with it
    model = train(TrainConfig(variant=Variant.EGO, sample_budget=32), data)
    ckpt = load_checkpoint(model.checkpoint)
    assert EgoPerception.from_dict(ckpt.extra["perception"]) == EgoPerception(lidar=coarse)
    agent = LearnedAgent(ckpt)
    assert agent.perception == EgoPerception(lidar=coarse)

    # the planes the agent renders are those of a 90-ray perception, not of the default 360 rays
    run = EpisodeRun(EpisodeSpec("nc-dense", "Town02", 3, 0))
    state = agent.start(run.world, run.seed)
    planes = np.zeros((NUM_PLANES, agent.bev.size, agent.bev.size), np.uint8)
    agent.observe(run.world, state, planes)

    def rendered(cfg: EgoPerception) -> np.ndarray:
        out = np.zeros_like(planes)
        seen = perceive(run.world, agent.start(run.world, run.seed).rng, cfg)
        BevRenderer(run.world.town, agent.bev).render(run.world.pose[0], scene(seen, cfg), out)
        return out

    assert np.array_equal(planes, rendered(EgoPerception(lidar=coarse)))
    assert not np.array_equal(planes, rendered(EgoPerception()))


def test_a_checkpoint_without_a_perception_record_perceives_by_default() -> None:
    from untrained import untrained_agent

    assert untrained_agent().perception == EgoPerception()
