"""What an ablation is (docs/design.md section 4): the :class:`AblationSpec` a user writes (variants x
budgets x seeds x refurbishment x waypoint noise x suites, the training options of every model,
the data seed), its validation, and the presets. :mod:`lbw.pipeline` expands a spec into steps.
"""

from __future__ import annotations

from dataclasses import fields, replace
from typing import Annotated, Any, TypeVar

from pydantic import BaseModel, ConfigDict, Field, JsonValue, TypeAdapter, ValidationError, field_validator

from lbw.artifacts import config_dict
from lbw.bench.suites import SUITES
from lbw.control.pid import ControllerConfig
from lbw.sim.town_spec import TownFileError, available_towns, town_path
from lbw.sim.world_types import Traffic
from lbw.train.bc import TrainConfig, Variant

DATA_SEED = 0  # one dataset per budget; the training seed varies, the data does not (docs/protocol.md)
# the ranges every numeric field of a spec must lie in (the schema shows them; a spec outside is
# refused at submission, never in a job)
SEED_MAX = 2**31 - 1
MIN_MINUTES, MAX_MINUTES = 0.05, 1440.0  # a collection: 3 simulated seconds .. a day
MAX_EPISODES = 10_000
MAX_SAMPLES = 100_000_000
MAX_WP_NOISE = 10.0  # [m]
Seed = Annotated[int, Field(ge=0, le=SEED_MAX)]
Minutes = Annotated[float, Field(ge=MIN_MINUTES, le=MAX_MINUTES, allow_inf_nan=False)]
Noise = Annotated[float, Field(ge=0.0, le=MAX_WP_NOISE, allow_inf_nan=False)]
Beta = Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]
SuiteName = Annotated[
    str, Field(json_schema_extra={"enum": list[JsonValue](SUITES)})
]  # checked by _known_suites
TOWN02_SUITES = ("nc-regular", "nc-dense", "ob")
TOWN03_SUITES = ("t3-nc-regular", "t3-nc-dense", "t3-ob")
__all__ = [
    "DATA_SEED",
    "PRESETS",
    "TOWN02_SUITES",
    "TOWN03_SUITES",
    "TRAIN_OVERRIDES",
    "AblationSpec",
    "NoiseStudy",
    "apply_train_overrides",
    "controller_config",
    "preset",
]


TRAIN_OVERRIDES = frozenset(f.name for f in fields(TrainConfig)) - {
    "variant", "seed", "refurbish", "wp_noise", "sample_budget", "init",
}  # fmt: skip
"""The TrainConfig fields an ablation may set for all its models (``AblationSpec.train``)."""


def _problems(exc: ValidationError) -> str:
    return "; ".join(
        ": ".join(
            [*([".".join(map(str, e["loc"]))] if e["loc"] else []), e["msg"].removeprefix("Value error, ")]
        )
        for e in exc.errors()
    )


C = TypeVar("C")


def with_overrides(base: C, overrides: dict[str, Any], what: str) -> C:
    """The dataclass ``base`` with the fields of ``overrides`` (JSON values: enums by value, nested
    configs as objects), validated as the dataclass validates itself; the other fields stay
    exactly as they are. A ``ValueError`` names the problem (``what``: "controller", ...)."""
    if not overrides:
        return base
    unknown = sorted(set(overrides) - {f.name for f in fields(base)})  # type: ignore[arg-type]
    if unknown:
        raise ValueError(f"unknown {what} field(s) {', '.join(unknown)}")
    try:
        checked = TypeAdapter(type(base)).validate_python({**config_dict(base), **overrides})
    except ValidationError as exc:
        raise ValueError(_problems(exc)) from None
    return replace(base, **{name: getattr(checked, name) for name in overrides})  # type: ignore[type-var]


def apply_train_overrides(cfg: TrainConfig, overrides: dict[str, Any]) -> TrainConfig:
    """``cfg`` with the training options of ``overrides`` (:func:`with_overrides`)."""
    return with_overrides(cfg, overrides, "training")


def controller_config(overrides: dict[str, Any]) -> ControllerConfig:
    """The waypoint controller with the settings of ``overrides`` (:func:`with_overrides`)."""
    return with_overrides(ControllerConfig(), overrides, "controller")


