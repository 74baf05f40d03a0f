"""Workers: the loop that claims jobs and runs them, and the pool of worker processes.

One ``Worker`` runs one job at a time: it claims it (one atomic statement), starts it on the
executor, stamps the row every ``heartbeat_s`` with the job's latest progress (and learns of a
cancel request), and records the outcome. Every worker also re-queues the jobs of workers that
stopped heart-beating. Database errors never kill the loop: it logs them and goes on.

``local`` runs ``workers`` processes of one ``Worker`` each; ``ray`` runs one process whose
``workers`` threads each drive one Ray task. ``python -m backend.worker`` runs a pool without the
API (the docker-compose ``worker`` service).
"""

from __future__ import annotations

import argparse
import logging
import multiprocessing as mp
import os
import signal
import socket
import threading
import time
import traceback
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from multiprocessing import resource_tracker
from pathlib import Path

from sqlalchemy import Engine
from sqlalchemy.exc import SQLAlchemyError

from backend import crud, queue
from backend.core.config import Settings, get_settings
from backend.curves import write_curve
from backend.db import init_db, make_engine, write_session
from backend.executors import Executor, Outcome, Running, make_executor
from backend.models import Job, JobStatus, row_id

log = logging.getLogger(__name__)

TICK_S = 0.1
"""How often a worker looks at its running job [s]."""
RESTART_QUICK_S = 30.0
"""A worker process that dies sooner than this after starting is restarted with a backoff [s]."""
RESTART_MAX_S = 60.0


