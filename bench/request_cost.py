"""What a request costs the service's CPU, beside what the framework itself costs, in one run.

Two real servers on this machine, each its own process on the same interpreter: a bare FastAPI
app (FastAPI + uvicorn + SQLAlchemy, no access log: ``GET /hello`` and ``GET /select``, an ORM
session's ``SELECT 1``) and ``reachassist serve --demo`` (its demo therapist signed in, and one
completed table-to-mouth session of ``--trials`` trials as fast as possible). Both on the same
kind of database (``--database sqlite``, the default, or ``postgresql``: a new database of
``TEST_POSTGRES_URL``'s server for each app, dropped after).

The method is ``../shared/tools/req_cpu.py``'s: one request at a time on one kept-alive
connection, the server's CPU (user + system, from its ``/proc/PID/stat``) over ``--n`` requests,
divided by ``--n``. This machine is shared and noisy, so the kinds are measured in turns, for
``--rounds`` rounds: each figure is the median over the rounds, and each ratio the median of the
rounds' ratios to the bare ``SELECT 1`` of the same round.

Targets (issue 29, SQLite): ``/health`` <= 1.5x, ``/auth/me`` <= 2.0x, a 10-trial session's
trials <= 3.0x, ``/patients?limit=50`` <= 4.0x the bare ``SELECT 1``. ``python -m
bench.request_cost [--database sqlite|postgresql] [--rounds 5] [--n 200] [--trials 10]``; prints
a table, writes ``bench/out/request_cost-<database>.json``, exits non-zero when a target is
missed (SQLite; PostgreSQL's figures are reported beside them).
"""

from __future__ import annotations

import argparse
import contextlib
import http.client
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.parse
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
_TICKS = os.sysconf("SC_CLK_TCK")

BARE_APP = """
import os
from fastapi import FastAPI
from sqlalchemy import create_engine, text
from sqlalchemy.orm import sessionmaker
eng = create_engine(os.environ["BARE_DB"])
SM = sessionmaker(eng)
app = FastAPI()
@app.get("/hello")
def hello():
    return {"status": "ok"}
@app.get("/select")
def select():
    with SM() as db:
        db.execute(text("SELECT 1"))
    return {"status": "ok"}
"""
DEMO = ("demo.therapist@reachassist.example", "reachassist-demo")
#: (label, path, needs the token, target as a multiple of the bare SELECT 1 or None)
KINDS = (
    ("bare FastAPI: GET /hello", "bare:/hello", False, None),
    ("bare FastAPI: GET /select (SQLAlchemy SELECT 1)", "bare:/select", False, None),
    ("GET /api/v1/health", "/api/v1/health", False, 1.5),
    ("GET /api/v1/auth/me", "/api/v1/auth/me", True, 2.0),
    ("GET /api/v1/sessions/{id}/trials", "/api/v1/sessions/{sid}/trials", True, 3.0),
    ("GET /api/v1/patients?limit=50", "/api/v1/patients?limit=50", True, 4.0),
)
REFERENCE = "bare:/select"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _TICKS


def _wait_up(port: int, path: str, seconds: float = 240.0) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        with contextlib.suppress(OSError):
            c = http.client.HTTPConnection("127.0.0.1", port, timeout=2)
            c.request("GET", path)
            if c.getresponse().status < 500:
                return
        time.sleep(0.3)
    raise SystemExit(f"the server on port {port} did not come up")


@contextlib.contextmanager
def _database(kind: str, name: str, tmp: Path) -> Iterator[str]:
    """A fresh database URL of ``kind`` (PostgreSQL: created here, dropped after)."""
    if kind == "sqlite":
        yield f"sqlite:///{tmp / (name + '.db')}"
        return
    from bench.api_latency import fresh_database

    admin_url = os.environ.get(
        "TEST_POSTGRES_URL", "postgresql+psycopg://postgres:postgres@127.0.0.1:5432/postgres"
    )
    with fresh_database(admin_url) as url:
        yield url


class _Server:
    def __init__(self, args: list[str], env: dict[str, str], cwd: Path, log: Path) -> None:
        self.port = _free_port()
        self.proc = subprocess.Popen(
            [sys.executable, *args, "--port", str(self.port)],
            env={**os.environ, **env},
            cwd=cwd,
            stdout=log.open("w"),
            stderr=subprocess.STDOUT,
        )
        self.conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=60)

    def get(self, path: str, headers: dict[str, str]) -> tuple[int, bytes]:
        try:
            self.conn.request("GET", path, headers=headers)
            r = self.conn.getresponse()
        except (http.client.RemoteDisconnected, BrokenPipeError, ConnectionResetError):
            # uvicorn closes a connection idle for 5 s (while the other kinds had their turn)
            self.conn.close()
            self.conn.request("GET", path, headers=headers)
            r = self.conn.getresponse()
        return r.status, r.read()

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(15)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def _completed_session(srv: _Server, trials: int) -> tuple[dict[str, str], int]:
    """The demo therapist's token headers, and a completed session of ``trials`` trials."""
    body = urllib.parse.urlencode({"username": DEMO[0], "password": DEMO[1]})
    c = srv.conn
    c.request(
        "POST", "/api/v1/auth/token", body, {"Content-Type": "application/x-www-form-urlencoded"}
    )
    h = {"Authorization": "Bearer " + json.loads(c.getresponse().read())["access_token"]}
    _, found = srv.get("/api/v1/patients?q=DEMO-P01", h)
    pid = json.loads(found)["items"][0]["id"]
    cfg = {
        "patient_id": pid,
        "device": "exoskeleton",
        "task": "table_to_mouth",
        "controller": "fasf_aan",
        "trials": trials,
        "speed": "as_fast_as_possible",
        "sim_profile": "P01",
    }
    c.request(
        "POST", "/api/v1/sessions", json.dumps(cfg), {**h, "Content-Type": "application/json"}
    )
    sid = int(json.loads(c.getresponse().read())["id"])
    c.request("POST", f"/api/v1/sessions/{sid}/start", headers=h)
    c.getresponse().read()
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline:
        status = json.loads(srv.get(f"/api/v1/sessions/{sid}", h)[1])["status"]
        if status not in ("created", "running", "paused"):
            if status != "completed":
                raise SystemExit(f"the benchmark's session ended {status}")
            return h, sid
        time.sleep(0.3)
    raise SystemExit("the benchmark's session did not end in 10 minutes")


