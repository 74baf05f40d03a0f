"""The local executor: every job in its own child process, so cancelling it kills it.

The child leaves the worker's process group (a Ctrl-C in the terminal reaches the service, which
shuts the workers down in order, not the jobs directly), writes its stdout, stderr and logging to
the job's log file, sends progress and its outcome through a pipe, and exits by itself if its
worker dies (it would otherwise run on unwatched).
"""

from __future__ import annotations

import json
import logging
import multiprocessing as mp
import os
import signal
import socket
import threading
import time
import traceback
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from backend.curves import merge_stage, throttled_curve
from backend.executors.base import Outcome

log = logging.getLogger(__name__)

PROGRESS_EVERY_S = 0.25
"""The child sends at most one progress message this often [s]."""
KILL_WAIT_S = 5.0
JOB_NICENESS = 10  # job processes run below the API (nice), so polls stay fast on busy cores


class LocalRunning:
    def __init__(self, process: mp.process.BaseProcess, conn: Connection) -> None:
        self._process, self._conn = process, conn
        self._latest: tuple[float, str] | None = None
        self._curve: list[dict[str, Any]] = []
        self._outcome: Outcome | None = None
        self.pid = process.pid
        self.node: str | None = socket.gethostname()

    def _drain(self) -> None:
        try:
            while self._outcome is None and self._conn.poll():
                msg = self._conn.recv()
                if msg[0] == "progress":
                    self._latest = (msg[1], msg[2])
                elif msg[0] == "curve":
                    self._curve = merge_stage(self._curve, msg[1])
                elif msg[0] == "result":
                    self._outcome = Outcome(result=msg[1])
                else:
                    self._outcome = Outcome(error=msg[1], traceback=msg[2])
        except (EOFError, OSError):
            pass

    def progress(self) -> tuple[float, str] | None:
        self._drain()
        latest, self._latest = self._latest, None
        return latest

    def curve(self) -> list[dict[str, Any]] | None:
        self._drain()
        return list(self._curve) or None

    def outcome(self) -> Outcome | None:
        self._drain()
        if self._outcome is None and not self._process.is_alive():
            self._drain()  # a message sent just before exiting
            if self._outcome is None:
                code = self._process.exitcode
                killed = code == -signal.SIGKILL
                reason = _exit_reason(code) + (" (out of memory?)" if killed else "")
                self._outcome = Outcome(error=reason, killed=killed)
        if self._outcome is not None:
            self._process.join(KILL_WAIT_S)
        return self._outcome

    def kill(self) -> None:
        if self._process.is_alive() and self.pid is not None:
            try:
                os.killpg(self.pid, signal.SIGKILL)  # the job and whatever it started
            except ProcessLookupError:
                pass
            except PermissionError:
                self._process.kill()
        self._process.join(KILL_WAIT_S)
        self._conn.close()


def _exit_reason(code: int | None) -> str:
    if code is not None and code < 0:
        return f"job process killed by signal {signal.Signals(-code).name}"
    return f"job process exited with code {code} without a result"


class LocalExecutor:
    name = "local"

    def __init__(self, threads: int = 1, start_method: str = "spawn") -> None:
        self._ctx: Any = mp.get_context(start_method)  # typeshed's BaseContext lacks Process
        self._threads = threads

    def start(self, job_id: int, kind: str, params: dict[str, Any], log_path: Path) -> LocalRunning:
        recv, send = self._ctx.Pipe(duplex=False)
        process = self._ctx.Process(
            target=job_main,
            args=(kind, params, send, str(log_path), os.getpid(), self._threads),
            name=f"lbw-job-{job_id}",
        )
        process.start()
        send.close()
        return LocalRunning(process, recv)

    def close(self) -> None:
        pass


# --- in the child -----------------------------------------------------------------------------


def job_main(kind: str, params: dict, conn: Connection, log_path: str, parent: int, threads: int) -> None:
    """Entry point of a job process: run one pipeline step, report through ``conn``."""
    os.setpgrp()
    os.nice(JOB_NICENESS)  # batch work yields the cores to the API's requests
    _watch_parent(parent)
    try:
        _log_to(Path(log_path))
    except OSError as exc:  # the job fails once with the reason, not as a process that died
        conn.send(("error", f"cannot write the job log {log_path}: {type(exc).__name__}: {exc}", ""))
        conn.close()
        return
    os.environ["OMP_NUM_THREADS"] = str(threads)
    last, logged = [0.0], [-1]
    progress_log = logging.getLogger("lbw.job")

    def on_progress(fraction: float, message: str) -> None:
        now = time.monotonic()
        if now - last[0] >= PROGRESS_EVERY_S or fraction >= 1.0:
            last[0] = now
            conn.send(("progress", float(fraction), str(message)))
        decile = int(10 * min(max(fraction, 0.0), 1.0))
        if decile > logged[0]:  # the log gets a line per tenth of the way (11 at most)
            logged[0] = decile
            progress_log.info("%3.0f%% %s", 100 * fraction, message)

    on_curve = throttled_curve(lambda report: conn.send(("curve", report)))
    try:
        import torch

        torch.set_num_threads(threads)
        from lbw.steps import run_step

        logging.getLogger("lbw.job").info("running %s step", kind)
        result = run_step(kind, params, on_progress=on_progress, on_curve=on_curve)
        json.dumps(result)  # must travel as JSON; fail here, with the traceback, if it cannot
        conn.send(("result", result))
    except BaseException as exc:  # noqa: BLE001  (everything becomes the job's error)
        logging.getLogger("lbw.job").exception("step failed")
        conn.send(("error", f"{type(exc).__name__}: {exc}", traceback.format_exc()))
    finally:
        conn.close()
        logging.shutdown()


def _watch_parent(parent: int) -> None:
    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(70)  # the worker died: nobody would record this job's result

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


def _log_to(path: Path) -> None:
    """Send this process's stdout, stderr and logging to the job's log file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    logging.basicConfig(
        level=logging.INFO,
        force=True,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        handlers=[logging.StreamHandler(open(1, "w", buffering=1, closefd=False))],
    )
