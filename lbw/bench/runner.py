"""``bench(BenchConfig) -> BenchResult``: a policy over a suite, cached, resumable and parallel.

A benchmark is a pure function of its config and the model file. Its folder
``runs/bench/<hash>/`` (model content, suite, town, seed) holds one ``episodes/<episode id>.json``
per finished episode, written whole the moment the episode ends, and ``meta.json`` (config,
summary, timings) of the latest run. Finished episodes are read back, never rerun: a rerun costs
nothing, an interrupted run resumes, and the first N episodes count towards the whole suite.

Episodes are spread over worker processes (each steps ``batch`` episodes together, one network
call for all of them). Every worker uses one torch thread, so an episode's result does not depend
on how many workers ran or which episodes shared its batch (the agent's fixed inference chunks do
the rest).
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lbw.artifacts import OMIT_DEFAULT, code_version, config_dict, config_hash, runs_dir
from lbw.bench.episode import EpisodeResult, Outcome
from lbw.bench.suites import EpisodeSpec, get_suite, suite_episodes, town_identity
from lbw.bench.summary import summarize
from lbw.code_versions import CODE_VERSIONS
from lbw.control.pid import ControllerConfig
from lbw.model.checkpoint import MODEL_FILE

Progress = Callable[[float, str], None]
EXPERT = "expert"
ORACLE = "oracle"  # the true route at the expert's planned speeds, through the learned agent's controller
REFERENCES = (EXPERT, ORACLE)  # policies that need no model file
META_FILE = "meta.json"


class BenchError(ValueError):
    """A model that is not there, or a benchmark folder that cannot be read."""


@dataclass(frozen=True)
class BenchConfig:
    model: str  # a model folder or model.pt, "expert" or "oracle"
    suite: str
    town: str | None = None  # None: the suite's test town
    seed: int = 0  # the agent's own randomness (its perception noise)
    episodes: int | None = None  # the first N episodes of the suite
    max_seconds: float | None = None  # cut every episode short (smoke tests); None: the suite's time-out
    # the waypoint controller of a learned agent and of the oracle; None: ControllerConfig()
    controller: ControllerConfig | None = field(default=None, metadata=OMIT_DEFAULT)

    @property
    def town_name(self) -> str:
        return self.town or get_suite(self.suite).default_town

    def specs(self) -> list[EpisodeSpec]:
        specs = suite_episodes(get_suite(self.suite), self.town_name)
        return specs if self.episodes is None else specs[: self.episodes]

    def model_file(self) -> Path | None:
        """The checkpoint file, ``None`` for the expert and the oracle."""
        if self.model in REFERENCES:
            return None
        path = Path(self.model)
        path = path / MODEL_FILE if path.is_dir() else path
        if not path.is_file():
            raise BenchError(
                f"no model checkpoint at {self.model!r} "
                "(give a model folder, a model.pt, 'expert' or 'oracle')"
            )
        return path

    def key(self) -> str:
        """The folder's name. The model is named by its file's content, so a moved or copied model
        keeps its results; ``episodes`` is left out, so the first N episodes and the whole suite
        share their episodes."""
        file = self.model_file()
        model_id = self.model if file is None else hashlib.sha256(file.read_bytes()).hexdigest()[:16]
        identity: dict[str, Any] = {
            "model": model_id,
            "suite": self.suite,
            "town": town_identity(self.town_name),
            "seed": self.seed,
            "max_seconds": None if self.max_seconds is None else float(self.max_seconds),
        }
        if self.model != EXPERT:  # the waypoint controller decides what a model's waypoints do
            identity["controller"] = config_dict(self.controller or ControllerConfig())
        return config_hash(identity, salt=f"bench-v{CODE_VERSIONS['episode']}")


@dataclass(frozen=True)
class BenchResult:
    """``meta['summary']`` covers exactly ``episodes``; ``reused``: nothing had to run."""

    path: Path
    meta: dict[str, Any]
    episodes: list[EpisodeResult]
    reused: bool

    def summary(self) -> dict[str, Any]:
        """The JSON ``lbw bench --json`` prints."""
        m = self.meta
        return {
            "suite": m["config"]["suite"],
            "town": m["town"],
            "model": m["config"]["model"],
            "seed": m["config"]["seed"],
            **m["summary"],
            "wall_s": m["wall_s"],
            "code": m.get("code"),
            "path": str(self.path),
            "recordings": str(self.path / "recordings") if any(r.recording for r in self.episodes) else None,
            "reused": self.reused,
        }

    def failures(self) -> list[dict[str, str]]:
        return [
            {"episode": r.episode, "outcome": str(r.outcome), "reason": r.reason}
            for r in self.episodes
            if r.outcome != Outcome.SUCCESS
        ]


def bench_path(config: BenchConfig) -> Path:
    return runs_dir() / "bench" / config.key()


def _episode_file(folder: Path, spec: EpisodeSpec) -> Path:
    return folder / "episodes" / f"{spec.id}.json"


def _read_episode(path: Path) -> EpisodeResult | None:
    try:
        data = json.loads(path.read_text())
        data["outcome"] = Outcome(data["outcome"])
        return EpisodeResult(**data)
    except (OSError, ValueError, TypeError, KeyError):
        return None  # torn or stale: the episode runs again


def _stored_code(folder: Path) -> dict[str, Any] | None:
    """The code version in the folder's meta.json: the latest run that played episodes there
    (``None`` if it cannot be read). A run that reuses every episode played none, so it does not
    stamp its own; episodes played by earlier runs of the folder are not told apart."""
    try:
        code = json.loads((folder / META_FILE).read_text()).get("code")
    except (OSError, ValueError, AttributeError):
        return None
    return code if isinstance(code, dict) else None


def _write_json(path: Path, data: dict[str, Any]) -> None:
    """Whole or not at all: a killed worker never leaves half a file behind."""
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=1))
    tmp.replace(path)


def _has_recording(folder: Path, spec: EpisodeSpec) -> bool:
    result = _read_episode(_episode_file(folder, spec))
    return result is not None and result.recording is not None and Path(result.recording).is_file()


def _written_since(path: Path, since: float) -> bool:
    try:
        return path.stat().st_mtime >= since
    except OSError:
        return False


def _run_share(
    config: BenchConfig,
    specs: list[EpisodeSpec],
    folder: str,
    batch: int,
    recorded: frozenset[str],
    on_done: Callable[[], None] | None = None,
) -> int:
    """One worker's episodes (those in ``recorded`` with a Rerun recording); each result is
    written the moment it finishes."""
    import torch

    from lbw.bench.episode import run_episodes

    torch.set_num_threads(1)
    out = Path(folder)
    policy = _policy(config)

    def store(result: EpisodeResult) -> None:
        spec = EpisodeSpec(result.suite, result.town, result.route, result.traffic_seed)
        _write_json(_episode_file(out, spec), result.to_json())
        if on_done is not None:
            on_done()

    with_rec = [s for s in specs if s.id in recorded]
    for group, extra in (
        (with_rec, {"record_dir": out / "recordings"}),
        ([s for s in specs if s.id not in recorded], {}),
    ):
        if group:
            run_episodes(
                group,
                policy,
                batch=batch,
                seed=config.seed,
                max_seconds=config.max_seconds,
                on_result=store,
                **extra,
            )
    return len(specs)


def _run_inline(
    config: BenchConfig,
    specs: list[EpisodeSpec],
    folder: Path,
    batch: int,
    record: frozenset[str],
    on_done: Callable[[], None],
) -> None:
    import torch

    threads = torch.get_num_threads()
    try:
        _run_share(config, specs, str(folder), batch, record, on_done)
    finally:
        torch.set_num_threads(threads)


def _policy(config: BenchConfig):
    from lbw.control.agent import LearnedAgent
    from lbw.control.policy import ExpertPolicy, OraclePolicy

    if config.model == EXPERT:
        return ExpertPolicy()
    if config.model == ORACLE:
        return OraclePolicy(config.controller)
    file = config.model_file()
    assert file is not None
    return LearnedAgent(file, controller=config.controller)


def bench(
    config: BenchConfig,
    *,
    workers: int = 1,
    batch: int = 8,
    record: bool = False,
    record_first: int = 0,
    on_progress: Progress | None = None,
) -> BenchResult:
    """Run ``config``'s episodes over ``workers`` processes, reusing every episode already in the
    folder. ``record`` records every episode (rerunning them all); ``record_first`` the first N,
    rerunning only those whose recording is missing."""
    report = on_progress or (lambda f, m: None)
    specs = config.specs()  # suite and town errors surface before any work
    folder = bench_path(config)
    (folder / "episodes").mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    wanted = specs if record else specs[: max(0, record_first)]
    recorded = frozenset(s.id for s in wanted if record or not _has_recording(folder, s))
    done = {s.id for s in specs if s.id not in recorded and _read_episode(_episode_file(folder, s))}
    todo = [s for s in specs if s.id not in done]
    n_workers = max(1, min(workers, len(todo)))
    report(len(done) / len(specs), f"{len(done)}/{len(specs)} episodes done")
    if todo and n_workers == 1:
        finished = [len(done)]

        def one_more() -> None:
            finished[0] += 1
            report(finished[0] / len(specs), f"{finished[0]}/{len(specs)} episodes done")

        _run_inline(config, todo, folder, batch, recorded, one_more)
    elif todo:
        started = time.time()

        def count() -> None:  # this run's episodes: files of others in the folder do not count
            n = len(done) + sum(_written_since(_episode_file(folder, s), started) for s in todo)
            report(n / len(specs), f"{n}/{len(specs)} episodes done")

        _run_pool(config, todo, folder, batch, recorded, n_workers, count)
    results = [_read_episode(_episode_file(folder, s)) for s in specs]
    missing = [s.id for s, r in zip(specs, results, strict=True) if r is None]
    if missing:
        raise BenchError(f"{folder}: episodes {', '.join(missing[:5])} did not finish")
    episodes = [r for r in results if r is not None]
    meta = {
        "format": "lbw-bench",
        "version": CODE_VERSIONS["episode"],
        "key": folder.name,
        "config": config_dict(config),
        "town": config.town_name,
        "code": code_version() if todo else _stored_code(folder),
        "summary": summarize(episodes),
        "reused_episodes": len(done),
        "wall_s": round(time.perf_counter() - t0, 1),
        "workers": n_workers,
    }
    if todo:
        _write_json(folder / META_FILE, meta)  # the latest run that did work
    report(1.0, "done")
    return BenchResult(folder, meta, episodes, reused=not todo)


def _run_pool(
    config: BenchConfig,
    specs: list[EpisodeSpec],
    folder: Path,
    batch: int,
    record: frozenset[str],
    n_workers: int,
    on_count: Callable[[], None],
) -> None:
    shares = [specs[k::n_workers] for k in range(n_workers)]
    spawn = multiprocessing.get_context("spawn")  # forking a process that ran torch can hang
    with ProcessPoolExecutor(max_workers=n_workers, mp_context=spawn) as pool:
        futures = [pool.submit(_run_share, config, s, str(folder), batch, record) for s in shares]
        pending = set(futures)
        while pending:
            _, pending = wait(pending, timeout=1.0)
            on_count()
        for f in futures:
            f.result()  # a worker's error surfaces here


def stored_episodes(config: BenchConfig) -> list[EpisodeResult | None]:
    """The stored result of each of ``config``'s episodes, in suite order (``None``: not run)."""
    folder = bench_path(config)
    return [_read_episode(_episode_file(folder, s)) for s in config.specs()]


def stored_files(config: BenchConfig, record_first: int = 0) -> list[Path]:
    """The files of ``config``'s episodes that exist: each episode's result and the first
    ``record_first`` episodes' recordings (what a bench step's digest covers, lbw.digests)."""
    folder, out = bench_path(config), []
    for i, spec in enumerate(config.specs()):
        path = _episode_file(folder, spec)
        if path.is_file():
            out.append(path)
        result = _read_episode(path) if i < record_first else None
        if result is not None and result.recording is not None and Path(result.recording).is_file():
            out.append(Path(result.recording))
    return out


def is_done(config: BenchConfig, record_first: int = 0) -> bool:
    """Every episode of ``config`` has a stored result (and the first ``record_first`` a
    recording)."""
    try:
        folder = bench_path(config)
        specs = config.specs()
        recorded = all(_has_recording(folder, s) for s in specs[: max(0, record_first)])
        return recorded and all(_read_episode(_episode_file(folder, s)) for s in specs)
    except BenchError:
        return False
