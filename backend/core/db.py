"""Database engine and migrations (tables arrive with issue 5)."""

from __future__ import annotations

import os
import threading
import weakref
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from sqlalchemy import Connection, Engine, Insert, Select, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import DeclarativeBase

from backend.core.config import Settings

ROOT = Path(__file__).resolve().parents[2]
#: a SELECT of any columns, for a function that narrows one and gives back the same kind
AnySelect = TypeVar("AnySelect", bound="Select[*tuple[Any, ...]]")


#: the request engine's pool: one connection for each of the server's worker threads (anyio's
#: default limit, 40), so a request never waits for a connection another holds
REQUEST_POOL = {"pool_size": 10, "max_overflow": 30, "pool_timeout": 10.0}
#: the session writers' own engine: never shared with requests
WRITER_POOL = {"pool_size": 4, "max_overflow": 28, "pool_timeout": 30.0}
#: how long a SQLite write waits for another connection's write to commit (pysqlite's default
#: is 5 s: on a busy host, 8 sessions recording and every read writing its audit row, a write
#: waited longer and its request failed); past it the request answers 503 (backend.main)
SQLITE_BUSY_TIMEOUT_S = 30.0


def make_engine(settings: Settings, pool: Mapping[str, float] | None = None) -> Engine:
    """Create an engine; SQLite gets WAL, ``synchronous=FULL`` and foreign keys on. Bound
    parameters never appear in its errors or logs (they hold patient data)."""
    pool = dict(REQUEST_POOL if pool is None else pool)
    url = make_url(settings.sqlalchemy_url)
    if url.get_backend_name() == "sqlite":
        if not url.database or url.database == ":memory:":
            pool = {}  # one connection, shared (SQLAlchemy's pool for an in-memory database)
        if url.database and url.database != ":memory:":
            Path(url.database).parent.mkdir(parents=True, exist_ok=True)
        engine = create_engine(
            url,
            connect_args={"check_same_thread": False, "timeout": SQLITE_BUSY_TIMEOUT_S},
            hide_parameters=True,
            **pool,
        )

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_conn, _record):  # type: ignore[no-untyped-def]
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA synchronous=FULL")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.close()

        sync = WalSync(Path(url.database) if url.database and url.database != ":memory:" else None)
        _WAL_SYNCS[engine] = sync

        @event.listens_for(engine, "checkin")
        def _synchronous_again(dbapi_conn, record):  # type: ignore[no-untyped-def]
            # a relaxed commit's connection back in the pool: its next commits wait for the
            # disk again, and its rows are flushed within WalSync's window
            if record.info.pop(_RELAXED, False):
                sync.committed()
                if dbapi_conn is not None:
                    dbapi_conn.execute("PRAGMA synchronous=FULL")

        return engine
    return create_engine(url, pool_pre_ping=True, hide_parameters=True, **pool)


def insert_unless_present(bind: Connection, table: type[DeclarativeBase], key: str) -> Insert:
    """An INSERT into ``table`` (a mapped class) that does nothing where a row with the same
    ``key`` (a unique column) exists already or is being inserted by another transaction (it
    waits for that one): the race-free half of a get-or-create, on SQLite and PostgreSQL
    (``ON CONFLICT DO NOTHING``). Add its ``.values(...)``."""
    if bind.dialect.name == "postgresql":
        from sqlalchemy.dialects.postgresql import insert as pg_insert

        return pg_insert(table).on_conflict_do_nothing(index_elements=[key])
    from sqlalchemy.dialects.sqlite import insert as sqlite_insert

    return sqlite_insert(table).on_conflict_do_nothing(index_elements=[key])


def upgrade_database(settings: Settings, revision: str = "head") -> None:
    """Apply the Alembic migrations up to ``revision``."""
    from alembic import command
    from alembic.config import Config

    cfg = Config(str(ROOT / "alembic.ini"))
    cfg.set_main_option("script_location", str(ROOT / "migrations"))
    cfg.set_main_option("sqlalchemy.url", settings.sqlalchemy_url.replace("%", "%%"))
    if make_url(settings.sqlalchemy_url).get_backend_name() == "sqlite":
        db = make_url(settings.sqlalchemy_url).database
        if db and db != ":memory:":
            Path(db).parent.mkdir(parents=True, exist_ok=True)
    command.upgrade(cfg, revision)