def append_log(path: Path, line: str) -> None:
    """Add a line to a job's log. A log that cannot be written (a full disk, a folder without
    write permission) is reported in the service's own log and never stops the worker: the
    worker's job is the queue, and a job's log is its commentary."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "a") as f:
            f.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} [worker] {line}\n")
    except OSError as exc:
        log.warning("cannot write the job log %s (%s): %s", path, exc, line)


class Worker:
    def __init__(self, engine: Engine, settings: Settings, executor: Executor, name: str) -> None:
        self.engine, self.settings, self.executor, self.name = engine, settings, executor, name
        self._last_reap = 0.0

    def run(self, stop: threading.Event) -> None:
        """Claim and run jobs until ``stop`` is set."""
        log.info("worker %s started (%s executor)", self.name, self.executor.name)
        while not stop.is_set():
            try:
                if not self.run_one(stop):
                    stop.wait(self.settings.poll_s)
            except SQLAlchemyError:
                log.exception("worker %s: database error; retrying", self.name)
                stop.wait(self.settings.poll_s)
        log.info("worker %s stopped", self.name)

    def run_one(self, stop: threading.Event | None = None) -> bool:
        """Reap stale jobs when due, then claim and run one job; ``False`` when none was ready."""
        self._reap_if_due()
        with write_session(self.engine) as session:
            job = queue.claim(session, self.name)
        if job is None:
            return False
        self._run(job, stop)
        return True

    def _reap_if_due(self) -> None:
        now = time.monotonic()
        if now - self._last_reap < max(self.settings.heartbeat_s, self.settings.stale_after_s / 3):
            return
        self._last_reap = now
        try:
            with write_session(self.engine) as session:
                reaped = crud.reap(session, self.settings.stale_after_s)
        except SQLAlchemyError:
            log.exception("worker %s: reaping failed; will retry", self.name)
            return
        for r in reaped:
            append_log(self._log_path(r.job.id), f"{r.job.message or r.job.error} (seen by {self.name})")

    def _log_path(self, job_id: int | None) -> Path:
        return self.settings.logs_dir / f"{job_id}.log"

    def _run(self, job: Job, stop: threading.Event | None) -> None:
        job_id = row_id(job)
        path = self._log_path(job_id)
        append_log(path, f"{job.label}: claimed by {self.name}, attempt {job.attempts}/{job.max_attempts}")
        try:
            running = self.executor.start(job_id, str(job.kind), job.params, path)
        except Exception as exc:
            log.exception("job %s did not start", job_id)
            self._record(job, Outcome(error=f"job did not start: {type(exc).__name__}: {exc}"), path)
            return
        self._beat(job_id, None, pid=running.pid, node=running.node)
        outcome = self._watch(job, running, stop)
        if outcome is not None and outcome.killed and job.attempts <= 1:
            reason = outcome.error or "the job process was killed"
            with write_session(self.engine) as session:
                again = queue.release(session, job_id, self.name, reason, spend_attempt=True)
            append_log(
                path, f"{reason}: re-queued once" if again is not None else f"{reason} (no longer ours)"
            )
            return
        if outcome is not None:
            self._record(job, outcome, path)

    def _watch(self, job: Job, running: Running, stop: threading.Event | None) -> Outcome | None:
        """Follow a running job to its outcome; ``None`` when it was given up here (lost, stopping)."""
        job_id, latest, last_beat = row_id(job), None, time.monotonic()
        node, written = running.node, [None]
        while (outcome := running.outcome()) is None:
            latest = running.progress() or latest
            if running.node != node:  # a Ray task says where it landed once it starts
                node = running.node
                self._beat(job_id, latest, node=node)
                append_log(self._log_path(job_id), f"running on {node}")
            self._reap_if_due()  # a busy worker still re-queues the jobs of dead ones
            if time.monotonic() - last_beat >= self.settings.heartbeat_s:
                last_beat = time.monotonic()
                self._keep_curve(job_id, running, written)
                signal_ = self._beat(job_id, latest)
                if signal_ == queue.Signal.CANCEL:
                    running.kill()
                    return Outcome(error="cancelled")
                if signal_ == queue.Signal.LOST:
                    running.kill()
                    append_log(
                        self._log_path(job_id), f"{self.name} lost the job (re-queued elsewhere); killed it"
                    )
                    return None
            if stop is not None and stop.is_set():
                running.kill()
                with write_session(self.engine) as session:
                    queue.release(session, job_id, self.name, "the service stopped")
                append_log(self._log_path(job_id), "the service stopped: killed and re-queued")
                return None
            time.sleep(TICK_S)
        self._keep_curve(job_id, running, written)  # the last report, sent just before the end
        return outcome

    def _keep_curve(self, job_id: int, running: Running, written: list) -> None:
        """Write the job's training curve beside its log when it changed (backend.curves)."""
        stages = running.curve() if hasattr(running, "curve") else None
        if not stages or stages == written[0]:
            return
        try:
            write_curve(self.settings.logs_dir, job_id, stages)
            written[0] = stages
        except OSError:
            log.exception("job %s: writing its curve failed", job_id)

    def _beat(
        self,
        job_id: int,
        latest: tuple[float, str] | None,
        pid: int | None = None,
        node: str | None = None,
    ) -> queue.Signal:
        progress, message = latest if latest is not None else (None, None)
        try:
            with write_session(self.engine) as session:
                return queue.heartbeat(
                    session, job_id, self.name, progress=progress, message=message, pid=pid, node=node
                )
        except SQLAlchemyError:
            log.exception("heartbeat of job %s failed", job_id)
            return queue.Signal.CONTINUE

    def _record(self, job: Job, outcome: Outcome, path: Path) -> None:
        try:
            what, done = self._store(job, outcome)
        except SQLAlchemyError as exc:  # e.g. a result the tables cannot hold: the job fails, once
            log.exception("job %s: recording its outcome failed", job.id)
            error = f"recording the outcome failed: {type(exc).__name__}: {str(exc).splitlines()[0]}"
            with write_session(self.engine) as session:
                done = crud.fail_job(session, row_id(job), self.name, error, traceback.format_exc())
            what = f"failed: {error}"
        append_log(path, what if done is not None else f"{what} (not recorded: no longer this worker's job)")
        log.info("job %s %s", job.id, what)

    def _store(self, job: Job, outcome: Outcome) -> tuple[str, Job | None]:
        job_id = row_id(job)
        with write_session(self.engine) as session:
            if outcome.ok:
                return "succeeded", crud.finish_job(session, job_id, self.name, outcome.result or {})
            if outcome.error == "cancelled":
                done = crud.fail_job(
                    session, job_id, self.name, "cancelled by request", status=JobStatus.CANCELLED
                )
                return "cancelled; its process is gone", done
            done = crud.fail_job(session, job_id, self.name, outcome.error or "failed", outcome.traceback)
            return f"failed: {outcome.error}", done


# --- processes --------------------------------------------------------------------------------


def worker_name(slot: int | None = None) -> str:
    base = f"{socket.gethostname()}:{os.getpid()}"
    return base if slot is None else f"{base}/{slot}"


def process_main(settings: Settings, slots: int) -> None:
    """A worker process: ``slots`` workers sharing one executor, until SIGTERM (the pool's stop)
    or until the process that started it is gone.

    Stopping is a signal, not a shared ``multiprocessing.Event``: a worker killed with -9 while it
    waits on such an event leaves its condition's counters behind, and ``set()`` then blocks
    everyone else forever."""
    stop = threading.Event()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a terminal's Ctrl-C reaches the service, which stops us
    # blocked since the pool started this process (_sigint_blocked): a Ctrl-C that came while it
    # was importing is pending, and ignoring it first drops it
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    threading.Thread(target=_stop_when_orphaned, args=(os.getppid(), stop), daemon=True).start()
    _configure_logging()
    engine = make_engine(settings.database_url)
    init_db(engine)
    executor = make_executor(settings)
    try:
        if slots == 1:
            Worker(engine, settings, executor, worker_name()).run(stop)
            return
        threads = [
            threading.Thread(target=Worker(engine, settings, executor, worker_name(i)).run, args=(stop,))
            for i in range(slots)
        ]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        executor.close()


