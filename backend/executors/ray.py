"""The Ray executor: the same jobs as Ray tasks, on a local Ray instance or ``LBW_RAY_ADDRESS``.

A task runs ``run_step`` where Ray puts it and returns its outcome and its log text; progress goes
through a small actor that the worker polls. Nothing on the Ray side touches the database: the
worker that claimed the job writes the row and the log file. ``ray.cancel(force=True)`` kills a
running task's worker process (a plain cancel does not stop Python code that is running).
"""

from __future__ import annotations

import io
import logging
import os
import time
import traceback
import uuid
from pathlib import Path
from typing import Any

from backend.curves import merge_stage, throttled_curve
from backend.errors import ExecutorError
from backend.executors.base import Outcome

log = logging.getLogger(__name__)

PROGRESS_EVERY_S = 0.5


LOST_ERRORS = (
    "WorkerCrashedError",
    "NodeDiedError",
    "LocalRayletDiedError",
    "OwnerDiedError",
    "ObjectLostError",
    "ObjectReconstructionFailedError",
)
"""Ray's errors for a task whose worker process or node died under it (not of its own error): the
job is re-run once, as a local job killed from outside is."""


class ProgressBoard:
    """A Ray actor holding each job's latest progress and where its task runs."""

    def __init__(self) -> None:
        self._latest: dict[int, tuple[float, str]] = {}
        self._curves: dict[int, list[dict[str, Any]]] = {}  # job id -> stages (backend.curves)
        self._where: dict[int, tuple[str, str]] = {}  # job id -> (the attempt's token, where)

    def put(self, job_id: int, fraction: float, message: str) -> None:
        self._latest[job_id] = (fraction, message)

    def put_curve(self, job_id: int, report: dict[str, Any]) -> None:
        self._curves[job_id] = merge_stage(self._curves.get(job_id, []), report)

    def curve(self, job_id: int) -> list[dict[str, Any]]:
        return self._curves.get(job_id, [])

    def started(self, job_id: int, token: str, where: str) -> None:
        self._where[job_id] = (token, where)

    def take(self, job_id: int, token: str) -> tuple[tuple[float, str] | None, str | None]:
        """The latest progress since the last call, and where the attempt ``token`` runs (once
        it started: an earlier attempt's node is not this one's)."""
        started, where = self._where.get(job_id, ("", None))
        return self._latest.pop(job_id, None), where if started == token else None


def ray_job(job_id: int, token: str, kind: str, params: dict, board: Any, threads: int) -> dict:
    """The Ray task: one pipeline step; returns ``{"result"| "error", "traceback", "log"}``."""
    buffer = io.StringIO()
    handler = logging.StreamHandler(buffer)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    root.addHandler(handler)
    root.setLevel(logging.INFO)
    last = [0.0]

    def on_progress(fraction: float, message: str) -> None:
        now = time.monotonic()
        if now - last[0] >= PROGRESS_EVERY_S or fraction >= 1.0:
            last[0] = now
            board.put.remote(job_id, float(fraction), str(message))

    try:
        import ray
        import torch

        node = ray.get_runtime_context().get_node_id()
        board.started.remote(job_id, token, f"ray node {node[:12]} on {os.uname().nodename}")
        torch.set_num_threads(threads)
        from lbw.steps import run_step

        on_curve = throttled_curve(lambda report: board.put_curve.remote(job_id, report))
        out: dict[str, Any] = {"result": run_step(kind, params, on_progress=on_progress, on_curve=on_curve)}
    except Exception as exc:
        out = {"error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}
    finally:
        root.removeHandler(handler)
    out["log"] = f"ray task on {os.uname().nodename} pid {os.getpid()}\n" + buffer.getvalue()
    return out


class RayRunning:
    pid: int | None = None

    def __init__(self, ray: Any, ref: Any, board: Any, job_id: int, token: str, log_path: Path) -> None:
        self._ray, self._ref, self._board = ray, ref, board
        self._job_id, self._token, self._log_path = job_id, token, log_path
        self._outcome: Outcome | None = None
        self.node: str | None = None

    def progress(self) -> tuple[float, str] | None:
        try:
            latest, where = self._ray.get(self._board.take.remote(self._job_id, self._token), timeout=5)
        except Exception:  # a slow actor only delays the progress bar
            return None
        self.node = where or self.node
        return latest

    def curve(self) -> list[dict[str, Any]] | None:
        try:
            return self._ray.get(self._board.curve.remote(self._job_id), timeout=5) or None
        except Exception:  # a slow actor only delays the curve
            return None

    def outcome(self) -> Outcome | None:
        if self._outcome is not None:
            return self._outcome
        ready, _ = self._ray.wait([self._ref], timeout=0)
        if not ready:
            return None
        try:
            out = self._ray.get(self._ref)
        except Exception as exc:  # the task's worker or node died, or it was cancelled
            lost = type(exc).__name__ in LOST_ERRORS
            where = f" on {self.node}" if self.node else ""
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            what = "ray task lost" if lost else "ray task failed"
            self._outcome = Outcome(error=f"{what}{where}: {type(exc).__name__}: {first}", killed=lost)
            return self._outcome
        with open(self._log_path, "a") as f:
            f.write(out.pop("log", ""))
        self._outcome = Outcome(out.get("result"), out.get("error"), out.get("traceback"))
        return self._outcome

    def kill(self) -> None:
        self._ray.cancel(self._ref, force=True)
        try:
            self._ray.get(self._ref, timeout=30)
        except Exception:
            pass


class RayExecutor:
    name = "ray"

    def __init__(self, address: str | None, runs_dir: Path, threads: int = 1) -> None:
        try:
            import ray
        except ImportError as exc:
            raise ExecutorError("LBW_EXECUTOR=ray needs Ray: pip install '.[ray]'") from exc
        env = {"LBW_RUNS_DIR": str(Path(runs_dir).resolve()), "OMP_NUM_THREADS": str(threads)}
        if "PYTHONPATH" in os.environ:
            env["PYTHONPATH"] = os.environ["PYTHONPATH"]
        started = time.perf_counter()
        ray.init(
            address=address,
            runtime_env={"env_vars": env},
            ignore_reinit_error=True,
            include_dashboard=False,
            logging_level=logging.WARNING,
            log_to_driver=False,
        )
        log.info("ray ready in %.1f s (%s)", time.perf_counter() - started, address or "local instance")
        self._ray = ray
        self._task = ray.remote(num_cpus=1, max_retries=0)(ray_job)
        # the board lives on the service's own node: a worker node that dies takes no progress with it
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        here = NodeAffinitySchedulingStrategy(node_id=ray.get_runtime_context().get_node_id(), soft=False)
        self._board = ray.remote(num_cpus=0)(ProgressBoard).options(scheduling_strategy=here).remote()
        self._threads = threads

    def start(self, job_id: int, kind: str, params: dict[str, Any], log_path: Path) -> RayRunning:
        token = uuid.uuid4().hex
        ref = self._task.options(name=f"lbw-job-{job_id}").remote(
            job_id, token, kind, params, self._board, self._threads
        )
        return RayRunning(self._ray, ref, self._board, job_id, token, log_path)

    def close(self) -> None:
        self._ray.shutdown()