#: the most a power cut or an OS crash can take of the relaxed commits (:func:`relax_commit`):
#: SQLite's WAL is flushed by :class:`WalSync` this often; PostgreSQL's WAL writer flushes an
#: asynchronous commit within 3 x ``wal_writer_delay`` (200 ms by default)
SYNC_WINDOW_S = 0.5
#: a pooled connection's info key: its transaction was relaxed (SQLite: restore FULL at checkin)
_RELAXED = "reachassist.relaxed_commit"


def relax_commit(conn: Connection) -> None:
    """Let ``conn``'s transaction commit without waiting for the disk, if it has written
    nothing yet (SQLite cannot change it later): for a transaction whose only row will be a
    read's audit row (docs/security.md, "What is audited"). Committed all the same:
    visible at once, kept through a crash or kill -9 of the service; on the disk within
    :data:`SYNC_WINDOW_S` (SQLite, :class:`WalSync`) or 3 x ``wal_writer_delay`` (PostgreSQL's
    asynchronous commit), so a power cut or an OS crash can lose the audit rows of the reads
    answered in the last moments before it. The wait saved is an fsync a read (~0.6 ms of the
    service's CPU on this kind of machine: bench/README.md)."""
    name = conn.dialect.name
    if name == "postgresql":
        conn.exec_driver_sql("SET LOCAL synchronous_commit TO OFF")  # this transaction only
    elif name == "sqlite":
        # SQLite refuses the change inside a write transaction (pysqlite begins one at the
        # first write): a transaction that has written keeps its synchronous commit. The
        # pool's checkin sets FULL again.
        driver = conn.connection.driver_connection
        if driver is not None and not driver.in_transaction:
            conn.exec_driver_sql("PRAGMA synchronous=NORMAL")
            conn.info[_RELAXED] = True


class WalSync:
    """A SQLite database's write-ahead log flushed to the disk (fsync) within
    :data:`SYNC_WINDOW_S` of a relaxed commit (:func:`relax_commit`), by a thread of the
    service: one fsync for every relaxed commit of the window, instead of one each."""

    def __init__(self, database: Path | None) -> None:
        self.wal = None if database is None else Path(f"{database}-wal")
        self._dirty = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def committed(self) -> None:
        """A relaxed commit is done (its frames written to the log, not yet flushed)."""
        self._dirty = True

    def flush(self, *, always: bool = False) -> None:
        """fsync the log if a relaxed commit came since the last flush (``always``: anyway)."""
        if self.wal is None or not (self._dirty or always):
            return
        self._dirty = False  # before the fsync: a commit after it marks the next window
        try:
            fd = os.open(self.wal, os.O_RDONLY)
        except FileNotFoundError:  # no log (checkpointed and removed): nothing to flush
            return
        try:
            os.fsync(fd)
        finally:
            os.close(fd)

    def start(self) -> None:
        if self.wal is None or self._thread is not None:
            return
        self._thread = threading.Thread(target=self._run, name="wal-sync", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)
        self.flush()

    def _run(self) -> None:
        while not self._stop.wait(SYNC_WINDOW_S):
            try:
                self.flush()
            except OSError:  # a disk error: the next window tries again (SQLite reports it too)
                self._dirty = True


_WAL_SYNCS: weakref.WeakKeyDictionary[Engine, WalSync] = weakref.WeakKeyDictionary()


def wal_sync(engine: Engine) -> WalSync | None:
    """The :class:`WalSync` of a SQLite engine made by :func:`make_engine` (else None)."""
    return _WAL_SYNCS.get(engine)


def make_durable(engine: Engine) -> None:
    """Every commit made so far on ``engine``'s database on the disk, relaxed ones included
    (before an audit anchor is printed: an anchor must not name a row a power cut can take).
    SQLite: the log flushed; PostgreSQL: a synchronous commit that has a transaction id, which
    waits for the log up to its own record, after every earlier commit's."""
    if engine.dialect.name == "sqlite":
        url = engine.url
        if url.database and url.database != ":memory:":
            WalSync(Path(url.database)).flush(always=True)
    elif engine.dialect.name == "postgresql":
        with engine.begin() as conn:
            conn.exec_driver_sql("SET LOCAL synchronous_commit TO ON")
            conn.exec_driver_sql("SELECT txid_current()")
