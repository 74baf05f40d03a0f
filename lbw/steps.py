"""The three kinds of pipeline step as frozen configs (docs/design.md section 4): a
:class:`CollectStep`, a :class:`TrainStep` (with its data, its validation data and the model it
fine-tunes, if any) and a :class:`BenchStep` (with its model's train step, a reference agent or a
model folder).

Each step has ``key()`` (its artifact key), ``to_dict()`` / :func:`step_from_dict` (the JSON a
job row stores), ``is_done()`` and ``run()`` (its JSON result; a stored artifact is reused). The
ablation plan (:mod:`lbw.pipeline`), the service's workers and the ``lbw collect``, ``lbw
train`` and ``lbw bench`` commands build these same objects and run them the same way, so a step
means one thing whoever runs it and lands in one artifact folder.
"""

from __future__ import annotations

import enum
import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, ClassVar

from lbw import digests
from lbw.ablation import apply_train_overrides, controller_config
from lbw.artifacts import config_hash
from lbw.bench.runner import BenchConfig, BenchResult, bench
from lbw.bench.runner import is_done as bench_done
from lbw.bench.runner import stored_files as bench_files
from lbw.data.collect import CollectConfig, collect, dataset_path
from lbw.data.drive import DriveConfig
from lbw.data.store import StoredDataset, read_dataset, read_meta
from lbw.sim.world_types import Traffic
from lbw.train.bc import VALIDATION, TrainConfig, Variant, model_dir, model_key_for, stored_model

log = logging.getLogger(__name__)
Progress = Callable[[float, str], None]
Options = tuple[tuple[str, Any], ...]  # a frozen {field: JSON value}
EXPERT = "expert"
ORACLE = "oracle"
REFERENCES = (EXPERT, ORACLE)  # benches without a model: the reference rows


class StepKind(enum.StrEnum):
    COLLECT = "collect"
    TRAIN = "train"
    BENCH = "bench"


def frozen(options: Mapping[str, Any] | None) -> Options:
    """``options`` as the tuple a frozen step holds (their order kept)."""
    return tuple((options or {}).items())


@dataclass(frozen=True)
class CollectStep:
    """Drive the expert ego and store its ego and LbW samples (``runs/datasets/<key>``)."""

    town: str  # an installed town's name (or, from the CLI, a town file)
    minutes: float
    seed: int = 0  # the data seed: world, traffic and sensor noise
    traffic: Traffic = Traffic.DENSE
    held_out: bool = False  # the held-out routes of the town (validation and adaptation drives)
    kind: ClassVar[StepKind] = StepKind.COLLECT

    def __post_init__(self) -> None:
        object.__setattr__(self, "minutes", float(self.minutes))
        object.__setattr__(self, "traffic", Traffic(self.traffic))

    def collect_config(self) -> CollectConfig:
        drive = DriveConfig(
            town=self.town, minutes=self.minutes, seed=self.seed, traffic=self.traffic, held_out=self.held_out
        )
        return CollectConfig(drive=drive)

    def key(self) -> str:
        return self.collect_config().key()

    def path(self) -> Path:
        return dataset_path(self.collect_config())

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"town": self.town, "minutes": self.minutes, "seed": self.seed}
        out["traffic"] = str(self.traffic)
        return out | ({"held_out": True} if self.held_out else {})

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> CollectStep:
        return cls(
            town=str(d["town"]),
            minutes=float(d["minutes"]),
            seed=int(d["seed"]),
            traffic=Traffic(d["traffic"]),
            held_out=bool(d.get("held_out", False)),
        )

    def stored(self) -> bool:
        """Its artifact is there (intact or not: ``is_done`` also checks its digests)."""
        return (self.path() / "meta.json").is_file()

    def is_done(self) -> bool:
        return self.stored() and _intact(self)

    def read(self) -> StoredDataset:
        return read_dataset(self.path())

    def artifact_files(self) -> list[Path]:
        return digests.files_under(self.path())

    def run(self, on_progress: Progress | None = None) -> dict[str, Any]:
        intact, remade = _check_before_reuse(self, lambda: [self.path()])
        result = collect(self.collect_config(), on_progress=on_progress).summary()
        return _with_digest(self, result, intact, remade)


