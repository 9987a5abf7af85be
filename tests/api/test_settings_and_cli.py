"""Settings from the environment / .env, migrations, and the CLI entry points."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import httpx
import pytest
from pydantic import ValidationError
from sqlalchemy import inspect, text

from backend.core.config import Settings
from backend.core.db import make_engine, upgrade_database
from backend.services.demo import DEMO_EMAIL, DEMO_PASSWORD
from tests.api.helpers import PRODUCTION_KEY
from tests.serving import Server

ROOT = Path(__file__).resolve().parents[2]
HEAD = "0011_trial_assistance_pct"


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
    monkeypatch.setenv("SECRET_KEY", PRODUCTION_KEY)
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


def test_the_demo_patients_of_an_older_database_are_linked_to_their_profiles(
    database_url: str,
) -> None:
    """Migration 0006 links DEMO-Pxx (demo data made before it) to the cohort entry Pxx."""
    settings = Settings(DATABASE_URL=database_url)
    upgrade_database(settings, "0005_trial_measures")
    engine = make_engine(settings)
    with engine.begin() as conn:
        uid = conn.execute(
            text(
                'insert into "user" (email, full_name, role, hashed_password, is_active, '
                "created_at) values ('o@x.example', 'O', 'therapist', 'x', true, "
                "CURRENT_TIMESTAMP) returning id"
            )
        ).scalar()
        for mrn in ("DEMO-P05", "CLINIC-7"):
            conn.execute(
                text(
                    "insert into patient (mrn, display_name, birth_year, sex, weight_kg, "
                    "height_cm, affected_side, diagnosis, onset_months, therapist_id, "
                    "created_at, updated_at) values (:mrn, 'X', 1960, 'male', 70, 170, "
                    "'left', '', 0, :uid, CURRENT_TIMESTAMP, CURRENT_TIMESTAMP)"
                ),
                {"mrn": mrn, "uid": uid},
            )
    upgrade_database(settings)
    with engine.connect() as conn:
        rows = dict(conn.execute(text("select mrn, sim_profile from patient")).all())
    engine.dispose()
    assert rows == {"DEMO-P05": "P05", "CLINIC-7": None}


def test_sqlite_pragmas_and_parent_folder(tmp_path: Path) -> None:
    settings = Settings(DATABASE_URL=f"sqlite:///{tmp_path / 'sub' / 'ra.db'}")
    upgrade_database(settings)
    engine = make_engine(settings)
    with engine.connect() as conn:
        assert conn.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert conn.execute(text("PRAGMA synchronous")).scalar() == 2  # FULL
        assert conn.execute(text("PRAGMA foreign_keys")).scalar() == 1
    engine.dispose()


def test_reachassist_serve_runs_the_service(tmp_path: Path) -> None:
    server = Server(tmp_path, {"DATA_DIR": str(tmp_path)})
    try:
        assert server.wait_healthy().json()["status"] == "ok"
        assert (tmp_path / "reachassist.db").exists()  # migrated on start
        # without --demo there are no users
        r = httpx.post(
            f"{server.base}/api/v1/auth/token",
            data={"username": DEMO_EMAIL, "password": DEMO_PASSWORD},
        )
        assert r.status_code == 401
    finally:
        server.stop()


def test_serve_demo_creates_the_demo_therapist_and_cohort_once(tmp_path: Path) -> None:
    env = {"DATA_DIR": str(tmp_path)}
    server = Server(tmp_path, env, ["--demo"])
    try:
        server.wait_healthy()
        h = server.login(DEMO_EMAIL, DEMO_PASSWORD)
        page = httpx.get(f"{server.base}/api/v1/patients?limit=100", headers=h).json()
        mrns = sorted(p["mrn"] for p in page["items"])
        from backend.sim.cohort import seed1_cases

        cases = [f"DEMO-{c.id}" for c in seed1_cases()]  # seed 1's case studies (Table 8)
        assert mrns == sorted([f"DEMO-P{i:02d}" for i in range(1, 16)] + cases)
        # each linked to the virtual patient it was made from (its sessions preselect it)
        assert all(p["sim_profile"] == p["mrn"].removeprefix("DEMO-") for p in page["items"])
    finally:
        out = server.output()
    assert DEMO_EMAIL in out and DEMO_PASSWORD in out  # the credentials are printed
    again = Server(tmp_path, env, ["--demo"])
    try:
        again.wait_healthy()
    finally:
        out2 = again.output()
    assert "users already" in out2 and DEMO_PASSWORD not in out2


def test_demo_data_is_refused_in_production(tmp_path: Path) -> None:
    env = {
        **os.environ,
        "DATA_DIR": str(tmp_path),
        "ENVIRONMENT": "production",
        "SECRET_KEY": PRODUCTION_KEY,
    }
    env.pop("DATABASE_URL", None)
    out = subprocess.run(
        [sys.executable, "-m", "backend.cli", "db", "demo"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
    )
    assert out.returncode == 2 and "production" in out.stderr
    assert not (tmp_path / "reachassist.db").exists()  # refused before touching a database


def test_serve_demo_is_refused_in_production(tmp_path: Path) -> None:
    env = {**os.environ, "DATA_DIR": str(tmp_path), "ENVIRONMENT": "production"}
    env["SECRET_KEY"] = PRODUCTION_KEY
    env.pop("DATABASE_URL", None)
    out = subprocess.run(
        [sys.executable, "-m", "backend.cli", "serve", "--demo", "--port", "1"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=120,
    )
    assert out.returncode == 2 and "refused" in out.stderr and "production" in out.stderr
    assert not (tmp_path / "reachassist.db").exists()  # before any database is touched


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


def test_production_answers_carry_strict_transport_security(tmp_path: Path) -> None:
    from fastapi.testclient import TestClient

    from backend.main import create_app

    for env, want in (("production", True), ("development", False)):
        settings = Settings(
            DATABASE_URL=f"sqlite:///{tmp_path / (env + '.db')}",
            DATA_DIR=tmp_path / env,
            ENVIRONMENT=env,
            SECRET_KEY=PRODUCTION_KEY,
        )
        with TestClient(create_app(settings)) as c:
            for path in ("/api/v1/health", "/", "/api/v1/auth/me"):
                hsts = c.get(path).headers.get("strict-transport-security")
                assert (hsts == "max-age=31536000; includeSubDomains") is want, (env, path, hsts)