class NoiseStudy(BaseModel):
    """The paper's Table 3: one variant and budget under waypoint noise, with and without
    refurbishment."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    variant: Variant = Variant.LBW_LATE
    budget: Minutes = Field(default=60.0, description="minutes")
    wp_noise: Noise = Field(default=1.0, description="[m]")
    refurbish: Beta = Field(default=0.5, description="beta")

    @field_validator("variant")
    @classmethod
    def _refurbishable(cls, v: Variant) -> Variant:
        if v == Variant.EGO:
            raise ValueError("the noise study refurbishes LbW labels; the ego variant has none")
        return v


class AblationSpec(BaseModel):
    """Variants x budgets x seeds x (refurbish x wp_noise) x suites. Rows with refurbishment or
    waypoint noise make the paper's Table 3; the plain rows Table 1."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    variants: list[Variant] = Field(min_length=1, max_length=len(Variant))
    budgets: list[Minutes] = Field(
        min_length=1, max_length=12, description="minutes of ego driving in the training town"
    )
    seeds: list[Seed] = Field(default=[0], min_length=1, max_length=32, description="training seeds")
    suites: list[SuiteName] = Field(default=list(TOWN02_SUITES), min_length=1, max_length=len(SUITES))
    episodes: int | None = Field(
        default=None, ge=1, le=MAX_EPISODES, description="first N episodes of each suite"
    )
    refurbish: list[Beta | None] = Field(
        default=[None], min_length=1, max_length=11, description="betas; null = off"
    )
    wp_noise: list[Noise] = Field(
        default=[0.0], min_length=1, max_length=11, description="[m] noise on LbW labels"
    )
    sample_budget: int | None = Field(
        default=None, ge=1, le=MAX_SAMPLES, description="training samples per model"
    )
    town: str = Field(
        default="Town01",
        description="an installed town (the CLI also takes a town file)",
        json_schema_extra={"enum": list[JsonValue](available_towns())},
    )
    traffic: Traffic = Traffic.DENSE
    validate_models: bool = Field(
        default=True, description="measure val_l1 on the held-out Town01 collection"
    )
    expert: bool = Field(default=True, description="also bench the expert: the reference row")
    oracle: bool = Field(
        default=True,
        description="also bench the oracle (true-route waypoints through the controller): "
        "what the controller alone costs",
    )
    bench_seed: Seed = Field(default=0, description="seed of the agents' perception noise in the benchmarks")
    record_episodes: int = Field(
        default=2, ge=0, le=MAX_EPISODES, description="Rerun recordings of each bench's first N episodes"
    )
    adaptation_minutes: Minutes = Field(default=10.0, description="Town03 data for the t3 suites")
    adaptation_samples: int = Field(
        default=50_000, ge=1, le=MAX_SAMPLES, description="fine-tuning samples per model"
    )
    noise_study: NoiseStudy | None = None
    data_seed: Seed = Field(
        default=DATA_SEED,
        description="seed of every collection (traffic, spawns); the training seeds vary, the data does not",
    )
    train: dict[str, Any] = Field(
        default_factory=dict,
        description="TrainConfig fields for every model the plan trains: "
        + ", ".join(sorted(TRAIN_OVERRIDES))
        + " (the grid sets variant, seed, refurbish, wp_noise, sample_budget and init)",
    )

    controller: dict[str, Any] = Field(
        default_factory=dict,
        description="ControllerConfig fields of the learned agents' and the oracle's waypoint controller "
        "(lbw.control.pid; e.g. lookahead gains, brake_gain)",
    )

    @field_validator("controller")
    @classmethod
    def _controller_fields(cls, v: dict[str, Any]) -> dict[str, Any]:
        controller_config(v)  # refused here, not in the bench job
        return v

    @field_validator("train")
    @classmethod
    def _train_fields(cls, v: dict[str, Any]) -> dict[str, Any]:
        unknown = sorted(set(v) - TRAIN_OVERRIDES)
        if unknown:
            raise ValueError(
                f"unknown or grid-set training field(s) {', '.join(unknown)}; "
                f"settable: {', '.join(sorted(TRAIN_OVERRIDES))}"
            )
        apply_train_overrides(TrainConfig(), v)  # refused here, not in the training job
        return v

    @field_validator("suites")
    @classmethod
    def _known_suites(cls, v: list[str]) -> list[str]:
        unknown = [s for s in v if s not in SUITES]
        if unknown:
            raise ValueError(f"unknown suite(s) {', '.join(unknown)}; available: {', '.join(SUITES)}")
        return v

    @field_validator("town")
    @classmethod
    def _known_town(cls, v: str) -> str:
        try:
            town_path(v)  # a shipped town's name or a town file: refused here, not at the collect step
        except TownFileError as exc:
            raise ValueError(str(exc)) from None
        return v


PRESETS: dict[str, AblationSpec] = {
    # docs/protocol.md's full design: Table 1 (4 variants x 3 budgets x 3 seeds x 3 suites x 50 episodes),
    # Table 2 (the 60-minute models fine-tuned on 10 minutes of Town03, 3 Town03 suites) and
    # Table 3 (lbw-late on 60 minutes with 1 m waypoint noise, with and without refurbishment).
    "paper": AblationSpec(
        variants=list(Variant),
        budgets=[60, 30, 10],
        seeds=[0, 1, 2],
        suites=[*TOWN02_SUITES, *TOWN03_SUITES],
        noise_study=NoiseStudy(),
    ),
    # Answers "does LbW beat Ego at 10 minutes?" with power: one budget, three training seeds, every
    # episode of NC-R, NC-D and OB, the plain and the late-fusion LbW variant and the late one
    # refurbished at beta 0.5 (late fusion is the paper's best variant; the choice reads none of
    # our test scores), 100k samples per model. Paired comparisons with CIs (lbw.stats).
    # The smallest run that shows a signal (about 20 minutes on 2 quiet cores): Ego against late
    # fusion, the pair whose NC-Dense difference the quick preset resolved, 10 minutes of data,
    # three training seeds, every episode of NC-R and NC-D, 60k samples per model.
    "small": AblationSpec(
        variants=[Variant.EGO, Variant.LBW_LATE],
        budgets=[10],
        seeds=[0, 1, 2],
        suites=["nc-regular", "nc-dense"],
        sample_budget=60_000,
    ),
    "quick": AblationSpec(
        variants=[Variant.EGO, Variant.LBW, Variant.LBW_LATE],
        budgets=[10],
        seeds=[0, 1, 2],
        suites=list(TOWN02_SUITES),
        sample_budget=100_000,
        noise_study=NoiseStudy(variant=Variant.LBW_LATE, budget=10, wp_noise=0.0, refurbish=0.5),
    ),
}


def preset(name: str) -> AblationSpec:
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; choose {', '.join(PRESETS)}") from None
