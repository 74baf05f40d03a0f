"""Fixtures of the tests of lbw.data.samples (tests/data/test_samples_*.py)."""

from __future__ import annotations

import pytest
from sample_builders import FakeCauses

import lbw.data.samples as samples_module


@pytest.fixture
def fake_causes(monkeypatch) -> FakeCauses:
    fake = FakeCauses()
    monkeypatch.setattr(samples_module, "label_causes", fake)
    return fake
