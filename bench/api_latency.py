"""Service benchmark: latency of ``GET /sessions/{id}/trials`` at 100 req/s (Locust, 10 users
at 10 req/s each) against the real server (``reachassist serve`` in its own process), side by
side in one run:

1. idle: no session running;
2. loaded: 4 sessions running in real time at once (2 exoskeleton, 2 end effector), live Rerun
   recording on, and their tick-deadline misses (5 ms pacing windows that ended more than one
   control period late) from ``GET /metrics``.

``python -m bench.api_latency [--seconds 30] [--database-url URL]`` (SQLite file by default).
Prints a table and writes ``bench/out/api_latency.json``.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
from prometheus_client.parser import text_string_to_metric_families
from sqlalchemy.orm import Session as OrmSession

from backend.core.config import Settings
from backend.core.db import make_engine, upgrade_database
from backend.services.users import create_user
from tests.serving import Server

HERE = Path(__file__).resolve().parent
EMAIL, PASSWORD = "bench@reachassist.example", "a-bench-password-1"
USERS, RATE = 10, 10.0  # 100 requests a second in all

PATIENT = {
    "mrn": "BENCH-1",
    "display_name": "B. M.",
    "birth_year": 1960,
    "sex": "male",
    "weight_kg": 80.0,
    "height_cm": 178.0,
    "affected_side": "left",
}


def locust(base: str, token: str, sessions: list[int], seconds: int, out: Path) -> dict[str, Any]:
    env = {
        **os.environ,
        "BENCH_TOKEN": token,
        "BENCH_SESSIONS": ",".join(map(str, sessions)),
        "BENCH_RATE": str(RATE),
    }
    prefix = out / "locust"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "locust",
            "-f",
            str(HERE / "locustfile.py"),
            "--headless",
            "--only-summary",
            "-u",
            str(USERS),
            "-r",
            str(USERS),
            "-t",
            f"{seconds}s",
            "--host",
            base,
            "--csv",
            str(prefix),
            "--loglevel",
            "WARNING",
        ],
        env=env,
        check=True,
        capture_output=True,
    )
    with open(f"{prefix}_stats.csv", newline="") as f:
        row = next(r for r in csv.DictReader(f) if r["Name"] == "/api/v1/sessions/{id}/trials")
    return {
        "requests": int(row["Request Count"]),
        "failures": int(row["Failure Count"]),
        "rate_per_s": float(row["Requests/s"]),
        "p50_ms": float(row["50%"]),
        "p99_ms": float(row["99%"]),
        "max_ms": float(row["Max Response Time"]),
    }


http = httpx.Client(timeout=120.0)


def tick_misses(base: str, h: dict[str, str]) -> dict[str, dict[str, float]]:
    text = http.get(f"{base}/api/v1/metrics", headers=h).text
    out: dict[str, dict[str, float]] = {}
    for fam in text_string_to_metric_families(text):
        for s in fam.samples:
            if s.name in (
                "reachassist_tick_deadline_misses_total",
                "reachassist_session_max_lag_seconds",
            ):
                out.setdefault(s.labels["session_id"], {})[s.name] = s.value
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=int, default=30, help="length of each measurement")
    ap.add_argument("--database-url", default=None, help="default: a SQLite file")
    args = ap.parse_args(argv)
    out = HERE / "out"
    out.mkdir(exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        env = {"DATA_DIR": tmp}
        if args.database_url:
            env["DATABASE_URL"] = args.database_url
        settings = Settings(DATA_DIR=Path(tmp), DATABASE_URL=args.database_url)
        upgrade_database(settings)
        engine = make_engine(settings)
        with OrmSession(engine) as db:
            create_user(db, EMAIL, PASSWORD, "therapist")
            db.commit()
        engine.dispose()
        server = Server(Path(tmp), env)
        try:
            server.wait_healthy()
            h = server.login(EMAIL, PASSWORD)
            token = h["Authorization"].split()[1]
            pid = http.post(f"{server.base}/api/v1/patients", json=PATIENT, headers=h).json()
            pid = pid["id"]

            def create(**kw: Any) -> int:
                r = http.post(
                    f"{server.base}/api/v1/sessions",
                    json={"patient_id": pid, **kw},
                    headers=h,
                )
                r.raise_for_status()
                return int(r.json()["id"])

            # a finished 10-trial session gives the idle run a realistic answer to fetch
            done = create(
                device="exoskeleton",
                task="table_to_mouth",
                controller="fasf_aan",
                trials=10,
                speed="as_fast_as_possible",
                sim_profile="P07",
            )
            http.post(f"{server.base}/api/v1/sessions/{done}/start", headers=h)
            while http.get(f"{server.base}/api/v1/sessions/{done}", headers=h).json()["status"] in (
                "running",
                "configured",
            ):
                time.sleep(0.5)
            idle = locust(server.base, token, [done], args.seconds, out)

            live = [
                create(
                    device="exoskeleton",
                    task=task,
                    controller="fasf_aan",
                    trials=40,
                    speed="realtime",
                    sim_profile=p,
                )
                for task, p in (("table_to_mouth", "P03"), ("pick_and_place", "P09"))
            ] + [
                create(
                    device="end_effector",
                    task="circle_tracking",
                    controller="motion_trend",
                    trials=6,
                    speed="realtime",
                    sim_profile=p,
                )
                for p in ("S01", "S02")
            ]
            for sid in live:
                r = http.post(f"{server.base}/api/v1/sessions/{sid}/start", headers=h)
                if r.status_code != 202:
                    raise SystemExit(f"session {sid} did not start: {r.text}")
            time.sleep(2.0)
            before = tick_misses(server.base, h)
            loaded = locust(server.base, token, live, args.seconds, out)
            after = tick_misses(server.base, h)
            statuses = {
                sid: http.get(f"{server.base}/api/v1/sessions/{sid}", headers=h).json()["status"]
                for sid in live
            }
            for sid in live:
                http.post(f"{server.base}/api/v1/sessions/{sid}/stop", headers=h)
        finally:
            server.stop()
    misses = {
        sid: {
            "misses_during_load": after[str(sid)]["reachassist_tick_deadline_misses_total"]
            - before.get(str(sid), {}).get("reachassist_tick_deadline_misses_total", 0.0),
            "max_lag_ms": after[str(sid)]["reachassist_session_max_lag_seconds"] * 1e3,
            "status_at_end": statuses[sid],
        }
        for sid in live
    }
    windows = args.seconds / 0.005
    result = {
        "seconds": args.seconds,
        "target_rate_per_s": USERS * RATE,
        "idle": idle,
        "four_realtime_sessions": loaded,
        "tick_deadline_misses": misses,
        "pacing_windows_per_session": windows,
        "cpus": os.cpu_count(),
    }
    (out / "api_latency.json").write_text(json.dumps(result, indent=2))
    print(f"GET /sessions/{{id}}/trials at {USERS * RATE:.0f} req/s, {args.seconds} s each")
    print(f"{'':24} {'req/s':>7} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8} {'failed':>7}")
    for name, r in (("idle", idle), ("4 realtime sessions", loaded)):
        print(
            f"{name:24} {r['rate_per_s']:7.1f} {r['p50_ms']:8.1f} {r['p99_ms']:8.1f} "
            f"{r['max_ms']:8.1f} {r['failures']:7d}"
        )
    print(f"tick-deadline misses during the load (of {windows:.0f} pacing windows each):")
    for sid, m in misses.items():
        print(
            f"  session {sid}: {m['misses_during_load']:.0f} misses, worst lag "
            f"{m['max_lag_ms']:.1f} ms, {m['status_at_end']} at the end"
        )
    ok = (
        idle["failures"] == 0
        and loaded["failures"] == 0
        and all(m["status_at_end"] == "running" for m in misses.values())
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
