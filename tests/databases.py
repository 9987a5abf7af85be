"""Database fixtures: every DB-backed test runs on SQLite and on a real PostgreSQL."""

from __future__ import annotations

import os
import sqlite3
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

POSTGRES_ADMIN_URL = os.environ.get(
    "TEST_POSTGRES_URL", "postgresql+psycopg://postgres:postgres@127.0.0.1:5432/postgres"
)


@contextmanager
def fresh_database(kind: str, tmp_path: Path) -> Iterator[str]:
    """A fresh, empty database URL: a SQLite file, or a new PostgreSQL database (dropped after)."""
    if kind == "sqlite":
        yield f"sqlite:///{tmp_path / 'reachassist.db'}"
        return
    admin = create_engine(POSTGRES_ADMIN_URL, isolation_level="AUTOCOMMIT")
    name = f"reachassist_test_{uuid.uuid4().hex[:12]}"
    try:
        with admin.connect() as conn:
            conn.execute(text(f'CREATE DATABASE "{name}"'))
    except Exception as exc:  # no skip: make test starts PostgreSQL, so this is a failure
        pytest.fail(f"PostgreSQL at {make_url(POSTGRES_ADMIN_URL).host} unavailable: {exc}")
    try:
        yield make_url(POSTGRES_ADMIN_URL).set(database=name).render_as_string(hide_password=False)
    finally:
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


_MIGRATED: dict[str, Path] = {}


def migrated_sqlite(url: str, cache: Path) -> None:
    """Make the (absent or empty) SQLite file of ``url`` a copy of a database migrated to head.
    The template is migrated once per test process, under ``cache``, and copied with SQLite's
    backup API: ~5 ms instead of the ~0.35 s of running the migrations. The app still runs
    ``upgrade_database`` at start-up, which finds nothing to do. PostgreSQL gains nothing from
    a template database here (copying one took as long as migrating), so it migrates."""
    from backend.core.config import Settings
    from backend.core.db import upgrade_database

    target = make_url(url).database
    assert url.startswith("sqlite") and target, url
    if "template" not in _MIGRATED:
        template = cache / "migrated-template.db"
        upgrade_database(Settings(DATABASE_URL=f"sqlite:///{template}", DATA_DIR=cache))
        _MIGRATED["template"] = template
    src, dst = sqlite3.connect(_MIGRATED["template"]), sqlite3.connect(target)
    try:
        src.backup(dst)
    finally:
        dst.close()
        src.close()


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """A fresh, empty database URL: a SQLite file, or a new PostgreSQL database (dropped after)."""
    with fresh_database(request.param, tmp_path) as url:
        yield url
