"""Artifact keys: the content hashes that name runs/ folders."""

from __future__ import annotations

from dataclasses import dataclass

from lbw.artifacts import config_hash
from lbw.bench.runner import BenchConfig
from lbw.data.collect import CollectConfig
from lbw.data.drive import DriveConfig
from lbw.train.bc import TrainConfig


def test_keys_of_existing_configs_do_not_move() -> None:
    """Every stored dataset and model is found by these keys: a change here orphans runs/ (bump
    lbw.code_versions.CODE_VERSIONS instead when a config's meaning changes)."""
    # dataset code 5 (the compiled LiDAR) moved these on purpose
    assert CollectConfig().key() == "7fb7209ca8427fb1"
    assert CollectConfig(drive=DriveConfig(minutes=60.0)).key() == "663e7fae12e04aaf"
    assert config_hash(TrainConfig()) == "84b7e0dc1d961ec4"


def test_an_int_given_for_a_float_field_names_the_same_config() -> None:
    assert (
        CollectConfig(drive=DriveConfig(minutes=60)).key()
        == CollectConfig(drive=DriveConfig(minutes=60.0)).key()
    )
    assert config_hash(TrainConfig(lr=1)) == config_hash(TrainConfig(lr=1.0))
    expert = {"model": "expert", "suite": "nc-empty"}
    assert BenchConfig(**expert, max_seconds=4).key() == BenchConfig(**expert, max_seconds=4.0).key()

    @dataclass(frozen=True)
    class Mixed:
        count: int = 3
        scale: float | None = None
        flag: bool = True

    assert config_hash(Mixed(scale=2)) == config_hash(Mixed(scale=2.0))
    assert config_hash(Mixed(count=3)) != config_hash(Mixed(count=4))
    assert config_hash(Mixed(flag=True)) != config_hash(Mixed(flag=False))
