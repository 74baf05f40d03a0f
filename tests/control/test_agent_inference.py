"""The learned agent's inference chunks: a short last chunk is padded only to a batch size that
computes every row exactly as a full chunk does (lbw.control.agent, docs/policy.md)."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn
from untrained import untrained_agent

from lbw.control.agent import batch_invariant_sizes


class _BatchTagged(nn.Module):
    """Appends a channel holding the batch size, as a kernel whose algorithm changes with the
    batch would leave a trace in its output; :class:`_Untagged` drops it again, so the waypoints
    are exactly the same in every batch size and only a layer-by-layer comparison sees it."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.cat([x, torch.full_like(x[:, :1], float(len(x)))], 1)


class _Untagged(nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x[:, :-1]


def test_every_row_matches_a_full_chunk_whatever_the_rows_beside_it() -> None:
    agent = untrained_agent()
    rng = np.random.default_rng(0)
    planes = (rng.random((11, 8, 96, 96)) < 0.2).astype(np.uint8)
    speed = (rng.random(11) * 8).astype(np.float32)
    command = rng.integers(0, 4, 11)
    together = agent.predict(planes, speed, command)
    assert together.shape == (11, 5, 2)
    for k in range(11):  # each alone: a chunk of one row, padded to what the probe allows
        alone = agent.predict(planes[k : k + 1], speed[k : k + 1], command[k : k + 1])
        np.testing.assert_array_equal(alone[0], together[k])
    assert all(1 <= s < 8 for s in agent._sizes[torch.get_num_threads()])


def test_a_layer_that_depends_on_the_batch_rules_out_every_smaller_chunk() -> None:
    """Even where the waypoints come out the same: a soft-argmax can round a difference away."""
    agent = untrained_agent()
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        hw = (agent.bev.size, agent.bev.size)
        agent.model.decoder.extend([_BatchTagged(), _Untagged()])
        assert batch_invariant_sizes(agent.model, 8, hw) == ()
    finally:
        torch.set_num_threads(previous)
    rows = agent.predict(np.zeros((1, 8, 96, 96), np.uint8), np.zeros(1, np.float32), np.zeros(1, np.int64))
    full = agent.predict(np.zeros((8, 8, 96, 96), np.uint8), np.zeros(8, np.float32), np.zeros(8, np.int64))
    np.testing.assert_array_equal(rows[0], full[0])  # padded to a full chunk
