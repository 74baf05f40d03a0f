"""How a claimed job runs: in a child process (``local``) or as a Ray task (``ray``).

An executor only runs ``lbw.steps.run_step(kind, params, on_progress)`` somewhere and hands
back its progress and outcome; the worker that claimed the job alone writes the database.
"""

from __future__ import annotations

from backend.core.config import Settings
from backend.errors import ExecutorError
from backend.executors.base import Executor, Outcome, Running

__all__ = ["Executor", "Outcome", "Running", "make_executor"]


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
