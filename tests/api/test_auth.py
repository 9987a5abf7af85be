"""Log-in, tokens and the audit of log-ins, through the real app on both databases."""

from __future__ import annotations

from collections.abc import Iterator

import httpx
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from backend.core.config import Settings
from backend.core.security import create_access_token
from backend.main import create_app
from backend.models import AuditEvent
from backend.services.users import create_user

SECRET = "k" * 40


@pytest.fixture
def client(database_url: str) -> Iterator[TestClient]:
    app = create_app(Settings(DATABASE_URL=database_url, SECRET_KEY=SECRET))
    with TestClient(app) as c:
        with app.state.sessionmaker() as db:
            create_user(db, "therapist@clinic.example", "a-good-password-1", "therapist", "T. T.")
            db.commit()
        yield c


def login(client: TestClient, password: str = "a-good-password-1") -> httpx.Response:
    return client.post(
        "/api/v1/auth/token", data={"username": "therapist@clinic.example", "password": password}
    )


def test_login_and_me(client: TestClient) -> None:
    r = login(client)
    assert r.status_code == 200
    body = r.json()
    assert body["token_type"] == "bearer" and body["expires_in"] == 1800
    me = client.get("/api/v1/auth/me", headers={"Authorization": f"Bearer {body['access_token']}"})
    assert me.status_code == 200
    assert me.json() == {
        "id": me.json()["id"],
        "email": "therapist@clinic.example",
        "full_name": "T. T.",
        "role": "therapist",
        "is_active": True,
        "must_change_password": False,
    }


def test_wrong_password_is_a_clear_401_and_audited(client: TestClient) -> None:
    r = login(client, "not-the-password-1")
    assert r.status_code == 401
    assert r.json() == {"detail": "Incorrect e-mail or password"}
    login(client)
    with client.app.state.sessionmaker() as db:
        outcomes = db.scalars(
            select(AuditEvent.outcome).where(AuditEvent.action == "login").order_by(AuditEvent.id)
        ).all()
    assert outcomes == ["denied", "ok"]


@pytest.mark.parametrize(
    "header",
    [
        None,
        "Bearer not-a-token",
        f"Bearer {create_access_token('1', 'x' * 40)}",
        f"Bearer {create_access_token('1', SECRET, minutes=-1)}",
        f"Bearer {create_access_token('999', SECRET)}",
    ],
)
def test_no_bad_forged_expired_or_unknown_token_is_401(
    client: TestClient, header: str | None
) -> None:
    headers = {"Authorization": header} if header else {}
    r = client.get("/api/v1/auth/me", headers=headers)
    assert r.status_code == 401
    assert "detail" in r.json()


def test_repeated_failures_are_rate_limited(client: TestClient) -> None:
    for _ in range(5):
        assert login(client, "wrong-password-12").status_code == 401
    r = login(client)  # even the right password waits now
    assert r.status_code == 429
    assert "Too many" in r.json()["detail"]
