"""How a claimed job runs: in a child process (``local``) or as a Ray task (``ray``).

An executor only runs ``lbw.pipeline.run_step(kind, params, on_progress)`` somewhere and hands
back its progress and outcome; the worker that claimed the job alone writes the database.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from backend.core.config import Settings
from backend.errors import ExecutorError


@dataclass(frozen=True)
class Outcome:
    """How a job ended: ``result`` when it succeeded, else ``error`` (and a traceback)."""

    result: dict[str, Any] | None = None
    error: str | None = None
    traceback: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


class Running(Protocol):
    """A job while it runs."""

    pid: int | None

    def progress(self) -> tuple[float, str] | None:
        """The latest ``(fraction, message)`` reported since the last call, if any."""

    def outcome(self) -> Outcome | None:
        """``None`` while the job runs."""

    def kill(self) -> None:
        """Stop the job now (its process is gone when this returns, as far as the executor can)."""


class Executor(Protocol):
    name: str

    def start(self, job_id: int, kind: str, params: dict[str, Any], log_path: Path) -> Running: ...

    def close(self) -> None: ...


def make_executor(settings: Settings) -> Executor:
    if settings.executor == "local":
        from backend.executors.local import LocalExecutor

        return LocalExecutor(threads=settings.job_threads)
    if settings.executor == "ray":
        from backend.executors.ray import RayExecutor

        return RayExecutor(
            address=settings.ray_address, runs_dir=settings.runs_dir, threads=settings.job_threads
        )
    raise ExecutorError(f"unknown executor {settings.executor!r}; choose local or ray")
