"""The API tests' app: the real app on each database, two therapists, one patient of the first."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from functools import cache
from pathlib import Path
from unittest import mock

import pytest
from fastapi.testclient import TestClient

from backend.core import security
from backend.core.config import Settings
from backend.main import create_app
from backend.services.users import create_user
from tests.api.helpers import PASSWORD, PATIENT, SECRET
from tests.databases import migrated_sqlite

#: settings every in-process test app shares (none today: the live view needs no ports)
TEST_SETTINGS: dict[str, object] = {}


@cache
def _hash_of(password: str) -> str:
    """One real argon2id hash of each fixture password for the whole test process: the two
    users of every test's app are made with it instead of hashing twice more (~0.3 s a test
    here). Logging in verifies it for real; a password a test sets is hashed for real."""
    return security.hash_password(password)


Ctx = tuple[TestClient, dict[str, dict[str, str]], int]


@contextmanager
def app_context(database_url: str, data_dir: Path, cache: Path) -> Iterator[Ctx]:
    """The real app on ``database_url`` (an empty database), with two therapists signed in
    (``t1``, ``t2``) and one patient of the first. ``cache``: where the migrated SQLite
    template of this test process lives."""
    if database_url.startswith("sqlite"):
        migrated_sqlite(database_url, cache)
    app = create_app(
        Settings(
            DATABASE_URL=database_url,
            SECRET_KEY=SECRET,
            DATA_DIR=data_dir,
            **TEST_SETTINGS,  # type: ignore[arg-type]
        )
    )
    with TestClient(app) as c:
        with (
            app.state.sessionmaker() as db,
            mock.patch("backend.services.users.hash_password", _hash_of),
        ):
            for email in ("t1@c.example", "t2@c.example"):
                create_user(db, email, PASSWORD, "therapist")
            db.commit()
        h = {}
        for name in ("t1", "t2"):
            tok = c.post(
                "/api/v1/auth/token",
                data={"username": f"{name}@c.example", "password": PASSWORD},
            )
            h[name] = {"Authorization": f"Bearer {tok.json()['access_token']}"}
        pid = c.post("/api/v1/patients", json=PATIENT, headers=h["t1"]).json()["id"]
        yield c, h, pid


@pytest.fixture
def ctx(
    database_url: str, tmp_path: Path, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Ctx]:
    with app_context(database_url, tmp_path, tmp_path_factory.getbasetemp()) as c:
        yield c
