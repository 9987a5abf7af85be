"""``kill -9`` of the real server mid-session, thread runtime (the loop dies with the service):
after a restart the committed signal chunks are there and the session is ``interrupted`` (both
databases). The process runtime's worker outlives the service and spools what was not stored:
tests/runtime/test_device_worker.py."""

from __future__ import annotations

import time
from pathlib import Path

import httpx
from sqlalchemy import func, select
from sqlalchemy.orm import Session as OrmSession

from backend.core.config import Settings
from backend.core.db import make_engine, upgrade_database
from backend.models import Session, SignalChunk, Trial
from backend.services.users import create_user
from tests.api.helpers import PASSWORD, PATIENT, body
from tests.serving import Server


def counts(settings: Settings, sid: int) -> tuple[str, int]:
    engine = make_engine(settings)
    try:
        with OrmSession(engine) as db:
            row = db.get(Session, sid)
            assert row is not None
            n = db.scalar(
                select(func.count())
                .select_from(SignalChunk)
                .join(Trial, SignalChunk.trial_id == Trial.id)
                .where(Trial.session_id == sid)
            )
            return row.status, int(n or 0)
    finally:
        engine.dispose()


def test_kill_9_mid_session_then_restart(database_url: str, tmp_path: Path) -> None:
    settings = Settings(DATABASE_URL=database_url, DATA_DIR=tmp_path)
    upgrade_database(settings)
    engine = make_engine(settings)
    with OrmSession(engine) as db:
        create_user(db, "crash@c.example", PASSWORD, "therapist")
        db.commit()
    engine.dispose()
    env = {
        "DATABASE_URL": database_url,
        "DATA_DIR": str(tmp_path),
        "SESSION_RUNTIME": "thread",
    }

    server = Server(tmp_path, env)
    try:
        server.wait_healthy()
        h = server.login("crash@c.example", PASSWORD)
        pid = httpx.post(f"{server.base}/api/v1/patients", json=PATIENT, headers=h).json()["id"]
        sid = httpx.post(
            f"{server.base}/api/v1/sessions", json=body(pid, speed=5.0, trials=5), headers=h
        ).json()["id"]
        r = httpx.post(f"{server.base}/api/v1/sessions/{sid}/start", headers=h)
        assert r.status_code == 202, r.text
        deadline = time.monotonic() + 60
        while counts(settings, sid)[1] < 20:  # ~2 s of signals committed
            assert time.monotonic() < deadline, server.output()
            time.sleep(0.2)
        server.kill()
    finally:
        server.stop()
    status, chunks = counts(settings, sid)
    assert status == "running" and chunks >= 20  # as the crash left it

    again = Server(tmp_path, env)
    try:
        again.wait_healthy()
        h = again.login("crash@c.example", PASSWORD)
        s = httpx.get(f"{again.base}/api/v1/sessions/{sid}", headers=h).json()
        assert s["status"] == "interrupted" and "stopped while it ran" in s["status_reason"]
        assert counts(settings, sid)[1] == chunks  # nothing lost
        trials = httpx.get(f"{again.base}/api/v1/sessions/{sid}/trials", headers=h).json()
        sig = httpx.get(
            f"{again.base}/api/v1/trials/{trials[0]['id']}/signals?format=json", headers=h
        ).json()
        assert len(sig["columns"]["t"]) >= 1000  # the stored samples read back
        # an interrupted session cannot be started again, with a message
        r = httpx.post(f"{again.base}/api/v1/sessions/{sid}/start", headers=h)
        assert r.status_code == 409 and "interrupted" in r.json()["detail"]
    finally:
        again.stop()
