"""One real server of a benchmark run (``reachassist serve`` in its own process), with its own
data directory and database, a therapist signed in, and the calls the benchmarks make of it.
Shared by ``bench.api_latency`` and ``bench.estop_latency``."""

from __future__ import annotations

import secrets
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
from sqlalchemy.orm import Session as OrmSession

from backend.core.config import Settings
from backend.core.db import make_engine, upgrade_database
from backend.services.users import create_user
from tests.serving import Server

EMAIL, PASSWORD = "bench@reachassist.example", "a-bench-password-1"
#: the run's scraper token, for all its servers (GET /metrics)
METRICS_TOKEN = secrets.token_urlsafe(32)
PATIENT = {
    "display_name": "B. M.",
    "birth_year": 1960,
    "sex": "male",
    "weight_kg": 80.0,
    "height_cm": 178.0,
    "affected_side": "left",
}
#: a kept-alive connection is dropped by the client before the server's 5 s (uvicorn's
#: ``timeout_keep_alive``): at httpx's default, also 5 s, a request sent as the server closed
#: the connection met a reset (seen in the soak, on a POST that cannot be asked again blindly)
KEEPALIVE = httpx.Limits(keepalive_expiry=2.0)


def client(**kw: Any) -> httpx.Client:
    """An HTTP client of the benchmarks: its connections dropped before the server drops them."""
    return httpx.Client(limits=KEEPALIVE, **kw)


http = client(timeout=60.0)


def _busy_retried(call: Callable[[], httpx.Response], tries: int = 5) -> httpx.Response:
    """``call`` asked again while the service answers 503 (busy: the
    database waited too long for a lock; nothing was written), after its Retry-After."""
    r = call()
    for _ in range(tries - 1):
        if r.status_code != 503:
            break
        time.sleep(float(r.headers.get("Retry-After", "1")))
        r = call()
    return r


class BenchService:
    """A server with ``SESSION_RUNTIME=runtime`` and ``units`` units of each device kind."""

    def __init__(
        self,
        runtime: str,
        root: Path,
        *,
        units: int,
        database_url: str | None = None,
        token_minutes: int | None = None,
    ) -> None:
        self.runtime = runtime
        data = root / runtime
        data.mkdir()
        settings = Settings(DATA_DIR=data, DATABASE_URL=database_url)
        upgrade_database(settings)
        engine = make_engine(settings)
        with OrmSession(engine) as db:
            create_user(db, EMAIL, PASSWORD, "therapist")
            db.commit()
        engine.dispose()
        self.server = Server(
            data,
            {
                **({"DATABASE_URL": database_url} if database_url else {}),
                "DATA_DIR": str(data),
                "SESSION_RUNTIME": runtime,
                "SIM_DEVICE_UNITS": str(units),
                "METRICS_TOKEN": METRICS_TOKEN,
                # a run longer than a token's life (30 min by default) signs in for its length
                **({"ACCESS_TOKEN_MINUTES": str(token_minutes)} if token_minutes else {}),
            },
        )
        self.server.wait_healthy()
        self.base = self.server.base
        self.h = self.server.login(EMAIL, PASSWORD)
        self.token = self.h["Authorization"].split()[1]
        self._mrn = 0

    def patient(self) -> int:
        """A new patient (each session of a run has its own)."""
        self._mrn += 1
        r = _busy_retried(
            lambda: http.post(
                f"{self.base}/api/v1/patients",
                json={**PATIENT, "mrn": f"BENCH-{self._mrn}"},
                headers=self.h,
            )
        )
        r.raise_for_status()
        return int(r.json()["id"])

    def create(self, patient_id: int | None = None, **kw: Any) -> int:
        """A configured session (``kw``: the session's fields); exits the run if refused."""
        pid = self.patient() if patient_id is None else patient_id
        r = _busy_retried(
            lambda: http.post(
                f"{self.base}/api/v1/sessions", json={"patient_id": pid, **kw}, headers=self.h
            )
        )
        if r.status_code != 201:
            raise SystemExit(f"{self.runtime}: a session was refused: {r.text[:300]}")
        return int(r.json()["id"])

    def start(self, sid: int) -> None:
        r = _busy_retried(
            lambda: http.post(f"{self.base}/api/v1/sessions/{sid}/start", headers=self.h)
        )
        if r.status_code != 202:
            raise SystemExit(f"{self.runtime}: session {sid} did not start: {r.text[:300]}")

    def status(self, sid: int) -> str:
        """The session's status; a read that met a kept-alive connection the server had just
        closed (a reset, on a client shared by many threads) is asked again, once."""
        url = f"{self.base}/api/v1/sessions/{sid}"
        try:
            r = http.get(url, headers=self.h)
        except (httpx.ReadError, httpx.RemoteProtocolError):
            r = http.get(url, headers=self.h)
        return str(r.json()["status"])

    def stop(self) -> None:
        self.server.stop()
