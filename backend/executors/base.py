"""What every executor hands back: the :class:`Outcome` of a job and the :class:`Running` and
:class:`Executor` protocols (``backend.executors.local`` and ``.ray`` implement them)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol


@dataclass(frozen=True)
class Outcome:
    """How a job ended: ``result`` when it succeeded, else ``error`` (and a traceback)."""

    result: dict[str, Any] | None = None
    error: str | None = None
    traceback: str | None = None
    killed: bool = False
    """The job's process died from outside, not of its own error: SIGKILL (the OOM killer, a
    person) or, on Ray, the node or worker it ran on. Such a job is re-run once."""

    @property
    def ok(self) -> bool:
        return self.error is None


class Running(Protocol):
    """A job while it runs."""

    pid: int | None
    node: str | None
    """Where the job runs (a host; on Ray its node id and host), once known."""

    def progress(self) -> tuple[float, str] | None:
        """The latest ``(fraction, message)`` reported since the last call, if any."""

    def curve(self) -> list[dict[str, Any]] | None:
        """The training curve reported so far, one dict per stage (backend.curves), if any."""

    def outcome(self) -> Outcome | None:
        """``None`` while the job runs."""

    def kill(self) -> None:
        """Stop the job now (its process is gone when this returns, as far as the executor can)."""


class Executor(Protocol):
    name: str

    def start(self, job_id: int, kind: str, params: dict[str, Any], log_path: Path) -> Running: ...

    def close(self) -> None: ...
