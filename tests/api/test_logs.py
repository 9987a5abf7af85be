"""No patient data or tokens in the server's log, with the real server (its own process)."""

from __future__ import annotations

import contextlib
import stat
from pathlib import Path

import httpx
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from tests.serving import Server

DEMO = ("demo.therapist@reachassist.example", "reachassist-demo")


def test_the_access_log_holds_no_query_strings_and_no_tokens(tmp_path: Path) -> None:
    server = Server(
        tmp_path,
        {"DATA_DIR": str(tmp_path), "LIVE_VIEW": "false", "ACCESS_LOG": "true"},
        args=["--demo", "--log-level", "info"],
    )
    try:
        server.wait_healthy()
        h = server.login(*DEMO)
        token = h["Authorization"].split()[1]
        r = httpx.get(f"{server.base}/api/v1/patients", params={"q": "DEMO-P07"}, headers=h)
        assert r.status_code == 200 and r.json()["items"][0]["mrn"] == "DEMO-P07"
        pid = r.json()["items"][0]["id"]
        httpx.get(f"{server.base}/api/v1/patients/{pid}", headers=h).raise_for_status()
        # a careless client puts its token in a WebSocket address: refused, and not logged
        ws_url = server.base.replace("http://", "ws://") + f"/api/v1/sessions/1/live?token={token}"
        with connect(ws_url, open_timeout=10) as ws, contextlib.suppress(ConnectionClosed):
            ws.recv(timeout=10)
            ws.recv(timeout=10)
        files = [tmp_path / "reachassist.db", tmp_path / "secret_key"]
        modes = {f.name: stat.S_IMODE(f.stat().st_mode) for f in files}
    finally:
        log = server.output()
    # what the service wrote is its user's alone
    assert modes == {"reachassist.db": 0o600, "secret_key": 0o600}, modes
    assert "WebSocket /api/v1/sessions/1/live?…" in log
    assert "GET /api/v1/patients?…" in log  # the request is logged, its query is not
    assert "DEMO-P07" not in log and "Demo patient" not in log
    assert token not in log  # (the demo password is printed on purpose: demo mode only)


def test_the_access_log_is_off_unless_asked_for(tmp_path: Path) -> None:
    server = Server(
        tmp_path, {"DATA_DIR": str(tmp_path), "LIVE_VIEW": "false"}, args=["--log-level", "info"]
    )
    try:
        server.wait_healthy()
        httpx.get(f"{server.base}/api/v1/health").raise_for_status()
    finally:
        log = server.output()
    assert "Uvicorn running" in log or "Application startup complete" in log, log[-2000:]
    assert '"GET /api/v1/health' not in log
