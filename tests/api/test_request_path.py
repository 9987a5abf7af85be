"""How a request runs (backend/api/routing.py): one worker-thread call a request, the caller
checked before anything else answers, and the reads' rows and counts as before."""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path
from unittest import mock

import anyio.to_thread
import jwt
import pytest
from sqlalchemy import Connection, Engine, create_engine, event, select

from backend.core import db as db_module
from backend.core import security
from backend.core.db import SYNC_WINDOW_S, make_durable
from backend.models import AuditEvent, User
from backend.services.users import create_user
from tests.api.conftest import TEST_SETTINGS, Ctx, app_context
from tests.api.helpers import PASSWORD, PATIENT, body
from tests.databases import fresh_database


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


@contextmanager
def _commits(engine: Engine) -> Iterator[list[str]]:
    """How each commit on ``engine`` is made, read from the database at the commit itself:
    SQLite's ``synchronous`` (``"1"`` NORMAL, ``"2"`` FULL), PostgreSQL's
    ``synchronous_commit`` (``"off"``, ``"on"``)."""
    seen: list[str] = []

    def at_commit(conn: Connection) -> None:
        driver = conn.connection.driver_connection
        assert driver is not None
        cur = driver.cursor()
        if conn.dialect.name == "sqlite":
            cur.execute("PRAGMA synchronous")
        else:
            cur.execute("SHOW synchronous_commit")
        seen.append(str(cur.fetchone()[0]))
        cur.close()

    event.listen(engine, "commit", at_commit)
    try:
        yield seen
    finally:
        event.remove(engine, "commit", at_commit)


_RELAXED = {"1", "off"}
_DURABLE = {"2", "on"}


def test_a_reads_audit_row_is_committed_before_its_answer_and_a_change_waits_for_the_disk(
    ctx: Ctx,
) -> None:
    """A read writes nothing but its audit row: committed before the answer (another connection
    sees it at once) without waiting for the disk; a change (and its audit row) is committed
    durably; the pooled connections are durable again after a read (docs/security.md)."""
    c, h, pid = ctx
    sid = c.post("/api/v1/sessions", json=body(pid), headers=h["t1"]).json()["id"]
    engine = c.app.state.engine  # type: ignore[attr-defined]
    for path in (f"/api/v1/sessions/{sid}/trials", "/api/v1/patients?limit=50"):
        with _commits(engine) as seen:
            assert c.get(path, headers=h["t1"]).status_code == 200
        assert len(seen) == 1 and seen[0] in _RELAXED, (path, seen)
        with engine.connect() as other:
            last = other.execute(
                select(AuditEvent.action, AuditEvent.resource_type)
                .order_by(AuditEvent.id.desc())
                .limit(1)
            ).one()
        assert tuple(last) == ("list", "trial" if "trials" in path else "patient")
    with _commits(engine) as seen:
        r = c.patch(f"/api/v1/patients/{pid}", json={"display_name": "A. B."}, headers=h["t1"])
        assert r.status_code == 200, r.text
        new = {**PATIENT, "mrn": "MRN-DUR-1"}
        assert c.post("/api/v1/patients", json=new, headers=h["t1"]).status_code == 201
    assert seen and set(seen) <= _DURABLE, seen
    if engine.dialect.name == "sqlite":  # every pooled connection is FULL again
        held = [engine.connect() for _ in range(engine.pool.checkedin())]
        try:
            levels = {x.exec_driver_sql("PRAGMA synchronous").scalar() for x in held}
        finally:
            for x in held:
                x.close()
        assert levels == {2}, levels


def test_reads_audit_rows_wait_for_the_disk_when_the_clinic_asks(
    database_url: str, tmp_path: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    with (
        mock.patch.dict(TEST_SETTINGS, {"AUDIT_READS_DURABLE": True}),
        app_context(database_url, tmp_path, tmp_path_factory.getbasetemp()) as (c, h, pid),
        _commits(c.app.state.engine) as seen,  # type: ignore[attr-defined]
    ):
        assert c.get(f"/api/v1/patients/{pid}", headers=h["t1"]).status_code == 200
        assert c.get("/api/v1/patients?limit=50", headers=h["t1"]).status_code == 200
    assert len(seen) == 2 and set(seen) <= _DURABLE, seen


def test_the_log_of_relaxed_commits_reaches_the_disk_within_half_a_second(
    tmp_path: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    """SQLite: the service's wal-sync thread fsyncs the write-ahead log after a read's relaxed
    commit, within its 0.5 s window (the real fsync, counted); ``make_durable`` (the audit
    anchor's) fsyncs it at once."""
    url = f"sqlite:///{tmp_path / 'reachassist.db'}"
    synced: list[str] = []
    real = os.fsync

    def counted(fd: int) -> None:
        synced.append(os.readlink(f"/proc/self/fd/{fd}"))
        real(fd)

    with app_context(url, tmp_path, tmp_path_factory.getbasetemp()) as (c, h, pid):
        wal = str(tmp_path / "reachassist.db-wal")
        with mock.patch.object(db_module.os, "fsync", counted):
            time.sleep(SYNC_WINDOW_S * 1.5)  # the window of the fixture's own writes passes
            synced.clear()
            assert c.get(f"/api/v1/patients/{pid}", headers=h["t1"]).status_code == 200
            deadline = time.monotonic() + SYNC_WINDOW_S * 4
            while wal not in synced and time.monotonic() < deadline:
                time.sleep(0.05)
            assert wal in synced, synced
            synced.clear()
            time.sleep(SYNC_WINDOW_S * 2.5)  # no relaxed commit since: no fsync
            assert wal not in synced, synced
            make_durable(c.app.state.engine)  # type: ignore[attr-defined]
            assert synced == [wal]


def test_make_durable_on_postgresql(tmp_path: Path) -> None:
    """PostgreSQL: a synchronous commit with a transaction id (it waits for the log up to
    its record, after every asynchronous commit before it)."""
    with fresh_database("postgresql", tmp_path) as url:
        engine = create_engine(url)
        try:
            with _commits(engine) as seen:
                make_durable(engine)
            assert seen == ["on"]
        finally:
            engine.dispose()


def test_a_request_takes_one_connection_and_gives_it_back_whatever_its_answer(ctx: Ctx) -> None:
    """The caller's look-up and the route's reads are one transaction on one connection; a
    route that answers 404 or 403 has its transaction rolled back and its connection back in
    the pool, as does a read."""
    c, h, pid = ctx
    sid = c.post("/api/v1/sessions", json=body(pid), headers=h["t1"]).json()["id"]
    engine = c.app.state.engine  # type: ignore[attr-defined]
    checkouts = 0

    def counted(*_args: object) -> None:
        nonlocal checkouts
        checkouts += 1

    event.listen(engine, "checkout", counted)
    try:
        for path, who, status in (
            ("/api/v1/auth/me", "t1", 200),
            (f"/api/v1/sessions/{sid}/trials", "t1", 200),
            (f"/api/v1/patients/{pid}", "t1", 200),
            (f"/api/v1/patients/{pid}", "t2", 404),
            ("/api/v1/users", "t1", 403),
        ):
            checkouts = 0
            assert c.get(path, headers=h[who]).status_code == status, path
            refused = status == 404  # the refusal's audit row: a transaction of its own
            assert checkouts == (2 if refused else 1), (path, checkouts)
            assert engine.pool.checkedout() == 0, path
    finally:
        event.remove(engine, "checkout", counted)
