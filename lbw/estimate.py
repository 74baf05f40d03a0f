"""How long a plan takes on this machine: its steps x the rates its stored artifacts measured,
over the workers (``lbw ablate --estimate``; docs/results.md).

The rates are read from the artifacts in a runs folder, each from its own wall time: seconds per
simulated minute of collection (per traffic), seconds per training sample drawn, and, per kind of
agent (expert, oracle, model), seconds per episode-step and steps per episode on each suite. A
plan's estimate is the larger of its total work over the workers and its critical path (a chain
of steps that must run one after the other), so it is a lower bound when steps do not pack.
"""

from __future__ import annotations

import json
import math
import statistics
from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lbw.pipeline import EXPERT, ORACLE, Step, StepKind, is_done
from lbw.steps import BenchStep, CollectStep, TrainStep


class RatesError(ValueError):
    """The runs folder holds no artifact to measure a rate the plan needs."""


@dataclass(frozen=True)
class Rates:
    collect_s_per_minute: dict[str, float]  # traffic -> wall seconds per simulated minute
    train_s_per_sample: float
    bench_s_per_step: dict[str, float]  # agent kind -> wall seconds per episode-step
    steps_per_episode: dict[tuple[str, str], float]  # (agent kind, suite) -> mean steps
    samples_per_minute: dict[str, float] = field(default_factory=dict)  # variant -> an epoch's samples
    measured_from: dict[str, int] = field(default_factory=dict)  # artifacts read per kind

    def to_json(self) -> dict[str, Any]:
        return {
            "collect_s_per_minute": {k: round(v, 2) for k, v in self.collect_s_per_minute.items()},
            "train_ms_per_sample": round(1e3 * self.train_s_per_sample, 3),
            "bench_ms_per_step": {k: round(1e3 * v, 2) for k, v in self.bench_s_per_step.items()},
            "steps_per_episode": {
                f"{a} {s}": round(v, 1) for (a, s), v in sorted(self.steps_per_episode.items())
            },
            "measured_from": self.measured_from,
        }


def _metas(folder: Path) -> Iterable[tuple[Path, dict[str, Any]]]:
    for meta in sorted(folder.glob("*/meta.json")):
        try:
            yield meta.parent, json.loads(meta.read_text())
        except (OSError, json.JSONDecodeError):
            continue  # a folder being written or damaged: no rate from it


def _agent_kind(model: str) -> str:
    return model if model in (EXPERT, ORACLE) else "model"


def measured_rates(runs: Path) -> Rates:
    """The rates of the artifacts under ``runs`` (datasets, models, bench folders)."""
    collect: dict[str, list[float]] = defaultdict(list)
    for _, m in _metas(runs / "datasets"):
        drive = m.get("config", {}).get("drive", {})
        if drive.get("minutes") and isinstance(m.get("wall_s"), dict):
            collect[drive.get("traffic", "dense")].append(m["wall_s"]["total"] / drive["minutes"])
    train = []
    epoch: dict[str, list[float]] = defaultdict(list)
    for _, m in _metas(runs / "models"):
        drawn = m.get("samples_per_epoch", 0) * m.get("epochs", 0)
        if drawn and m.get("wall_s"):
            train.append(m["wall_s"] / drawn)
        minutes = m.get("dataset", {}).get("config", {}).get("drive", {}).get("minutes")
        if minutes and m.get("samples_per_epoch"):
            epoch[m["config"]["variant"]].append(m["samples_per_epoch"] / minutes)
    per_step: dict[str, list[float]] = defaultdict(list)
    steps: dict[tuple[str, str], list[int]] = defaultdict(list)
    for folder, m in _metas(runs / "bench"):
        episodes = [json.loads(p.read_text()) for p in sorted((folder / "episodes").glob("*.json"))]
        kind = _agent_kind(str(m.get("config", {}).get("model", "")))
        for e in episodes:
            steps[(kind, e["suite"])].append(e["steps"])
        played = sum(e["steps"] for e in episodes)
        if m.get("reused_episodes") == 0 and m.get("workers") == 1 and played and m.get("wall_s"):
            per_step[kind].append(m["wall_s"] / played)
    return Rates(
        {k: statistics.median(v) for k, v in collect.items()},
        statistics.median(train) if train else float("nan"),
        {k: statistics.median(v) for k, v in per_step.items()},
        {k: statistics.fmean(v) for k, v in steps.items()},
        {k: statistics.median(v) for k, v in epoch.items()},
        {
            "datasets": sum(map(len, collect.values())),
            "models": len(train),
            "benches": sum(map(len, per_step.values())),
        },
    )


