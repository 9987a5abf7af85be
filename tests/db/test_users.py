"""Users, passwords and tokens on both databases; the `reachassist users create` command."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import jwt
import pytest
from sqlalchemy import Engine, select
from sqlalchemy.orm import Session

from backend.core.config import Settings
from backend.core.db import make_engine, upgrade_database
from backend.core.security import (
    WeakPasswordError,
    create_access_token,
    decode_access_token,
    hash_password,
    verify_password,
)
from backend.models import AuditEvent, User
from backend.services.users import UserExistsError, authenticate, create_user

SECRET = "s" * 40


@pytest.fixture
def engine(database_url: str) -> Iterator[Engine]:
    settings = Settings(DATABASE_URL=database_url)
    upgrade_database(settings)
    eng = make_engine(settings)
    yield eng
    eng.dispose()


def test_argon2_hashes() -> None:
    h = hash_password("correct horse 7")
    assert h.startswith("$argon2id$")
    assert verify_password("correct horse 7", h)
    assert not verify_password("correct horse 8", h)
    assert not verify_password("x", "not a hash")


def test_tokens_expire_and_cannot_be_forged() -> None:
    token = create_access_token("42", SECRET, minutes=1)
    assert decode_access_token(token, SECRET)["sub"] == "42"
    with pytest.raises(jwt.InvalidSignatureError):
        decode_access_token(token, "t" * 40)
    expired = create_access_token("42", SECRET, minutes=-1)
    with pytest.raises(jwt.ExpiredSignatureError):
        decode_access_token(expired, SECRET)


def test_create_and_authenticate(engine: Engine) -> None:
    with Session(engine) as db:
        u = create_user(db, " Ther@Clinic.example ", "long-enough-1", "therapist", "A. B.")
        db.commit()
        assert u.email == "ther@clinic.example"
        assert u.hashed_password != "long-enough-1"
    with Session(engine) as db:
        assert authenticate(db, "ther@clinic.example", "long-enough-1") is not None
        assert authenticate(db, "ther@clinic.example", "wrong-password-1") is None
        assert authenticate(db, "nobody@clinic.example", "long-enough-1") is None
        with pytest.raises(UserExistsError):
            create_user(db, "THER@clinic.example", "long-enough-2", "admin")
        with pytest.raises(WeakPasswordError):
            create_user(db, "b@clinic.example", "short", "admin")
        with pytest.raises(ValueError, match="role"):
            create_user(db, "c@clinic.example", "long-enough-3", "janitor")


def test_cli_users_create_reads_the_password_from_stdin(tmp_path: Path) -> None:
    db = tmp_path / "ra.db"
    env = {**os.environ, "DATABASE_URL": f"sqlite:///{db}"}
    exe = str(Path(sys.executable).with_name("reachassist"))
    p = subprocess.run(
        [exe, "users", "create", "admin@clinic.example", "--role", "admin"],
        input="first-admin-pass-1\n",
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=False,
    )
    assert p.returncode == 0, p.stderr
    assert "created admin admin@clinic.example" in p.stdout
    assert "first-admin-pass-1" not in p.stdout + p.stderr
    again = subprocess.run(
        [exe, "users", "create", "admin@clinic.example", "--role", "admin"],
        input="first-admin-pass-1\n",
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=False,
    )
    assert again.returncode == 2 and "exists already" in again.stderr
    eng = make_engine(Settings(DATABASE_URL=f"sqlite:///{db}"))
    with Session(eng) as s:
        assert s.scalars(select(User.role)).all() == ["admin"]
        created = s.scalars(select(AuditEvent)).one()  # the refused second one wrote nothing
        assert (created.action, created.resource_type, created.user_id) == ("create", "user", None)
        assert created.detail["role"] == "admin" and created.detail["via"] == "command line"
    eng.dispose()


def test_cli_account_changes_revoke_the_users_tokens(tmp_path: Path) -> None:
    from backend.models import AuthToken
    from backend.services.tokens import issue_token

    url = f"sqlite:///{tmp_path / 'ra.db'}"
    settings = Settings(DATABASE_URL=url)
    upgrade_database(settings)
    eng = make_engine(settings)
    with Session(eng) as s:
        user = create_user(s, "t@clinic.example", "first-pass-word-1", "therapist")
        issue_token(s, user, SECRET, 30)
        s.commit()
    env = {**os.environ, "DATABASE_URL": url}
    exe = str(Path(sys.executable).with_name("reachassist"))

    def run(*args: str, stdin: str = "") -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [exe, "users", *args], input=stdin, capture_output=True, text=True, env=env, timeout=120
        )

    def state() -> tuple[bool, str, list[str | None]]:
        with Session(eng) as s:
            u = s.scalars(select(User)).one()
            reasons = s.scalars(select(AuthToken.revoked_reason).order_by(AuthToken.id)).all()
            return u.is_active, u.role, list(reasons)

    p = run("deactivate", "t@clinic.example")
    assert p.returncode == 0 and "1 token(s) revoked" in p.stdout, p.stderr
    assert state() == (False, "therapist", ["deactivated"])
    assert run("reactivate", "t@clinic.example").returncode == 0
    with Session(eng) as s:
        issue_token(s, s.scalars(select(User)).one(), SECRET, 30)
        s.commit()
    assert run("set-role", "t@clinic.example", "--role", "admin").returncode == 0
    assert state() == (True, "admin", ["deactivated", "role_changed"])
    p = run("set-password", "t@clinic.example", stdin="second-pass-word-2\n")
    assert p.returncode == 0 and "second-pass-word-2" not in p.stdout + p.stderr
    with Session(eng) as s:
        assert authenticate(s, "t@clinic.example", "second-pass-word-2") is not None
    assert run("set-password", "t@clinic.example", stdin="short\n").returncode == 2
    unknown = run("deactivate", "nobody@clinic.example")
    assert unknown.returncode == 2 and "no user" in unknown.stderr
    # every change made, and only those, in the audit trail as the API's are (no password)
    from backend.models.audit_chain import verify

    with Session(eng) as s:
        rows = s.scalars(select(AuditEvent).order_by(AuditEvent.id)).all()
        assert verify(s).broken is None
    uid = str(state_user_id(eng))
    assert [(r.action, r.resource_type, r.resource_id, r.user_id) for r in rows] == [
        ("update", "user", uid, None)
    ] * 4
    details = [{k: v for k, v in r.detail.items() if k != "os_user"} for r in rows]
    assert details == [
        {"is_active": False, "tokens_revoked": 1, "via": "command line"},
        {"is_active": True, "tokens_revoked": 0, "via": "command line"},
        {"role": "admin", "tokens_revoked": 1, "via": "command line"},
        {"password": "(reset)", "tokens_revoked": 0, "via": "command line"},
    ]
    assert all(r.detail["os_user"] for r in rows)
    assert "second-pass-word-2" not in str([r.detail for r in rows])
    eng.dispose()


def state_user_id(eng: Engine) -> int:
    with Session(eng) as s:
        return s.scalars(select(User.id)).one()
