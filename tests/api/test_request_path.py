"""How a request runs (backend/api/routing.py): one worker-thread call a request, the caller
checked before anything else answers, and the reads' rows and counts as before."""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from unittest import mock

import anyio.to_thread
import jwt
import pytest

from backend.core import db as db_module
from backend.core import security
from backend.models import User
from backend.services.users import create_user
from tests.api.conftest import Ctx, app_context
from tests.api.helpers import PASSWORD, PATIENT, body


def _worker_calls(ctx: Ctx, method: str, path: str, headers: dict[str, str]) -> tuple[int, int]:
    """(status, how many worker-thread calls the request made)."""
    c = ctx[0]
    real = anyio.to_thread.run_sync
    calls = 0

    async def counted(*args, **kwargs):  # type: ignore[no-untyped-def]
        nonlocal calls
        calls += 1
        return await real(*args, **kwargs)

    with mock.patch.object(anyio.to_thread, "run_sync", counted):
        r = c.request(method, path, headers=headers)
    return r.status_code, calls


def test_an_authenticated_read_is_one_worker_thread_call(ctx: Ctx) -> None:
    c, h, pid = ctx
    sid = c.post("/api/v1/sessions", json=body(pid), headers=h["t1"]).json()["id"]
    # (FastAPI alone made six: the database session's opening and closing, the token, the
    # user, the route, and the check of its answer)
    for path in (
        "/api/v1/auth/me",
        f"/api/v1/patients/{pid}",
        "/api/v1/patients?limit=50",
        f"/api/v1/sessions/{sid}/trials",
    ):
        assert _worker_calls(ctx, "GET", path, h["t1"]) == (200, 1), path
    # the health check: one too; a refused token: one, to audit it
    assert _worker_calls(ctx, "GET", "/api/v1/health", {}) == (200, 1)
    assert _worker_calls(ctx, "GET", "/api/v1/auth/me", {"Authorization": "Bearer x"}) == (401, 1)


def test_who_asks_is_checked_before_what_they_sent(ctx: Ctx) -> None:
    """A request refused for its input (422) has its caller checked first, as when the
    dependencies ran before the route: a temporary password is a 403 and a therapist on an
    admin's route a 403, whatever the body; a valid caller gets the 422."""
    c, h, pid = ctx
    with c.app.state.sessionmaker() as db:  # type: ignore[attr-defined]
        create_user(db, "temp@c.example", PASSWORD, "therapist")
        db.query(User).filter(User.email == "temp@c.example").update(
            {User.must_change_password: True}
        )
        db.commit()
    tok = c.post("/api/v1/auth/token", data={"username": "temp@c.example", "password": PASSWORD})
    temp = {"Authorization": f"Bearer {tok.json()['access_token']}"}
    bad = {"display_name": ""}  # an invalid change
    r = c.patch(f"/api/v1/patients/{pid}", json=bad, headers=temp)
    assert r.status_code == 403 and "password" in r.json()["detail"], r.text
    r = c.post("/api/v1/users", json={"email": 5}, headers=h["t1"])  # an admin's route
    assert r.status_code == 403 and "admin" in r.json()["detail"], r.text
    r = c.patch(f"/api/v1/patients/{pid}", json=bad, headers=h["t1"])
    assert r.status_code == 422, r.text


def test_a_token_whose_signature_was_verified_still_expires() -> None:
    key = "k" * 40
    token = security.create_access_token("1", key, minutes=1, jti="j")
    claims = security.decode_access_token(token, key)
    assert claims["sub"] == "1"
    with (
        mock.patch.object(security.time, "time", return_value=claims["exp"] + 1),
        pytest.raises(jwt.ExpiredSignatureError),
    ):
        security.decode_access_token(token, key)
    with pytest.raises(jwt.InvalidSignatureError):  # the same token under another key
        security.decode_access_token(token, "q" * 40)
    assert security.decode_access_token(token, key) == claims  # and again, while in force
    assert time.time() < claims["exp"]


def test_the_patients_list_counts_every_match_on_every_page(ctx: Ctx) -> None:
    c, h, _pid = ctx
    for i in range(4):
        made = c.post(
            "/api/v1/patients",
            json={**PATIENT, "mrn": f"PAGE-{i}", "display_name": f"Page {i}_%"},
            headers=h["t1"],
        )
        assert made.status_code == 201, made.text
    whole = c.get("/api/v1/patients?limit=50", headers=h["t1"]).json()
    assert whole["total"] == 5 == len(whole["items"])
    page = c.get("/api/v1/patients?limit=2&offset=2", headers=h["t1"]).json()
    assert page["total"] == 5 and len(page["items"]) == 2
    past = c.get("/api/v1/patients?limit=2&offset=10", headers=h["t1"]).json()
    assert past["total"] == 5 and past["items"] == []
    # a search's % and _ are themselves, not wildcards; another therapist sees none of them
    found = c.get("/api/v1/patients", params={"q": "1_%"}, headers=h["t1"]).json()
    assert [p["mrn"] for p in found["items"]] == ["PAGE-1"] and found["total"] == 1
    assert c.get("/api/v1/patients", params={"q": "_"}, headers=h["t1"]).json()["total"] == 4
    assert c.get("/api/v1/patients", headers=h["t2"]).json() == {
        "items": [],
        "total": 0,
        "limit": 50,
        "offset": 0,
    }


def _limit_worker_threads(tokens: int) -> None:
    anyio.to_thread.current_default_thread_limiter().total_tokens = tokens


def test_requests_beyond_the_threads_and_the_connections_never_wait_for_each_other(
    database_url: str, tmp_path: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    """More requests at once than worker threads and connections (here 2 of each): a request
    whose session still holds a connection at its end closes it without waiting for a free
    worker thread, for the threads may all be waiting for that connection (a storm of 100
    starts and stops against 40 of each once waited past the client's minute). Each answers
    at once: none waits the pool's timeout."""
    small = {"pool_size": 2, "max_overflow": 0, "pool_timeout": 5.0}
    with (
        mock.patch.dict(db_module.REQUEST_POOL, small),
        app_context(database_url, tmp_path, tmp_path_factory.getbasetemp()) as (c, h, pid),
    ):
        assert c.portal is not None
        c.portal.call(_limit_worker_threads, 2)
        try:
            sids = [
                c.post("/api/v1/sessions", json=body(pid), headers=h["t1"]).json()["id"]
                for _ in range(3)
            ]

            def ask(i: int) -> tuple[int, float]:
                t0 = time.monotonic()
                sid = sids[i % len(sids)]
                if i % 3 == 0:
                    r = c.get(f"/api/v1/sessions/{sid}", headers=h["t1"])
                elif i % 3 == 1:
                    r = c.post(f"/api/v1/sessions/{sid}/pause", headers=h["t1"])
                else:
                    r = c.post("/api/v1/sessions", json=body(pid), headers=h["t1"])
                return r.status_code, time.monotonic() - t0

            with ThreadPoolExecutor(24) as pool:
                answers = list(pool.map(ask, range(48)))
        finally:
            c.portal.call(_limit_worker_threads, 40)
    assert {code for code, _ in answers} <= {200, 201, 409}, answers
    assert max(s for _, s in answers) < small["pool_timeout"], answers