def _epoch_samples_per_minute(rates: Rates, variant: str) -> float | None:
    """An epoch's samples per collected minute for ``variant``: its own measurement, else another
    LbW variant's (every LbW variant trains on the same ego and watched-car samples)."""
    own = rates.samples_per_minute.get(variant)
    if own is not None or variant == "ego":
        return own
    return next((v for k, v in sorted(rates.samples_per_minute.items()) if k != "ego"), None)


def _seconds(step: Step, rates: Rates) -> float:
    cfg = step.config
    if isinstance(cfg, CollectStep):
        traffic = str(cfg.traffic)
        if traffic not in rates.collect_s_per_minute:
            raise RatesError(f"no stored {traffic}-traffic dataset to measure the collection rate from")
        return cfg.minutes * rates.collect_s_per_minute[traffic]
    if isinstance(cfg, TrainStep):
        if rates.train_s_per_sample != rates.train_s_per_sample:  # NaN: nothing measured
            raise RatesError("no stored model to measure the training rate from")
        train = cfg.train_config()
        drawn = float(train.sample_budget)
        per_minute = _epoch_samples_per_minute(rates, str(train.variant))
        minutes = cfg.data.minutes if isinstance(cfg.data, CollectStep) else None
        if train.epochs is not None:  # epochs over the data: its size at the measured samples per minute
            if per_minute is None or minutes is None:
                raise RatesError(f"no stored {train.variant} model to measure an epoch's samples from")
            drawn = train.epochs * per_minute * minutes
        elif per_minute is not None and minutes is not None:  # a budget is rounded up to whole epochs
            epoch = per_minute * minutes
            drawn = max(1, math.ceil(drawn / epoch)) * epoch
        return drawn * rates.train_s_per_sample
    assert isinstance(cfg, BenchStep)
    kind = _agent_kind(cfg.model if isinstance(cfg.model, str) else "model")
    episodes = len(cfg.bench_config().specs())
    if kind not in rates.bench_s_per_step:
        raise RatesError(f"no stored bench of the {kind} to measure the episode-step rate from")
    mean_steps = rates.steps_per_episode.get((kind, cfg.suite))
    if mean_steps is None:  # a suite never run by this kind: the others' mean on it, else overall
        same_suite = [v for (_, s), v in rates.steps_per_episode.items() if s == cfg.suite]
        mean_steps = statistics.fmean(same_suite or list(rates.steps_per_episode.values()))
    return episodes * mean_steps * rates.bench_s_per_step[kind]


def estimate(steps: list[Step], rates: Rates, workers: int) -> dict[str, Any]:
    """``{"hours": H, "parts": {...}}``: the plan's predicted wall hours on ``workers`` workers
    and, per kind of step, the steps and their CPU hours. Steps whose artifact exists count 0.
    A rate the plan needs and ``rates`` lacks is a :class:`RatesError` naming every one missing,
    so that one smaller run can measure them all."""
    seconds: dict[str, float] = {}
    missing: list[str] = []
    for s in steps:
        try:
            seconds[s.key] = 0.0 if is_done(s) else _seconds(s, rates)
        except RatesError as exc:
            if str(exc) not in missing:
                missing.append(str(exc))
    if missing:
        raise RatesError("; ".join(missing))
    parts: dict[str, dict[str, float]] = {}
    for kind in StepKind:
        mine = [s for s in steps if s.kind == kind]
        parts[str(kind)] = {
            "steps": len(mine),
            "to_run": sum(1 for s in mine if seconds[s.key] > 0),
            "cpu_hours": round(sum(seconds[s.key] for s in mine) / 3600, 3),
        }
    finish: dict[str, float] = {}
    for s in steps:  # dependency order
        finish[s.key] = seconds[s.key] + max((finish[d] for d in s.deps), default=0.0)
    total, critical = sum(seconds.values()), max(finish.values(), default=0.0)
    return {
        "hours": round(max(total / workers, critical) / 3600, 2),
        "workers": workers,
        "cpu_hours": round(total / 3600, 2),
        "critical_path_hours": round(critical / 3600, 2),
        "parts": parts,
        "rates": rates.to_json(),
    }
