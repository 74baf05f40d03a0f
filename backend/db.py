"""The database engine: SQLite in WAL mode with a busy timeout, built in one factory.

Transactions are begun by us, not by the sqlite3 driver (SQLAlchemy's recipe for pysqlite), so
that a writing session can ``BEGIN IMMEDIATE``: it takes the write lock up front and waits on
``busy_timeout`` instead of failing when another process wrote since its snapshot. Reading sessions
``BEGIN`` deferred and never block writers (WAL).
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TypeVar

from sqlalchemy import Connection, Engine, event, text
from sqlalchemy import inspect as sa_inspect
from sqlalchemy.engine import make_url
from sqlalchemy.pool import NullPool, StaticPool
from sqlalchemy.schema import CreateColumn
from sqlmodel import Session, SQLModel, create_engine

from backend.errors import NotFound

T = TypeVar("T", bound=SQLModel)
log = logging.getLogger(__name__)

BUSY_TIMEOUT_MS = 30_000
"""How long a statement waits for another writer's lock [ms]."""


def make_engine(url: str) -> Engine:
    """An engine for ``url``; SQLite files get WAL, a busy timeout and foreign keys."""
    parsed = make_url(url)
    if parsed.get_backend_name() != "sqlite":
        return create_engine(url, pool_pre_ping=True)
    database = parsed.database
    memory = database in (None, "", ":memory:")
    if database and not memory:
        Path(database).parent.mkdir(parents=True, exist_ok=True)
    # A file gets a connection per session (opening one costs ~0.1 ms): a bounded pool deadlocks
    # when every server thread waits for a connection that a finished request has yet to return.
    engine = create_engine(
        url,
        connect_args={"check_same_thread": False, "timeout": BUSY_TIMEOUT_MS / 1000},
        poolclass=StaticPool if memory else NullPool,
    )

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_conn, _record) -> None:  # type: ignore[no-untyped-def]
        dbapi_conn.isolation_level = None  # we emit BEGIN ourselves (see _on_begin)
        cursor = dbapi_conn.cursor()
        if not memory:  # WAL is a property of the file: set once, then every connection sees it
            if cursor.execute("PRAGMA journal_mode").fetchone()[0] != "wal":
                cursor.execute("PRAGMA journal_mode=WAL")
            cursor.execute("PRAGMA synchronous=NORMAL")
        cursor.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn) -> None:  # type: ignore[no-untyped-def]
        immediate = conn.get_execution_options().get("sqlite_immediate", False)
        conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")

    return engine


RESULTS_TOPIC = "results"
"""The change counter of what ``GET /api/results`` reads: bench results, ablations, and which
jobs (keys) belong to which ablation; not job progress or heartbeats."""

_CHANGE_COUNTERS = [
    "CREATE TABLE IF NOT EXISTS change_counter (topic TEXT PRIMARY KEY, n INTEGER NOT NULL)",
    f"INSERT OR IGNORE INTO change_counter (topic, n) VALUES ('{RESULTS_TOPIC}', 0)",
    *(
        f"CREATE TRIGGER IF NOT EXISTS {table}_{op}_bumps_{RESULTS_TOPIC} AFTER {op}{columns} "
        f"ON {table} BEGIN UPDATE change_counter SET n = n + 1 WHERE topic = '{RESULTS_TOPIC}'; END"
        for table, ops in [
            ("benchresult", ("INSERT", "UPDATE", "DELETE")),
            ("ablation", ("INSERT", "UPDATE", "DELETE")),
            ("job", ("INSERT", "UPDATE", "DELETE")),
        ]
        for op in ops
        for columns in [" OF key, ablation_id" if (table, op) == ("job", "UPDATE") else ""]
    ),
]


def init_db(engine: Engine) -> None:
    """Create the tables that are missing, add the columns that an existing table lacks (the schema
    is small and additive: a file made by an older version keeps working, see ``add_columns``) and,
    on SQLite, the change counters the read cache asks whether an answer is still current (triggers
    bump them in the writing transaction, so no writer can forget to). On SQLite it is one ``BEGIN
    IMMEDIATE`` transaction: the API and workers that start at once against a new file
    (docker-compose) would otherwise race between "is the table there?" and "create it" (seen:
    "table job already exists", "database is locked")."""
    from backend import models  # noqa: F401  (registers the tables)

    if engine.dialect.name != "sqlite":
        with engine.begin() as conn:
            SQLModel.metadata.create_all(conn)
            add_columns(conn)
        return
    with engine.execution_options(sqlite_immediate=True).begin() as conn:
        SQLModel.metadata.create_all(conn)
        add_columns(conn)
        for statement in _CHANGE_COUNTERS:
            conn.execute(text(statement))


def add_columns(conn: Connection) -> list[str]:
    """``ALTER TABLE ... ADD COLUMN`` for every model column that an existing table lacks (one made
    by an older version); returns ``table.column`` of those added. A new column must be nullable or
    have a server default, so that the rows already there get a value."""
    inspector = sa_inspect(conn)
    added = []
    for table in SQLModel.metadata.tables.values():
        if not inspector.has_table(table.name):
            continue
        present = {c["name"] for c in inspector.get_columns(table.name)}
        for column in table.columns:
            if column.name in present:
                continue
            if not column.nullable and column.server_default is None:
                raise RuntimeError(
                    f"column {table.name}.{column.name} is missing from the database and has no "
                    "default for the rows already there: give it a server_default"
                )
            ddl = CreateColumn(column).compile(dialect=conn.dialect)
            conn.execute(text(f"ALTER TABLE {table.name} ADD COLUMN {ddl}"))
            added.append(f"{table.name}.{column.name}")
    if added:
        log.info("database: added columns %s", ", ".join(added))
    return added


def get_row(session: Session, table: type[T], row_id: int, what: str) -> T:
    """The row of ``table`` with id ``row_id``; ``NotFound`` (a 404) naming it as ``what``."""
    row = session.get(table, row_id)
    if row is None:
        raise NotFound(what, row_id)
    return row


@contextmanager
def write_session(engine: Engine) -> Iterator[Session]:
    """One write transaction: committed when the block ends, rolled back on an exception."""
    with Session(engine.execution_options(sqlite_immediate=True), expire_on_commit=False) as session:
        with session.begin():
            yield session


@contextmanager
def read_session(engine: Engine) -> Iterator[Session]:
    """One read transaction (a consistent snapshot; never blocks writers)."""
    with Session(engine, expire_on_commit=False) as session:
        with session.begin():
            yield session
