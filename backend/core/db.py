"""Database engine and migrations (tables arrive with issue 5)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from sqlalchemy import Engine, Select, create_engine, event
from sqlalchemy.engine import make_url

from backend.core.config import Settings

ROOT = Path(__file__).resolve().parents[2]
#: a SELECT of any columns, for a function that narrows one and gives back the same kind
AnySelect = TypeVar("AnySelect", bound="Select[*tuple[Any, ...]]")


#: the request engine's pool: one connection for each of the server's worker threads (anyio's
#: default limit, 40), so a request never waits for a connection another holds
REQUEST_POOL = {"pool_size": 10, "max_overflow": 30, "pool_timeout": 10.0}
#: the session writers' own engine: never shared with requests
WRITER_POOL = {"pool_size": 4, "max_overflow": 28, "pool_timeout": 30.0}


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
            url, connect_args={"check_same_thread": False}, hide_parameters=True, **pool
        )

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_conn, _record):  # type: ignore[no-untyped-def]
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA synchronous=FULL")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.close()

        return engine
    return create_engine(url, pool_pre_ping=True, hide_parameters=True, **pool)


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
