"""Behaviour cloning, fast: the config's rules and the model config each variant gets."""

from __future__ import annotations

import math

import pytest
from bc_fakes import BEV

from lbw.bev.render import BevConfig
from lbw.model.waypoint_net import ModelConfig
from lbw.train.bc import TrainConfig, Variant, WatchedLoss

pytestmark = pytest.mark.usefixtures("one_thread")


# -- the config ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kw, message",
    [
        (dict(refurbish=-0.01), "refurbish beta must be in [0, 1], got -0.01"),
        (dict(refurbish=1.01), "refurbish beta must be in [0, 1], got 1.01"),
        (
            dict(variant=Variant.EGO, refurbish=0.5),
            "refurbishment relabels LbW samples; the ego variant has none",
        ),
        (dict(wp_noise=-0.1), "wp_noise must be >= 0 m, got -0.1"),
        (dict(keep_stopped=0.0), "keep_stopped must be in (0, 1], got 0.0"),
        (dict(keep_stopped=1.5), "keep_stopped must be in (0, 1], got 1.5"),
        (dict(epochs=0), "epochs must be >= 1, got 0"),
        (dict(speed_input=True, speed_loss=-1.0), "speed_loss must be >= 0, got -1.0"),
        (dict(speed_input=True, speed_loss=math.inf), "speed_loss must be >= 0, got inf"),
        (dict(speed_input=True, speed_loss=math.nan), "speed_loss must be >= 0, got nan"),
        (dict(speed_input=True, speed_dropout=1.0), "speed_dropout must be in [0, 1), got 1.0"),
        (dict(speed_input=True, speed_dropout=-0.1), "speed_dropout must be in [0, 1), got -0.1"),
        (dict(speed_loss=0.5), "speed_loss and speed_dropout act on the speed input: set speed_input too"),
        (dict(speed_dropout=0.5), "speed_loss and speed_dropout act on the speed input: set speed_input too"),
        (dict(threads=0), "threads must be >= 1, got 0"),
    ],
)
def test_a_config_that_breaks_a_rule_says_which(kw, message) -> None:
    with pytest.raises(ValueError) as err:
        TrainConfig(**kw)
    assert str(err.value) == message


@pytest.mark.parametrize(
    "kw",
    [
        {},
        dict(init="abc"),
        dict(refurbish=0.0),
        dict(refurbish=0.5),
        dict(refurbish=1.0),
        dict(variant=Variant.EGO),
        dict(wp_noise=0.0),
        dict(wp_noise=0.5),
        dict(keep_stopped=1.0),
        dict(keep_stopped=0.5),
        dict(epochs=1),
        dict(speed_input=True, speed_loss=0.0),
        dict(speed_input=True, speed_loss=0.5, speed_dropout=0.99),
        dict(speed_input=True, speed_dropout=0.5),
    ],
)
def test_configs_within_the_rules_are_accepted(kw) -> None:
    assert TrainConfig(**kw) == TrainConfig(**kw)


def test_the_model_config_follows_the_variant_and_the_speed_options() -> None:
    bev = BevConfig(**BEV)
    grid = dict(bev_size=16, bev_resolution=0.5, bev_behind=2.0)
    assert TrainConfig(variant=Variant.EGO).model_config(bev) == ModelConfig(**grid)
    assert TrainConfig(variant=Variant.LBW_EARLY).model_config(bev) == ModelConfig(fusion="early", **grid)
    assert TrainConfig(variant=Variant.LBW_LATE, speed_input=True, speed_loss=0.5).model_config(
        bev
    ) == ModelConfig(fusion="late", speed_input=True, speed_head=True, **grid)
    assert TrainConfig(speed_input=True).model_config(bev) == ModelConfig(speed_input=True, **grid)


def test_the_ego_stage_keeps_everything_but_what_makes_it_lbw() -> None:
    cfg = TrainConfig(
        variant=Variant.LBW_LATE,
        seed=7,
        epochs=3,
        batch_size=16,
        lr=0.01,
        refurbish=0.5,
        wp_noise=0.3,
        watched_loss=WatchedLoss.MIN_OVER_COMMANDS,
        keep_stopped=0.4,
    )
    assert cfg.ego_stage() == TrainConfig(
        variant=Variant.EGO, seed=7, epochs=3, batch_size=16, lr=0.01, keep_stopped=0.4
    )