def _measure(srv: _Server, path: str, headers: dict[str, str], n: int) -> float:
    """The server's CPU milliseconds a request, over ``n`` requests (after 20 to warm up)."""
    for _ in range(20):
        status, _ = srv.get(path, headers)
    if status != 200:
        raise SystemExit(f"GET {path} answered {status}")
    c0 = _cpu_s(srv.proc.pid)
    for _ in range(n):
        srv.get(path, headers)
    return (_cpu_s(srv.proc.pid) - c0) / n * 1000


@dataclass
class Row:
    request: str
    cpu_ms: float  # median over the rounds
    cpu_ms_min: float
    cpu_ms_max: float
    ratio: float  # median over the rounds of (this kind / the bare SELECT 1), same round
    target: float | None

    @property
    def met(self) -> bool | None:
        return None if self.target is None else self.ratio <= self.target


def run(database: str, rounds: int, n: int, trials: int) -> list[Row]:
    with tempfile.TemporaryDirectory(prefix="request-cost-") as tmp_name:
        tmp = Path(tmp_name)
        (tmp / "bareapp.py").write_text(BARE_APP)
        with _database(database, "bare", tmp) as bare_db, _database(database, "app", tmp) as app_db:
            bare = _Server(
                ["-m", "uvicorn", "bareapp:app", "--log-level", "warning", "--no-access-log"],
                {"BARE_DB": bare_db, "PYTHONPATH": str(tmp)},
                tmp,
                tmp / "bare.log",
            )
            app = _Server(
                ["-m", "backend.cli", "serve", "--demo"],
                {"DATA_DIR": str(tmp / "data"), "DATABASE_URL": app_db},
                ROOT,
                tmp / "app.log",
            )
            try:
                _wait_up(bare.port, "/hello")
                _wait_up(app.port, "/api/v1/health")
                h, sid = _completed_session(app, trials)
                per_round: dict[str, list[float]] = {k[1]: [] for k in KINDS}
                for _ in range(rounds):
                    for _label, path, auth, _target in KINDS:
                        srv, url = (bare, path[5:]) if path.startswith("bare:") else (app, path)
                        per_round[path].append(
                            _measure(srv, url.format(sid=sid), h if auth else {}, n)
                        )
            finally:
                bare.stop()
                app.stop()
    ref = per_round[REFERENCE]
    rows = []
    for label, path, _auth, target in KINDS:
        v = per_round[path]
        rows.append(
            Row(
                request=label.replace("{id}/trials", f"{{id}}/trials ({trials} trials)"),
                cpu_ms=statistics.median(v),
                cpu_ms_min=min(v),
                cpu_ms_max=max(v),
                ratio=statistics.median(a / b for a, b in zip(v, ref, strict=True)),
                target=target,
            )
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.request_cost", description=__doc__)
    ap.add_argument("--database", choices=("sqlite", "postgresql"), default="sqlite")
    ap.add_argument("--rounds", type=int, default=5, help="turns of every kind (default 5)")
    ap.add_argument("--n", type=int, default=200, help="requests of a kind a turn (default 200)")
    ap.add_argument("--trials", type=int, default=10, help="the session's trials (default 10)")
    a = ap.parse_args(argv)
    if not (1 <= a.rounds <= 100 and 10 <= a.n <= 100_000 and 1 <= a.trials <= 50):
        ap.error("--rounds 1-100, --n 10-100000, --trials 1-50")
    rows = run(a.database, a.rounds, a.n, a.trials)
    print(f"{a.database}: {a.rounds} rounds of {a.n} requests a kind (median; min-max)")
    print(f"{'request':60s} {'CPU ms':>7s} {'range':>13s} {'x SELECT 1':>10s} {'target':>7s}")
    for r in rows:
        target = "" if r.target is None else f"<= {r.target:.1f}"
        verdict = "" if r.met is None else (" met" if r.met else " MISSED")
        rng = f"{r.cpu_ms_min:.2f}-{r.cpu_ms_max:.2f}"
        print(f"{r.request:60s} {r.cpu_ms:7.2f} {rng:>13s} {r.ratio:10.2f} {target:>7s}{verdict}")
    out = HERE / "out"
    out.mkdir(exist_ok=True)
    (out / f"request_cost-{a.database}.json").write_text(
        json.dumps(
            {
                "database": a.database,
                "rounds": a.rounds,
                "n": a.n,
                "trials": a.trials,
                "rows": [{**asdict(r), "met": r.met} for r in rows],
            },
            indent=2,
        )
        + "\n"
    )
    missed = [r.request for r in rows if r.met is False]
    return 1 if missed and a.database == "sqlite" else 0


if __name__ == "__main__":
    sys.exit(main())
