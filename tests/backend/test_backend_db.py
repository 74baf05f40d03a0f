"""The database engine and schema creation."""

from __future__ import annotations

import multiprocessing as mp
import sqlite3

from backend import models  # noqa: F401  (imported before forking: the children start at once)
from backend.db import init_db, make_engine


def _init(url: str) -> None:
    engine = make_engine(url)
    init_db(engine)
    engine.dispose()


def test_processes_that_start_at_once_create_the_schema_once(tmp_path) -> None:
    """The API and the workers (docker-compose starts them together) each call ``init_db`` on a
    new file; with "is the table there?" and "create it" in separate transactions one of them
    died with "table job already exists" or "database is locked" in about one start in ten."""
    fork = mp.get_context("fork")
    for trial in range(10):
        db = tmp_path / f"lbw-{trial}.db"
        procs = [fork.Process(target=_init, args=(f"sqlite:///{db}",)) for _ in range(4)]
        for p in procs:
            p.start()
        for p in procs:
            p.join(60)
        assert [p.exitcode for p in procs] == [0] * 4, f"trial {trial}"
        with sqlite3.connect(db) as conn:
            names = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
            counters = conn.execute("SELECT topic, n FROM change_counter").fetchall()
        assert {"job", "jobdep", "ablation", "benchresult", "episode", "change_counter"} <= names
        assert counters == [("results", 0)]
