"""One client must not break another's running session: a storm of concurrent starts and stops
from one therapist against the real server while another therapist's two sessions run. Both
finish ``completed`` with all their trials, no request gets a 5xx, and afterwards no session is
left ``running`` in the database that nothing runs (both databases)."""

from __future__ import annotations

import random
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
from sqlalchemy import select
from sqlalchemy.orm import Session as OrmSession

from backend.core.config import Settings
from backend.core.db import make_engine
from backend.models import Session
from tests.api.helpers import PASSWORD, PATIENT, body
from tests.serving import Server, database_with_users

API = "/api/v1"
STORM = 100
TERMINAL = {"completed", "stopped", "e_stopped", "failed", "interrupted"}


def _wait(http: httpx.Client, h: dict[str, str], sid: int, timeout: float = 240.0) -> dict:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        s = http.get(f"/sessions/{sid}", headers=h).json()
        if s["status"] in TERMINAL:
            return s
        time.sleep(0.25)
    raise AssertionError(f"session {sid} did not end")


def test_a_storm_of_starts_and_stops_breaks_no_other_session(
    database_url: str, tmp_path: Path
) -> None:
    database_with_users(
        database_url, tmp_path, {"storm@c.example": "therapist", "calm@c.example": "therapist"}
    )
    engine = make_engine(Settings(DATABASE_URL=database_url, DATA_DIR=tmp_path))
    env = {"DATABASE_URL": database_url, "DATA_DIR": str(tmp_path), "LIVE_VIEW": "false"}
    server = Server(tmp_path, env)
    try:
        server.wait_healthy()
        storm, calm = (server.login(f"{w}@c.example", PASSWORD) for w in ("storm", "calm"))
        http = httpx.Client(base_url=server.base + API, timeout=60)
        # the calm therapist's two sessions, both exoskeleton units
        cp = http.post("/patients", json=PATIENT, headers=calm).json()["id"]
        calm_ids = []
        for _ in range(2):
            s = http.post("/sessions", json=body(cp, trials=3), headers=calm).json()
            assert http.post(f"/sessions/{s['id']}/start", headers=calm).status_code == 202
            calm_ids.append(s["id"])
        # the storm: the other therapist's configured end-effector sessions, started and
        # stopped by 100 concurrent requests
        sp = http.post("/patients", json={**PATIENT, "mrn": "MRN-S"}, headers=storm).json()["id"]
        ee = {"device": "end_effector", "task": "circle_tracking", "controller": "motion_trend"}
        storm_ids = [
            http.post(
                "/sessions", json=body(sp, sim_profile="S01", trials=2, **ee), headers=storm
            ).json()["id"]
            for _ in range(8)
        ]
        rng = random.Random(7)
        plan = [
            (rng.choice(storm_ids), rng.choice(("start", "start", "stop"))) for _ in range(STORM)
        ]

        def fire(item: tuple[int, str]) -> int:
            sid, action = item
            with httpx.Client(base_url=server.base + API, timeout=60) as c:
                return c.post(f"/sessions/{sid}/{action}", headers=storm).status_code

        with ThreadPoolExecutor(STORM) as pool:
            codes = list(pool.map(fire, plan))
        assert all(c < 500 for c in codes), sorted(set(codes))
        assert set(codes) <= {202, 409, 429}, sorted(set(codes))
        assert 202 in codes

        for sid in calm_ids:
            s = _wait(http, calm, sid)
            assert s["status"] == "completed", s
            trials = http.get(f"/sessions/{sid}/trials", headers=calm).json()
            assert [t["index"] for t in trials] == [1, 2, 3]
            assert all(t["kind"] != "in_progress" and t["fa"] is not None for t in trials)

        # the storm's sessions end (stopped now if still running), none is left a zombie
        for sid in storm_ids:
            status = http.get(f"/sessions/{sid}", headers=storm).json()["status"]
            if status in ("running", "paused"):
                r = http.post(f"/sessions/{sid}/stop", headers=storm)
                assert r.status_code in (202, 409), r.text
                _wait(http, storm, sid)
        with OrmSession(engine) as db:
            left = db.scalars(select(Session).where(Session.status.in_(("running", "paused"))))
            assert [(s.id, s.status) for s in left] == []
        devices = http.get("/devices", headers=storm).json()
        assert all(d["units_in_use"] == 0 for d in devices), devices
        http.close()
    finally:
        log = server.output()
        engine.dispose()
    assert "QueuePool limit" not in log
    assert "Traceback" not in log
