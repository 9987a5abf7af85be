"""The service skeleton through the real app."""

from __future__ import annotations

import uuid
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

from backend import __version__, native
from backend.core.config import Settings
from backend.main import create_app
from tests.databases import POSTGRES_ADMIN_URL


def test_health_reports_status_and_version(database_url: str) -> None:
    settings = Settings(DATABASE_URL=database_url, CLINIC_TIME_ZONE="Europe/Paris")
    with TestClient(create_app(settings)) as client:
        r = client.get("/api/v1/health")
    assert r.status_code == 200
    assert r.json() == {
        "status": "ok",
        "version": __version__,
        "compiled_loop": native.status().active,
        "viewer_url": f"/viewer/rerun-{__import__('rerun').__version__}",
        "clinic_time_zone": "Europe/Paris",  # the dashboard shows every time in it
    }
    assert __version__ == "0.1.0"


def test_a_clinic_time_zone_the_service_does_not_know_stops_it_with_words() -> None:
    with pytest.raises(ValidationError, match="CLINIC_TIME_ZONE must be a time zone's IANA"):
        Settings(CLINIC_TIME_ZONE="Mars/Olympus_Mons")
    assert Settings(CLINIC_TIME_ZONE=" UTC ").clinic_zone.key == "UTC"


def test_openapi_docs_served(database_url: str) -> None:
    with TestClient(create_app(Settings(DATABASE_URL=database_url))) as client:
        docs = client.get("/docs")
        schema = client.get("/api/v1/openapi.json")
    assert docs.status_code == 200
    assert "swagger" in docs.text.lower()
    assert schema.status_code == 200
    assert "/api/v1/health" in schema.json()["paths"]


def test_unknown_route_is_a_clear_404(database_url: str) -> None:
    with TestClient(create_app(Settings(DATABASE_URL=database_url))) as client:
        r = client.get("/api/v1/nope")
    assert r.status_code == 404
    assert r.json() == {"detail": "no route /api/v1/nope"}


def test_health_is_503_when_the_database_goes_away(tmp_path: Path) -> None:
    admin = create_engine(POSTGRES_ADMIN_URL, isolation_level="AUTOCOMMIT")
    name = f"reachassist_gone_{uuid.uuid4().hex[:8]}"
    with admin.connect() as conn:
        conn.execute(text(f'CREATE DATABASE "{name}"'))
    url = make_url(POSTGRES_ADMIN_URL).set(database=name).render_as_string(hide_password=False)
    try:
        with TestClient(create_app(Settings(DATABASE_URL=url, DATA_DIR=tmp_path))) as client:
            assert client.get("/api/v1/health").status_code == 200
            with admin.connect() as conn:
                conn.execute(text(f'DROP DATABASE "{name}" WITH (FORCE)'))
            r = client.get("/api/v1/health")
            assert r.status_code == 503
            assert r.json()["status"] == "unavailable" and "database" in r.json()["detail"]
    finally:
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


def test_a_write_that_waits_too_long_for_the_database_is_503_and_writes_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A SQLite write that cannot get the database's lock within the busy timeout (another
    writer holding it on a loaded host: the soak met it once, as a 500) answers 503 with
    Retry-After, a short message, nothing written; asked again once the lock is free, it
    goes through."""
    import sqlite3

    from backend.core import db as core_db
    from tests.api.conftest import app_context
    from tests.api.helpers import PATIENT

    monkeypatch.setattr(core_db, "SQLITE_BUSY_TIMEOUT_S", 0.3)
    path = tmp_path / "reachassist.db"
    with app_context(f"sqlite:///{path}", tmp_path, tmp_path / "cache") as (client, h, _):
        other = sqlite3.connect(path, isolation_level=None)
        other.execute("BEGIN IMMEDIATE")  # another writer holds the lock
        try:
            r = client.post("/api/v1/patients", json={**PATIENT, "mrn": "BUSY-1"}, headers=h["t1"])
        finally:
            other.execute("ROLLBACK")
            other.close()
        assert r.status_code == 503, r.text
        assert r.headers["Retry-After"] == "1" and "try again" in r.json()["detail"]
        assert len(r.content) < 200
        listed = client.get("/api/v1/patients?q=BUSY-1", headers=h["t1"]).json()
        assert listed["total"] == 0, listed
        again = client.post("/api/v1/patients", json={**PATIENT, "mrn": "BUSY-1"}, headers=h["t1"])
        assert again.status_code == 201, again.text
        assert client.get("/api/v1/patients?q=BUSY-1", headers=h["t1"]).json()["total"] == 1
