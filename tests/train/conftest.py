"""Fixtures of the fast behaviour-cloning tests (tests/train/test_bc_*.py)."""

from __future__ import annotations

import pytest
import torch
from bc_fakes import FakeBevDataset

from lbw.train import bc


@pytest.fixture(scope="module")
def one_thread():
    """Tiny networks run fastest on one thread, and a process that never started torch's thread
    pool can be forked safely (mutmut forks one per mutant). The test_bc_*.py modules use it
    (``pytestmark``); training itself runs on its config's threads (1 unless set)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture
def fake_data(monkeypatch, tmp_path):
    monkeypatch.setenv("LBW_RUNS_DIR", str(tmp_path / "runs"))
    FakeBevDataset.made = []
    monkeypatch.setattr(bc, "BevDataset", FakeBevDataset)
    monkeypatch.setattr(bc, "code_version", lambda: {"commit": "unit"})
    return FakeBevDataset.made


@pytest.fixture
def devices(monkeypatch) -> list:
    """The device every batch is moved to."""
    seen: list = []
    to = bc._to

    def spy(batch, device):
        seen.append(device)
        return to(batch, device)

    monkeypatch.setattr(bc, "_to", spy)
    return seen