VALIDATION_STEP = CollectStep(
    town=VALIDATION.drive.town,
    minutes=VALIDATION.drive.minutes,
    seed=VALIDATION.drive.seed,
    traffic=VALIDATION.drive.traffic,
)
assert VALIDATION_STEP.collect_config() == VALIDATION, "the validation step is the validation collection"


@dataclass(frozen=True)
class DatasetFolder:
    """A stored dataset named by its folder (``lbw train --data PATH``): data that no collect step
    of this checkout describes, e.g. one copied from another machine."""

    path: str

    def key(self) -> str:
        return str(read_meta(Path(self.path))["key"])

    def to_dict(self) -> dict[str, Any]:
        return {"path": self.path}

    def is_done(self) -> bool:
        return (Path(self.path) / "meta.json").is_file()

    def read(self) -> StoredDataset:
        return read_dataset(Path(self.path))


Data = CollectStep | DatasetFolder


def _data_from_dict(d: Mapping[str, Any]) -> Data:
    return DatasetFolder(str(d["path"])) if "path" in d else CollectStep.from_dict(d)


@dataclass(frozen=True)
class TrainStep:
    """Train a waypoint policy on ``data`` (``runs/models/<key>``). ``options`` sets any other
    :class:`~lbw.train.bc.TrainConfig` field (an ablation's ``spec.train``, the CLI's options);
    ``init`` is the train step whose model is fine-tuned."""

    data: Data
    variant: Variant
    seed: int = 0  # the training seed: initialisation, shuffling, augmentation
    refurbish: float | None = None
    wp_noise: float = 0.0
    sample_budget: int | None = None  # None: TrainConfig's default
    val: Data | None = VALIDATION_STEP  # its ego samples give val_l1; None: no validation
    options: Options = ()
    init: TrainStep | None = None
    kind: ClassVar[StepKind] = StepKind.TRAIN

    def __post_init__(self) -> None:
        object.__setattr__(self, "variant", Variant(self.variant))
        object.__setattr__(self, "wp_noise", float(self.wp_noise))
        if self.refurbish is not None:
            object.__setattr__(self, "refurbish", float(self.refurbish))

    def train_config(self) -> TrainConfig:
        cfg = TrainConfig(
            variant=self.variant,
            seed=self.seed,
            refurbish=self.refurbish,
            wp_noise=self.wp_noise,
            init=self.init.key() if self.init else None,
        )
        cfg = apply_train_overrides(cfg, dict(self.options))
        return replace(cfg, sample_budget=self.sample_budget) if self.sample_budget else cfg

    def key(self) -> str:
        return model_key_for(self.train_config(), self.data.key(), self.val.key() if self.val else None)

    def path(self) -> Path:
        return model_dir(self.key())

    def to_dict(self) -> dict[str, Any]:
        validate: bool | dict[str, Any] = self.val is not None
        if self.val is not None and self.val != VALIDATION_STEP:
            validate = self.val.to_dict()
        out: dict[str, Any] = {
            "data": self.data.to_dict(),
            "seed": self.seed,
            "sample_budget": self.sample_budget,
            "validate": validate,
            "variant": str(self.variant),
            "refurbish": self.refurbish,
            "wp_noise": self.wp_noise,
        }
        if self.options:  # only then: the keys of steps without options stay what they were
            out["train"] = dict(self.options)
        if self.init is not None:
            out["init"] = self.init.to_dict()
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TrainStep:
        validate = d.get("validate", True)
        val = (
            _data_from_dict(validate)
            if isinstance(validate, Mapping)
            else VALIDATION_STEP
            if validate
            else None
        )
        return cls(
            data=_data_from_dict(d["data"]),
            variant=Variant(d["variant"]),
            seed=int(d["seed"]),
            refurbish=d.get("refurbish"),
            wp_noise=float(d.get("wp_noise", 0.0)),
            sample_budget=int(d["sample_budget"]) if d.get("sample_budget") else None,
            val=val,
            options=frozen(d.get("train")),
            init=cls.from_dict(d["init"]) if d.get("init") else None,
        )

    def label(self) -> str:
        extra = f" beta {self.refurbish}" if self.refurbish is not None else ""
        extra += f" noise {self.wp_noise} m" if self.wp_noise else ""
        if self.init is not None and isinstance(self.data, CollectStep):
            extra += f" fine-tuned on {self.data.town}"
        source = (self.init or self).data
        amount = f"{source.minutes:g} min" if isinstance(source, CollectStep) else Path(source.path).name
        return f"train {self.variant} {amount} seed {self.seed}{extra}"

    def stored(self) -> bool:
        """Its model is there (the rule train() reuses a model by; ``is_done`` also checks its
        digests)."""
        return stored_model(self.key()) is not None

    def is_done(self) -> bool:
        return self.stored() and _intact(self)

    def artifact_files(self) -> list[Path]:
        return digests.files_under(self.path())

    def run(
        self,
        on_progress: Progress | None = None,
        *,
        on_curve: Callable[[dict[str, Any]], None] | None = None,
    ) -> dict[str, Any]:
        """Train (its data and validation data must be stored; see ``needs``) or reuse, on the
        device its options name (CPU unless ``("device", ...)`` is one of them: the device is in
        the key); ``on_curve`` gets the training curve as it grows (lbw.train.bc.train)."""
        from lbw.train.bc import train

        intact, remade = _check_before_reuse(self, lambda: [self.path()])
        if (stored := stored_model(self.key())) is not None:
            result = stored.summary()  # reused: no need to read the datasets
        else:
            val = self.val.read() if self.val is not None else None
            cfg, data = self.train_config(), self.data.read()
            trained = train(cfg, data, val=val, on_progress=on_progress, on_curve=on_curve)
            result = trained.summary()
        return _with_digest(self, result, intact, remade)

    def needs(self) -> list[CollectStep | DatasetFolder | TrainStep]:
        """The steps whose artifacts this one reads: its data, validation data and ``init``."""
        return [s for s in (self.data, self.val, self.init) if s is not None]


