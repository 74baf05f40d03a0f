"""A learned agent with an untrained network (seeded): for the tests of the agent's loop and
perception, which need a real checkpoint but no training (tests/control/, tests/perception/)."""

from __future__ import annotations

import torch

from lbw.bev.render import BevConfig
from lbw.control.agent import LearnedAgent
from lbw.model.checkpoint import Checkpoint
from lbw.model.waypoint_net import ModelConfig, WaypointNet


def untrained_agent() -> LearnedAgent:
    torch.manual_seed(0)
    bev = BevConfig()
    model = WaypointNet(ModelConfig.for_bev(bev)).eval()
    return LearnedAgent(Checkpoint(model, model.config, bev, {"variant": "test"}))
