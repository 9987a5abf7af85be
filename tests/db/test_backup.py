"""Backups and restores (``reachassist backup`` / ``restore``) on both databases, taken from the
real server while a session runs and records: the restore brings back every row and recording
the backup holds, the audit trail verifies through the backup's anchor, the restored service
serves them; a damaged backup, a non-empty target and a used folder are refused in words."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import httpx
from sqlalchemy import func, inspect, select, table

from backend.core.config import Settings
from backend.core.db import make_engine
from tests.api.helpers import PASSWORD, PATIENT, body
from tests.databases import fresh_database
from tests.serving import Server, database_with_users

API = "/api/v1"
EMAIL = "backup@c.example"


def _cli(env: dict[str, str], *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "backend.cli", *args],
        capture_output=True,
        text=True,
        env={**os.environ, **env},
        timeout=600,
    )


def _rows(url: str) -> dict[str, int]:
    engine = make_engine(Settings(DATABASE_URL=url))
    try:
        with engine.connect() as conn:
            return {
                t: int(conn.execute(select(func.count()).select_from(table(t))).scalar_one())
                for t in inspect(conn).get_table_names()
                if not t.startswith("sqlite_")
            }
    finally:
        engine.dispose()


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_a_backup_taken_while_a_session_records_restores_whole_and_verified(
    database_url: str, tmp_path: Path
) -> None:
    kind = "sqlite" if database_url.startswith("sqlite") else "postgresql"
    src_dir = tmp_path / "src"
    src_dir.mkdir()
    database_with_users(database_url, src_dir, {EMAIL: "therapist"})
    src = {"DATABASE_URL": database_url, "DATA_DIR": str(src_dir)}
    server = Server(src_dir, src)
    out = tmp_path / "backup"
    try:
        server.wait_healthy()
        h = server.login(EMAIL, PASSWORD)
        http = httpx.Client(base_url=server.base + API, headers=h, timeout=30)
        pid = http.post("/patients", json=PATIENT).json()["id"]
        done = http.post("/sessions", json=body(pid, trials=2)).json()["id"]
        http.post(f"/sessions/{done}/start")
        end = time.monotonic() + 120
        while http.get(f"/sessions/{done}").json()["status"] != "completed":
            assert time.monotonic() < end
            time.sleep(0.2)
        running = http.post("/sessions", json=body(pid, speed="realtime", trials=3)).json()["id"]
        http.post(f"/sessions/{running}/start")
        time.sleep(2.0)  # it records: rows and its recording grow during the backup
        taken = _cli(src, "backup", "--out", str(out))
        assert taken.returncode == 0, taken.stderr
        assert "backup written" in taken.stdout and "signing key not included" in taken.stdout
        assert http.get(f"/sessions/{running}").json()["status"] == "running"  # undisturbed
        again = _cli(src, "backup", "--out", str(out))
        assert again.returncode == 1 and "is not empty" in again.stderr
        http.post(f"/sessions/{running}/stop")
        http.close()
    finally:
        server.stop()

    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["database"] == kind and manifest["audit_anchor"]
    names = {e["path"] for e in manifest["files"]}
    assert f"recordings/session-{done}.rrd" in names and "secret_key" not in names
    assert oct((out / "manifest.json").stat().st_mode & 0o777) == "0o600"
    assert oct(out.stat().st_mode & 0o777) == "0o700"
    assert manifest["rows"]["trial"] >= 2 and manifest["rows"]["audit_event"] > 0

    # a damaged copy of the backup is refused before anything is written
    (tmp_path / "bad").mkdir()
    with fresh_database(kind, tmp_path / "bad") as bad_url:
        damaged = tmp_path / "damaged"
        subprocess.run(["cp", "-a", str(out), str(damaged)], check=True)
        rec = damaged / "recordings" / f"session-{done}.rrd"
        data = rec.read_bytes()
        rec.write_bytes(data[:-1] + bytes([data[-1] ^ 1]))  # one bit of it changed
        bad_env = {"DATABASE_URL": bad_url, "DATA_DIR": str(tmp_path / "bad-data")}
        refused = _cli(bad_env, "restore", str(damaged))
        assert refused.returncode == 1 and "SHA-256 differs" in refused.stderr, refused.stderr
        assert not (tmp_path / "bad-data").exists()

    (tmp_path / "dst").mkdir()
    with fresh_database(kind, tmp_path / "dst") as dst_url:
        dst_dir = tmp_path / "dst-data"
        dst = {"DATABASE_URL": dst_url, "DATA_DIR": str(dst_dir)}
        restored = _cli(dst, "restore", str(out))
        assert restored.returncode == 0, restored.stderr
        assert "the audit trail verifies through the backup's anchor" in restored.stdout
        # every row of the backup, no more and no fewer
        assert _rows(dst_url) == manifest["rows"]
        for e in manifest["files"]:
            if e["path"].startswith("recordings/"):
                assert _sha(dst_dir / e["path"]) == e["sha256"], e["path"]
        anchored = _cli(dst, "audit", "verify", "--anchor", manifest["audit_anchor"])
        assert anchored.returncode == 0, anchored.stdout + anchored.stderr
        # into a database that is no longer empty: refused
        twice = _cli(dst, "restore", str(out))
        assert twice.returncode == 1 and "not empty" in twice.stderr
        # the restored service serves what the backup held (the running session: interrupted)
        server = Server(dst_dir, dst)
        try:
            server.wait_healthy()
            h = server.login(EMAIL, PASSWORD)
            http = httpx.Client(base_url=server.base + API, headers=h, timeout=30)
            trials = http.get(f"/sessions/{done}/trials").json()
            assert [t["index"] for t in trials] == [1, 2]
            assert http.get(f"/sessions/{running}").json()["status"] == "interrupted"
            assert http.get(f"/sessions/{done}/recording.rrd").status_code == 200
            http.close()
        finally:
            server.stop()
