"""Settings from the environment / .env, migrations, and the CLI entry points."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from pydantic import ValidationError
from sqlalchemy import inspect, text

from backend.core.config import Settings
from backend.core.db import make_engine, upgrade_database

ROOT = Path(__file__).resolve().parents[2]
HEAD = "0002"


def test_defaults_use_embedded_sqlite(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.chdir(tmp_path)
    for var in ("DATABASE_URL", "DATA_DIR", "ENVIRONMENT", "SECRET_KEY"):
        monkeypatch.delenv(var, raising=False)
    s = Settings()
    assert s.environment == "development"
    assert s.sqlalchemy_url == f"sqlite:///{tmp_path / 'data' / 'reachassist.db'}"


def test_env_file_and_environment(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("DATABASE_URL", raising=False)
    (tmp_path / ".env").write_text("DATABASE_URL=sqlite:///from-env-file.db\nDATA_DIR=store\n")
    assert Settings().sqlalchemy_url == "sqlite:///from-env-file.db"
    monkeypatch.setenv("DATABASE_URL", "postgresql+psycopg://u@h/db")
    s = Settings()
    assert s.sqlalchemy_url == "postgresql+psycopg://u@h/db"
    assert s.data_dir == Path("store")


def test_production_refuses_default_secret(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ENVIRONMENT", "production")
    monkeypatch.delenv("SECRET_KEY", raising=False)
    with pytest.raises(ValidationError, match="SECRET_KEY"):
        Settings()
    monkeypatch.setenv("SECRET_KEY", "x" * 40)
    assert Settings().environment == "production"
    monkeypatch.setenv("ENVIRONMENT", "staging")
    with pytest.raises(ValidationError):
        Settings()


def test_migrations_apply(database_url: str) -> None:
    settings = Settings(DATABASE_URL=database_url)
    upgrade_database(settings)
    upgrade_database(settings)  # idempotent
    engine = make_engine(settings)
    with engine.connect() as conn:
        assert conn.execute(text("select version_num from alembic_version")).scalar() == HEAD
    assert "alembic_version" in inspect(engine).get_table_names()
    engine.dispose()


def test_sqlite_pragmas_and_parent_folder(tmp_path: Path) -> None:
    settings = Settings(DATABASE_URL=f"sqlite:///{tmp_path / 'sub' / 'ra.db'}")
    upgrade_database(settings)
    engine = make_engine(settings)
    with engine.connect() as conn:
        assert conn.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert conn.execute(text("PRAGMA synchronous")).scalar() == 2  # FULL
        assert conn.execute(text("PRAGMA foreign_keys")).scalar() == 1
    engine.dispose()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_reachassist_serve_runs_the_service(tmp_path: Path) -> None:
    port = _free_port()
    env = {**os.environ, "DATA_DIR": str(tmp_path), "ENVIRONMENT": "development"}
    env.pop("DATABASE_URL", None)
    exe = Path(sys.executable).with_name("reachassist")
    proc = subprocess.Popen(
        [str(exe), "serve", "--host", "127.0.0.1", "--port", str(port)],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                r = httpx.get(f"http://127.0.0.1:{port}/api/v1/health", timeout=1)
                break
            except httpx.TransportError:
                assert proc.poll() is None, proc.stdout.read().decode() if proc.stdout else ""
                assert time.monotonic() < deadline, "service did not start in 30 s"
                time.sleep(0.2)
        assert r.json()["status"] == "ok"
        assert (tmp_path / "reachassist.db").exists()  # migrated on start
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_cli_help_lists_commands() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "backend.cli", "--help"],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    ).stdout
    assert "serve" in out
    assert "db" in out
