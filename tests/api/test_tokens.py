"""Signing key and revocable tokens (issue 12, point 1), through the real app on both databases.

- the key: ``SECRET_KEY``, else ``DATA_DIR/secret_key`` made once with mode 0600 and reused;
- a token signed with the old public constant is refused; production's error hides the key;
- log-out ends the token on every route that needs one (listed from ``app.routes``) and on the
  live socket; deactivation, a role change and a password change end all of a user's tokens.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Any

import pytest
from fastapi.routing import APIRoute, RouteContext, iter_route_contexts
from fastapi.testclient import TestClient
from pydantic import ValidationError
from sqlalchemy import select
from starlette.websockets import WebSocketDisconnect

from backend.api.deps import oauth2_scheme
from backend.core.config import Settings
from backend.core.secret import KEY_FILE, resolve_secret_key
from backend.core.security import create_access_token, decode_access_token
from backend.main import API_PREFIX, create_app
from backend.models import AuthToken, User
from backend.services.users import create_user, set_active, set_password, set_role
from tests.api.conftest import TEST_SETTINGS
from tests.api.helpers import PASSWORD, body

OLD_PUBLIC_SECRET = "development-only-secret-change-me"

Ctx = tuple[TestClient, dict[str, dict[str, str]], int]


def _token(h: dict[str, str]) -> str:
    return h["Authorization"].split()[1]


def _login(c: TestClient, email: str, password: str = PASSWORD) -> dict[str, str]:
    r = c.post("/api/v1/auth/token", data={"username": email, "password": password})
    assert r.status_code == 200, r.text
    return {"Authorization": f"Bearer {r.json()['access_token']}"}


# -- the signing key ----------------------------------------------------------------------------


@pytest.fixture
def no_secret_env(monkeypatch: pytest.MonkeyPatch) -> None:
    for var in ("SECRET_KEY", "ENVIRONMENT"):
        monkeypatch.delenv(var, raising=False)


@pytest.mark.usefixtures("no_secret_env")
def test_without_secret_key_a_private_key_file_is_made_once_and_reused(tmp_path: Path) -> None:
    settings = Settings(DATA_DIR=tmp_path / "data")  # type: ignore[call-arg]
    assert settings.secret_key is None
    key = resolve_secret_key(settings)
    path = tmp_path / "data" / KEY_FILE
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert len(key) >= 32 and key != OLD_PUBLIC_SECRET
    assert resolve_secret_key(settings) == key  # reused
    assert [p.name for p in path.parent.iterdir()] == [KEY_FILE]  # no temporary left behind
    # SECRET_KEY wins when set; the file is not touched
    other = Settings(DATA_DIR=tmp_path / "data", SECRET_KEY="e" * 40)  # type: ignore[call-arg]
    assert resolve_secret_key(other) == "e" * 40
    assert path.read_text().strip() == key


@pytest.mark.usefixtures("no_secret_env")
def test_the_key_file_survives_a_restart_and_the_old_constant_is_refused(
    database_url: str, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    def app() -> Any:
        return create_app(
            Settings(DATABASE_URL=database_url, DATA_DIR=tmp_path, **TEST_SETTINGS)  # type: ignore[arg-type]
        )

    first = app()
    with TestClient(first) as c:
        with first.state.sessionmaker() as db:
            uid = create_user(db, "k@c.example", PASSWORD, "admin").id
            db.commit()
        h = _login(c, "k@c.example")
        assert c.get("/api/v1/auth/me", headers=h).status_code == 200
        # a token of the same user with a real jti, signed with the old public constant
        jti = decode_access_token(_token(h), first.state.secret_key)["jti"]
        forged = create_access_token(str(uid), OLD_PUBLIC_SECRET, jti=jti)
        for route in ("/api/v1/auth/me", "/api/v1/patients"):
            r = c.get(route, headers={"Authorization": f"Bearer {forged}"})
            assert r.status_code == 401
        key = first.state.secret_key
    assert stat.S_IMODE((tmp_path / KEY_FILE).stat().st_mode) == 0o600
    assert key not in caplog.text  # never logged

    second = app()  # a restart: same key, so the token issued before still works
    with TestClient(second) as c:
        assert second.state.secret_key == key
        assert c.get("/api/v1/auth/me", headers=h).status_code == 200


def test_a_public_or_short_key_is_refused_without_echoing_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("SECRET_KEY", raising=False)
    for env, key in (
        ("production", None),
        ("production", "short-but-secret-value-42"),
        ("production", "a" * 64),  # long enough, and one character repeated
        ("production", "abab" * 16),
        ("production", OLD_PUBLIC_SECRET),
        ("development", OLD_PUBLIC_SECRET),
    ):
        kw: dict[str, Any] = {"ENVIRONMENT": env}
        if key is not None:
            kw["SECRET_KEY"] = key
        with pytest.raises(ValidationError) as err:
            Settings(**kw)
        text = str(err.value)
        assert "SECRET_KEY" in text
        if key is not None:
            assert key not in text and key not in repr(err.value)
    monkeypatch.setenv("SECRET_KEY", "a-random-production-key-of-40-characters")
    monkeypatch.setenv("ENVIRONMENT", "production")
    s = Settings()
    assert "a-random-production-key" not in repr(s)


def test_a_damaged_key_file_stops_the_start_without_showing_it(tmp_path: Path) -> None:
    (tmp_path / KEY_FILE).write_text("short\n")
    os.chmod(tmp_path / KEY_FILE, 0o600)
    with pytest.raises(RuntimeError, match="damaged") as err:
        resolve_secret_key(Settings(DATA_DIR=tmp_path, SECRET_KEY=None))  # type: ignore[call-arg]
    assert "short" not in str(err.value)


# -- log-out and revocation ---------------------------------------------------------------------


def _needs_token(route: RouteContext) -> bool:
    stack = list(route.dependant.dependencies)
    while stack:
        dep = stack.pop()
        if dep.call is oauth2_scheme:
            return True
        stack.extend(dep.dependencies)
    return False


def _authenticated_routes(app: Any) -> list[tuple[str, str]]:
    """(method, path template) of every API route that takes the bearer token, from the app's
    routes (``iter_route_contexts`` flattens the included routers, as the OpenAPI builder does)."""
    out = []
    for route in iter_route_contexts(app.routes):
        if (
            isinstance(route.original_route, APIRoute)
            and (route.path or "").startswith(API_PREFIX)
            and _needs_token(route)
        ):
            out.extend((m, str(route.path)) for m in sorted(route.methods or ()))
    return out


def _fill(path: str, ids: dict[str, Any]) -> str:
    for name, value in ids.items():
        path = path.replace("{" + name + "}", str(value))
    assert "{" not in path, f"no id for a parameter of {path}: add it to the test's ids"
    return path


def test_after_logout_the_token_is_401_on_every_route_and_the_socket(ctx: Ctx) -> None:
    c, h, pid = ctx
    sid = c.post("/api/v1/sessions", json=body(pid), headers=h["t1"]).json()["id"]
    ids: dict[str, Any] = {"patient_id": pid, "session_id": sid, "trial_id": 1, "action": "start"}
    ids["assessment_id"] = 1
    ids["user_id"] = 1
    routes = _authenticated_routes(c.app)
    paths = {p for _, p in routes}
    # the list is made from the app: a new route is covered without editing this test
    assert {
        "/api/v1/auth/me",
        "/api/v1/auth/logout",
        "/api/v1/patients",
        "/api/v1/metrics",
    } <= paths
    assert len(routes) >= 20, routes

    # the token works before (GET routes: whatever they answer, not 401)
    for method, path in routes:
        if method == "GET":
            r = c.get(_fill(path, ids), headers=h["t1"])
            assert r.status_code != 401, (path, r.status_code)

    assert c.post("/api/v1/auth/logout", headers=h["t1"]).status_code == 204
    for method, path in routes:
        r = c.request(method, _fill(path, ids), headers=h["t1"], json={})
        assert r.status_code == 401, (method, path, r.status_code, r.text)
    with c.websocket_connect(f"/api/v1/sessions/{sid}/live", headers=h["t1"]) as ws:
        assert "log in" in ws.receive_json()["error"]
        with pytest.raises(WebSocketDisconnect) as closed:
            ws.receive_json()
    assert closed.value.code == 4401

    # the other user's token is untouched; a new log-in works again
    assert c.get("/api/v1/auth/me", headers=h["t2"]).status_code == 200
    assert c.get("/api/v1/auth/me", headers=_login(c, "t1@c.example")).status_code == 200
    with c.app.state.sessionmaker() as db:
        rows = db.scalars(select(AuthToken).order_by(AuthToken.id)).all()
        assert [r.revoked_reason for r in rows] == ["logout", None, None]


def test_deactivation_role_and_password_changes_revoke_every_token(ctx: Ctx) -> None:
    c, h, _pid = ctx
    email = "t2@c.example"
    tokens = [h["t2"], _login(c, email)]  # two devices

    def me(hdr: dict[str, str]) -> int:
        return c.get("/api/v1/auth/me", headers=hdr).status_code

    def change(fn: Any, *args: Any) -> None:
        with c.app.state.sessionmaker() as db:
            user = db.scalar(select(User).where(User.email == email))
            assert user is not None
            fn(db, user, *args)
            db.commit()

    assert [me(t) for t in tokens] == [200, 200]
    change(set_active, False)
    assert [me(t) for t in tokens] == [401, 401]
    r = c.post("/api/v1/auth/token", data={"username": email, "password": PASSWORD})
    assert r.status_code == 401  # inactive
    change(set_active, True)
    assert [me(t) for t in tokens] == [401, 401]  # reactivation does not revive old tokens

    fresh = _login(c, email)
    change(set_role, "admin")
    assert me(fresh) == 401
    fresh = _login(c, email)
    assert c.get("/api/v1/auth/me", headers=fresh).json()["role"] == "admin"

    change(set_password, "another-good-password-2")
    assert me(fresh) == 401
    r = c.post("/api/v1/auth/token", data={"username": email, "password": PASSWORD})
    assert r.status_code == 401
    assert me(_login(c, email, "another-good-password-2")) == 200
    assert me(h["t1"]) == 200  # nobody else's


def test_a_token_without_a_record_is_refused(ctx: Ctx) -> None:
    c, h, _pid = ctx
    key = c.app.state.secret_key
    claims = decode_access_token(_token(h["t1"]), key)
    for token in (
        create_access_token(claims["sub"], key),  # no jti
        create_access_token(claims["sub"], key, jti="never-issued"),
        create_access_token(str(int(claims["sub"]) + 1), key, jti=claims["jti"]),  # t2 with t1's
    ):
        assert (
            c.get("/api/v1/auth/me", headers={"Authorization": f"Bearer {token}"}).status_code
            == 401
        )