@dataclass(frozen=True)
class BenchStep:
    """Drive a suite's episodes with ``model`` as the ego (``runs/bench/<folder>``): a train
    step's model, "expert", "oracle", or a model folder / ``model.pt`` (``lbw bench --model``)."""

    model: TrainStep | str
    suite: str
    seed: int = 0  # the agent's perception noise
    episodes: int | None = None  # the first N episodes
    record: int = 0  # record the first N episodes
    controller: Options = ()  # ControllerConfig fields of a model or the oracle
    town: str | None = None  # None: the suite's test town
    kind: ClassVar[StepKind] = StepKind.BENCH

    def __post_init__(self) -> None:
        if self.controller and self.model == EXPERT:
            raise ValueError("the expert drives without the waypoint controller")

    def bench_config(self) -> BenchConfig:
        model = str(self.model.path()) if isinstance(self.model, TrainStep) else self.model
        return BenchConfig(
            model=model,
            suite=self.suite,
            town=self.town,
            seed=self.seed,
            episodes=self.episodes,
            controller=controller_config(dict(self.controller)) if self.controller else None,
        )

    def key(self) -> str:
        """The step's key, known before its model is trained (the bench folder is named by the
        model file's content: ``bench_config().key()``)."""
        return config_hash(self.to_dict(), salt="bench-step")

    def to_dict(self) -> dict[str, Any]:
        model = self.model.to_dict() if isinstance(self.model, TrainStep) else self.model
        out: dict[str, Any] = {"model": model, "suite": self.suite, "seed": self.seed}
        out |= {"episodes": self.episodes, "record": self.record}
        if self.controller:  # only then: the keys of other plans stay what they were
            out["controller"] = dict(self.controller)
        return out | ({"town": self.town} if self.town is not None else {})

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> BenchStep:
        model = d["model"]
        return cls(
            model=TrainStep.from_dict(model) if isinstance(model, Mapping) else str(model),
            suite=str(d["suite"]),
            seed=int(d["seed"]),
            episodes=d.get("episodes"),
            record=int(d.get("record", 0)),
            controller=frozen(d.get("controller")),
            town=d.get("town"),
        )

    def stored(self) -> bool:
        """Every episode's result (and recording) is there; ``is_done`` also checks the model and
        the digests."""
        return bench_done(self.bench_config(), self.record)

    def is_done(self) -> bool:
        trained = not isinstance(self.model, TrainStep) or self.model.is_done()
        return trained and self.stored() and _intact(self)

    def artifact_files(self) -> list[Path]:
        return bench_files(self.bench_config(), self.record)

    def bench(
        self,
        on_progress: Progress | None = None,
        *,
        workers: int = 1,
        batch: int = 8,
        record_all: bool = False,
    ) -> BenchResult:
        """Run (or reuse) the episodes; ``record_all`` records every one (rerunning them). Episode
        files that changed since this step made them are moved aside and run again first."""
        intact, _ = _check_before_reuse(self, self.artifact_files)
        result = bench(
            self.bench_config(),
            workers=workers,
            batch=batch,
            record=record_all,
            record_first=self.record,
            on_progress=on_progress,
        )
        if record_all or not intact:  # made now (or again), or made before digests existed
            digests.record(str(self.kind), self.key(), self.artifact_files())
        return result

    def run(self, on_progress: Progress | None = None) -> dict[str, Any]:
        result = self.bench(on_progress)
        out = {**result.summary(), "episode_results": [r.to_json() for r in result.episodes]}
        return {**out, "digest": _digest(self)}


