"""The API tests' app: the real app on each database, two therapists, one patient of the first."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from backend.core.config import Settings
from backend.main import create_app
from backend.services.users import create_user
from tests.api.helpers import PASSWORD, PATIENT, SECRET

#: settings every in-process test app shares (none today: the live view needs no ports)
TEST_SETTINGS: dict[str, object] = {}


@pytest.fixture
def ctx(
    database_url: str, tmp_path: Path
) -> Iterator[tuple[TestClient, dict[str, dict[str, str]], int]]:
    app = create_app(
        Settings(
            DATABASE_URL=database_url,
            SECRET_KEY=SECRET,
            DATA_DIR=tmp_path,
            **TEST_SETTINGS,  # type: ignore[arg-type]
        )
    )
    with TestClient(app) as c:
        with app.state.sessionmaker() as db:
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
