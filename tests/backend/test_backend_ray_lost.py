"""The Ray executor's reading of a task's end, without Ray: a task whose node or worker died is
"killed" (the worker re-runs it once), its own error or a cancel is not; the progress board tells
each attempt only its own node."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from backend.executors.ray import ProgressBoard, RayRunning


class NodeDiedError(Exception):  # named as Ray's: the executor reads the exception's class name
    pass


class TaskCancelledError(Exception):
    pass


class FakeRay:
    """``wait`` says the task is done; ``get`` raises ``error`` (or returns ``out``)."""

    def __init__(self, error: Exception | None = None, out: dict[str, Any] | None = None) -> None:
        self.error, self.out = error, out

    def wait(self, refs: list[Any], timeout: float) -> tuple[list[Any], list[Any]]:
        return refs, []

    def get(self, ref: Any, timeout: float | None = None) -> Any:
        if self.error is not None:
            raise self.error
        return self.out


def _running(ray: FakeRay, tmp_path: Path) -> RayRunning:
    running = RayRunning(ray, object(), None, 7, "token", tmp_path / "7.log")
    running.node = "ray node abc on vm"
    return running


@pytest.mark.parametrize(
    "error, killed, says",
    [
        (
            NodeDiedError("Task failed because the node it was running on is dead\nmore"),
            True,
            "ray task lost",
        ),
        (TaskCancelledError("cancelled"), False, "ray task failed"),
        (RuntimeError("boom"), False, "ray task failed"),
    ],
)
def test_a_task_lost_with_its_node_is_killed_not_failed(tmp_path, error, killed, says) -> None:
    outcome = _running(FakeRay(error), tmp_path).outcome()
    assert outcome is not None and outcome.killed is killed and not outcome.ok
    assert outcome.error.startswith(f"{says} on ray node abc on vm: {type(error).__name__}: ")
    assert "more" not in outcome.error  # the first line of Ray's message only


def test_a_finished_task_brings_its_log_and_result(tmp_path) -> None:
    out = {"result": {"key": "k"}, "log": "ray task on vm pid 1\n"}
    outcome = _running(FakeRay(out=out), tmp_path).outcome()
    assert outcome is not None and outcome.ok and outcome.result == {"key": "k"} and not outcome.killed
    assert (tmp_path / "7.log").read_text() == "ray task on vm pid 1\n"


def test_the_board_tells_each_attempt_only_its_own_node() -> None:
    board = ProgressBoard()
    board.started(7, "first", "ray node 1")
    board.put(7, 0.5, "training")
    assert board.take(7, "second") == ((0.5, "training"), None)  # a re-run is not where the first ran
    assert board.take(7, "first") == (None, "ray node 1")
    board.started(7, "second", "ray node 2")
    assert board.take(7, "second") == (None, "ray node 2")
