"""The stand-ins of the fast benchmark-runner tests (tests/bench/test_runner_*.py): hand-built
episode results, ``run_episodes`` (:class:`Episodes`), the process pool and the clocks."""

from __future__ import annotations

from concurrent.futures import Future
from types import SimpleNamespace

import torch

from lbw.bench.episode import EpisodeResult, Outcome
from lbw.bench.runner import BenchConfig
from lbw.bench.suites import EpisodeSpec

SPECS = [EpisodeSpec("nc-empty", "Town02", r, s) for r in range(2) for s in (0, 1)]  # the suite's first 4


def result_for(spec: EpisodeSpec, outcome: Outcome = Outcome.SUCCESS, recording: str | None = None):
    return EpisodeResult(
        episode=spec.id,
        suite=spec.suite,
        town=spec.town,
        route=spec.route,
        traffic_seed=spec.traffic_seed,
        outcome=outcome,
        reason=f"{outcome} in {spec.id}",
        steps=40 + spec.route,
        sim_seconds=4.0,
        route_length=120.0,
        route_completion=1.0 if outcome == Outcome.SUCCESS else 0.25,
        km_driven=0.12,
        recording=recording,
    )


class Episodes:
    """The stand-in for ``run_episodes``: what it was asked to run, and how."""

    def __init__(self) -> None:
        self.calls: list[dict] = []
        self.outcomes: dict[str, Outcome] = {}  # by episode id; default success
        self.silent = False  # finish nothing (a worker that died)

    def __call__(self, specs, policy, *, batch, seed, max_seconds, on_result, **extra):
        self.calls.append(
            dict(
                ids=[s.id for s in specs],
                policy=policy,
                batch=batch,
                seed=seed,
                max_seconds=max_seconds,
                extra=extra,
                threads=torch.get_num_threads(),
            )
        )
        out = []
        for spec in specs:
            recording = None
            if "record_dir" in extra:
                extra["record_dir"].mkdir(parents=True, exist_ok=True)
                recording = extra["record_dir"] / f"{spec.id}.rrd"
                recording.write_bytes(b"rrd")
                recording = str(recording)
            result = result_for(spec, self.outcomes.get(spec.id, Outcome.SUCCESS), recording)
            if not self.silent:
                on_result(result)
            out.append(result)
        return out

    @property
    def ran(self) -> list[list[str]]:
        return [c["ids"] for c in self.calls]


class FakeExecutor:
    """``ProcessPoolExecutor`` in this process: each share runs as it is submitted."""

    def __init__(self, max_workers=None, mp_context=None) -> None:
        self.max_workers, self.mp_context = max_workers, mp_context
        self.submitted: list[tuple] = []
        FakeExecutor.made.append(self)

    made: list[FakeExecutor] = []

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> bool:
        return False

    def submit(self, fn, *args):
        self.submitted.append(args)
        future: Future = Future()
        try:
            future.set_result(fn(*args))
        except Exception as exc:  # noqa: BLE001 - handed to the caller as a worker's would be
            future.set_exception(exc)
        return future


class Clock:
    """``perf_counter`` reads ``perf`` in turn, over and over (a bench reads it when it starts and
    when it ends); ``time`` is when a pool run starts."""

    def __init__(self, perf: list[float], wall: float) -> None:
        self.perf, self.wall, self.reads = list(perf), wall, 0

    def perf_counter(self) -> float:
        self.reads += 1
        return self.perf[(self.reads - 1) % len(self.perf)]

    def time(self) -> float:
        return self.wall


class Bench(SimpleNamespace):
    pass


def _config(n: int = 3, **kw) -> BenchConfig:
    return BenchConfig(model="expert", suite="nc-empty", episodes=n, max_seconds=4, **kw)


def _record(b: Bench):
    return lambda f, m: b.progress.append((f, m))