@contextmanager
def _sigint_blocked() -> Iterator[None]:
    """SIGINT blocked in this thread while a worker process starts. A terminal's Ctrl-C reaches
    the whole process group, the workers too, and a worker spends its first seconds importing
    (torch, the pipeline) before ``process_main`` can ignore it: it would die there with a
    ``KeyboardInterrupt`` traceback. The child inherits the mask through fork and exec, so the
    signal waits until ``process_main`` ignores it; the service stops the workers itself.

    Only this thread's mask changes: the service's own Ctrl-C still reaches it (another thread
    takes it, or it waits the few milliseconds of ``start()``)."""
    resource_tracker.ensure_running()  # launching it unblocks SIGINT in the calling thread
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


@dataclass
class _Slot:
    process: mp.process.BaseProcess
    started: float
    backoff: float = 0.0
    """Seconds the last restart waited."""
    restart_at: float | None = None


def _stop_when_orphaned(parent: int, stop: threading.Event) -> None:
    """A service killed outright leaves its workers behind; they stop (re-queueing their jobs)."""
    while os.getppid() == parent and not stop.is_set():
        time.sleep(1.0)
    if not stop.is_set():
        log.warning("the service (pid %s) is gone; stopping", parent)
        stop.set()


class WorkerPool:
    """The worker processes of a service; a process that dies (not one that was told to stop,
    which exits with 0) is replaced."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self._ctx = mp.get_context("spawn")
        self._stop = threading.Event()
        ray = settings.executor == "ray"
        self._shape = (1, settings.workers) if ray else (settings.workers, 1)  # (processes, slots)
        self._slots: list[_Slot] = []
        self._monitor: threading.Thread | None = None

    def start(self) -> None:
        n, _ = self._shape
        self._slots = [_Slot(self._spawn(i), time.monotonic()) for i in range(n)]
        self._monitor = threading.Thread(target=self._watch, daemon=True, name="worker-pool")
        self._monitor.start()

    def _spawn(self, i: int) -> mp.process.BaseProcess:
        p = self._ctx.Process(
            target=process_main, args=(self.settings, self._shape[1]), name=f"lbw-worker-{i}"
        )
        with _sigint_blocked():
            p.start()
        log.info("worker process %s started (pid %s)", i, p.pid)
        return p

    def _watch(self) -> None:
        """Replace dead worker processes; one that keeps dying at start waits longer each time."""
        while not self._stop.wait(1.0):
            now = time.monotonic()
            for i, slot in enumerate(self._slots):
                if slot.process.is_alive() or self._stop.is_set():
                    continue
                if slot.process.exitcode in (0, -signal.SIGTERM):  # told to stop (e.g. a group SIGTERM)
                    continue
                if slot.restart_at is None:
                    quick = now - slot.started < RESTART_QUICK_S
                    slot.backoff = min(max(2 * slot.backoff, 1.0), RESTART_MAX_S) if quick else 0.0
                    slot.restart_at = now + slot.backoff
                    log.warning(
                        "worker process %s (pid %s) died with code %s; restarting it in %.0f s",
                        i,
                        slot.process.pid,
                        slot.process.exitcode,
                        slot.backoff,
                    )
                if now >= slot.restart_at:
                    self._slots[i] = _Slot(self._spawn(i), now, slot.backoff)

    def pids(self) -> list[int]:
        return [s.process.pid for s in self._slots if s.process.is_alive() and s.process.pid is not None]

    def alive(self) -> int:
        return sum(s.process.is_alive() for s in self._slots) * self._shape[1]

    def stop(self, timeout: float = 15.0) -> None:
        """Stop the workers: their running jobs are killed and re-queued for the next start."""
        self._stop.set()
        deadline = time.monotonic() + timeout
        if self._monitor is not None:
            self._monitor.join(2)
        for p in (s.process for s in self._slots):
            if p.is_alive():
                p.terminate()  # SIGTERM: the worker kills its job, re-queues it and exits
        for p in (s.process for s in self._slots):
            p.join(max(deadline - time.monotonic(), 0.1))
            if p.is_alive():
                log.warning("worker pid %s did not stop in time; killing it", p.pid)
                p.kill()
                p.join(5)


def _configure_logging() -> None:
    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s %(levelname)s %(processName)s %(name)s: %(message)s"
    )


def main(argv: list[str] | None = None) -> None:
    """``python -m backend.worker [--workers N]``: a pool of workers without the API."""
    parser = argparse.ArgumentParser(description="LbW Lab workers (no API)")
    parser.add_argument("--workers", type=int, default=None, help="processes (local) or Ray slots")
    args = parser.parse_args(argv)
    _configure_logging()
    settings = get_settings()
    if args.workers is not None:
        settings = settings.model_copy(update={"workers": args.workers})
    init_db(make_engine(settings.database_url))
    pool = WorkerPool(settings)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    signal.signal(signal.SIGINT, lambda *_: done.set())
    pool.start()
    done.wait()
    pool.stop()


if __name__ == "__main__":
    main()