PipelineStep = CollectStep | TrainStep | BenchStep


def _intact(step: PipelineStep) -> bool:
    """Its stored files are what it made (or it has no record yet: see :mod:`lbw.digests`)."""
    return digests.check(str(step.kind), step.key()).reusable


def _digest(step: PipelineStep) -> str | None:
    rec = digests.recorded(str(step.kind), step.key())
    return rec["digest"] if rec else None


def _check_before_reuse(step: PipelineStep, paths: Callable[[], list[Path]]) -> tuple[bool, str | None]:
    """Hash a stored artifact once before the step reuses it. Returns ``(intact, remade)``:
    intact when it is stored, recorded and unchanged (nothing to record after the step); a
    changed one is moved aside (``paths()``: what to move), so the step makes it again, and
    ``remade`` says so (also in the log)."""
    if not step.stored():
        return False, None
    kind, key = str(step.kind), step.key()
    verdict = digests.check(kind, key)
    if verdict.status != "changed":
        return verdict.status == "ok", None
    moved = digests.quarantine(kind, key, paths())
    why = f"the stored artifact of {kind} step {key} changed since it was made ({verdict.detail})"
    log.warning("%s: moved it to %s and making it again", why, moved)
    return False, f"{why}; moved to {moved}; made again"


def _with_digest(
    step: CollectStep | TrainStep, result: dict[str, Any], intact: bool, remade: str | None
) -> dict[str, Any]:
    """``result`` with the artifact's digest, recorded now unless it was reused intact."""
    digest = _digest(step) if intact else digests.record(str(step.kind), step.key(), step.artifact_files())
    return {**result, "digest": digest, **({"remade": remade} if remade else {})}


_KINDS: dict[StepKind, type[CollectStep] | type[TrainStep] | type[BenchStep]] = {
    StepKind.COLLECT: CollectStep,
    StepKind.TRAIN: TrainStep,
    StepKind.BENCH: BenchStep,
}


def step_from_dict(kind: str, params: Mapping[str, Any]) -> PipelineStep:
    """The step a job row describes (its kind and ``to_dict()``); a ``ValueError`` says what is
    wrong with a malformed one."""
    try:
        return _KINDS[StepKind(kind)].from_dict(params)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"not a valid {kind!r} step: {type(exc).__name__} {exc}") from None


def run_step(
    kind: str,
    params: Mapping[str, Any],
    on_progress: Progress | None = None,
    on_curve: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Run one step here and return its JSON result (a reused artifact returns at once): what a
    service worker and ``lbw ablate``'s pool call with a job's kind and params. ``on_curve``:
    a training step's curve as it grows (other steps have none)."""
    step = step_from_dict(kind, params)
    if isinstance(step, TrainStep):
        return step.run(on_progress, on_curve=on_curve)
    return step.run(on_progress)
