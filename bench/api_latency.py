"""Service benchmark: the API under load while real-time sessions run, for both session runtimes
side by side in one run.

Two real servers (``reachassist serve``, each its own process, SQLite file, live Rerun recording
on, ``SIM_DEVICE_UNITS=4``): one with ``SESSION_RUNTIME=thread`` (the loops are threads of the
API process), one with ``SESSION_RUNTIME=process`` (a device worker process per unit in use).
For 0, 4 and 8 sessions running in real time at once (half exoskeleton FASF-AAN, half end
effector motion-trend), and for each runtime in turn (interleaved: 0 thread, 0 process, 4
thread, ...), Locust asks ``GET /sessions/{id}/trials`` at 100 req/s (10 users at 10 req/s each,
on the same machine) for ``--seconds``, and the run reads from ``GET /metrics`` and ``/proc``:

- the API's answer times (p50, p99, max) and failed requests;
- the sessions' pacing windows on time: a 5 ms window counts as missed when it ends more than
  one control period late (the loop's own count, before and after the load);
- each device worker's memory (RSS, and PSS: its share of the pages it has in common with the
  fork server and the other workers) and the CPU share of the loops (the workers' CPU time over
  the wall time), and the API process's own CPU share;
- what the load generator itself used of the same cores (Locust's CPU, ``load CPU``).
  ``--client fast`` (default) loads with Locust's FastHttpUser, ``--client requests`` with the
  requests-based HttpUser of the figures before 2026-12-18 (~1.5x the CPU a request).

Targets (issue 15), process runtime with 8 sessions: >= 99.9 % of pacing windows on time, API
p99 <= 100 ms, no failed request. ``python -m bench.api_latency [--seconds 30]``; prints a table,
writes ``bench/out/api_latency.json``, exits non-zero when a target is missed.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import os
import resource
import secrets
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import httpx
from prometheus_client.parser import text_string_to_metric_families
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

from bench.service import METRICS_TOKEN, BenchService

HERE = Path(__file__).resolve().parent
USERS, RATE = 10, 10.0  # 100 requests a second in all
UNITS = 4  # of each device kind: 8 sessions at once
RUNTIMES = ("thread", "process")
LOADS = (0, 4, 8)
TARGET_ON_TIME, TARGET_P99_MS = 0.999, 100.0
_TICKS = os.sysconf("SC_CLK_TCK")

#: the sessions of a load, in order: exoskeleton and end effector alternately
EXO = [("table_to_mouth", "P03"), ("pick_and_place", "P09"), ("table_to_mouth", "P07"),
       ("pick_and_place", "P02")]  # fmt: skip
EE = ["S01", "S02", "S03", "S04"]

http = httpx.Client(timeout=120.0)


def locust(
    base: str, token: str, sessions: list[int], seconds: int, out: Path, client: str
) -> dict[str, Any]:
    """Locust's figures of the run, and ``cpu_share``: what Locust itself used of the cores (of
    one core, over the run; it runs on the same machine as the service)."""
    env = {
        **os.environ,
        "BENCH_CLIENT": client,
        "BENCH_TOKEN": token,
        "BENCH_SESSIONS": ",".join(map(str, sessions)),
        "BENCH_RATE": str(RATE),
    }
    prefix = out / "locust"
    used0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.monotonic()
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
    wall = time.monotonic() - t0
    used1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    load_cpu = (used1.ru_utime + used1.ru_stime - used0.ru_utime - used0.ru_stime) / wall
    with open(f"{prefix}_stats.csv", newline="") as f:
        row = next(r for r in csv.DictReader(f) if r["Name"] == "/api/v1/sessions/{id}/trials")
    return {
        "requests": int(row["Request Count"]),
        "failures": int(row["Failure Count"]),
        "rate_per_s": float(row["Requests/s"]),
        "p50_ms": float(row["50%"]),
        "p99_ms": float(row["99%"]),
        "max_ms": float(row["Max Response Time"]),
        "cpu_share": load_cpu,
    }


def pacing(base: str) -> dict[str, dict[str, float]]:
    """Session id -> its pacing counters (misses, windows) and worst lag, from /metrics."""
    r = http.get(f"{base}/api/v1/metrics", headers={"Authorization": f"Bearer {METRICS_TOKEN}"})
    r.raise_for_status()
    text = r.text
    out: dict[str, dict[str, float]] = {}
    for fam in text_string_to_metric_families(text):
        for s in fam.samples:
            if s.name in (
                "reachassist_tick_deadline_misses_total",
                "reachassist_pacing_windows_total",
                "reachassist_session_max_lag_seconds",
            ):
                out.setdefault(s.labels["session_id"], {})[s.name] = s.value
    return out


@contextlib.contextmanager
def fresh_database(admin_url: str) -> Iterator[str]:
    """A new PostgreSQL database for one server of the run, dropped after it."""
    admin = create_engine(admin_url, isolation_level="AUTOCOMMIT")
    name = f"reachassist_bench_{secrets.token_hex(6)}"
    with admin.connect() as conn:
        conn.execute(text(f'CREATE DATABASE "{name}"'))
    try:
        yield make_url(admin_url).set(database=name).render_as_string(hide_password=False)
    finally:
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


def children(pid: int) -> list[int]:
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out += [int(k) for k in (task / "children").read_text().split()]
        except OSError:
            continue
    return out


def workers(server_pid: int) -> list[int]:
    """The device workers of a server: the children of its fork server."""
    return [w for fs in children(server_pid) for w in children(fs)]


def cpu_s(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / _TICKS
    except (OSError, IndexError, ValueError):
        return 0.0


def memory_mb(pid: int) -> tuple[float, float]:
    """(RSS, PSS) in MB, from /proc/<pid>/smaps_rollup."""
    rss = pss = 0.0
    try:
        for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
            if line.startswith("Rss:"):
                rss = int(line.split()[1]) / 1024
            elif line.startswith("Pss:"):
                pss = int(line.split()[1]) / 1024
    except OSError:
        pass
    return rss, pss


@dataclass
class Case:
    runtime: str
    sessions: int
    api: dict[str, Any]
    on_time: float  # share of pacing windows on time, all sessions (1.0 with none)
    worst_session_on_time: float
    worst_lag_ms: float
    ended_early: int  # sessions not running at the end of the load
    api_cpu_share: float  # of one core, over the load
    loop_cpu_share: float | None  # the device workers' CPU over the wall time (process only)
    worker_rss_mb: list[float]
    worker_pss_mb: list[float]


class Service(BenchService):
    """One server of the run, with its own data directory and database."""

    def __init__(self, runtime: str, root: Path, database_url: str | None = None) -> None:
        super().__init__(runtime, root, units=UNITS, database_url=database_url)
        self.done = self._finished_session()

    def _finished_session(self) -> int:
        """A finished 10-trial session: the idle load's realistic answer to fetch."""
        sid = self.create(
            device="exoskeleton",
            task="table_to_mouth",
            controller="fasf_aan",
            trials=10,
            speed="as_fast_as_possible",
            sim_profile="P07",
        )
        self.start(sid)
        while self.status(sid) in ("running", "configured"):
            time.sleep(0.5)
        return sid

    def start_sessions(self, n: int) -> list[int]:
        ids = []
        for k in range(n):
            kw: dict[str, Any]
            if k % 2 == 0:
                task, profile = EXO[k // 2]
                kw = dict(device="exoskeleton", task=task, controller="fasf_aan", trials=20)
            else:
                task, profile = "circle_tracking", EE[k // 2]
                kw = dict(device="end_effector", task=task, controller="motion_trend", trials=10)
            kw["sim_profile"] = profile
            ids.append(self.create(speed="realtime", **kw))
        for sid in ids:
            self.start(sid)
        return ids

    def stop_sessions(self, ids: list[int]) -> None:
        for sid in ids:
            http.post(f"{self.base}/api/v1/sessions/{sid}/stop", headers=self.h)
        deadline = time.monotonic() + 60
        while any(self.status(s) in ("running", "paused") for s in ids):
            if time.monotonic() > deadline:
                raise SystemExit(f"{self.runtime}: sessions did not stop")
            time.sleep(0.2)

    def measure(self, n: int, seconds: int, out: Path, client: str) -> Case:
        ids = self.start_sessions(n)
        time.sleep(2.0 if n else 0.0)  # the loops are paced from here on
        pid = self.server.proc.pid
        wk = workers(pid) if self.runtime == "process" else []
        before, cpu0 = pacing(self.base), cpu_s(pid)
        wcpu0 = {w: cpu_s(w) for w in wk}
        t0 = time.monotonic()
        api = locust(self.base, self.token, ids or [self.done], seconds, out, client)
        wall = time.monotonic() - t0
        after, cpu1 = pacing(self.base), cpu_s(pid)
        wcpu1 = {w: cpu_s(w) for w in wk}
        mem = [memory_mb(w) for w in wk]
        ended = sum(self.status(s) != "running" for s in ids)
        self.stop_sessions(ids)
        shares = []
        lag = 0.0
        missed = windows = 0.0
        for sid in ids:
            a, b = after.get(str(sid), {}), before.get(str(sid), {})
            m = a.get("reachassist_tick_deadline_misses_total", 0.0) - b.get(
                "reachassist_tick_deadline_misses_total", 0.0
            )
            w = a.get("reachassist_pacing_windows_total", 0.0) - b.get(
                "reachassist_pacing_windows_total", 0.0
            )
            missed, windows = missed + m, windows + w
            shares.append(1.0 - m / w if w else 0.0)
            lag = max(lag, 1e3 * a.get("reachassist_session_max_lag_seconds", 0.0))
        return Case(
            runtime=self.runtime,
            sessions=n,
            api=api,
            on_time=1.0 - missed / windows if windows else 1.0,
            worst_session_on_time=min(shares, default=1.0),
            worst_lag_ms=lag,
            ended_early=ended,
            api_cpu_share=(cpu1 - cpu0) / wall,
            loop_cpu_share=(
                sum(wcpu1[w] - wcpu0[w] for w in wk) / wall if self.runtime == "process" else None
            ),
            worker_rss_mb=[r for r, _ in mem],
            worker_pss_mb=[p for _, p in mem],
        )

    def close(self) -> None:
        self.server.stop()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=int, default=30, help="length of each measurement")
    ap.add_argument(
        "--postgres",
        metavar="ADMIN_URL",
        help="run each server on a fresh PostgreSQL database made with this admin URL "
        "(default: a SQLite file each)",
    )
    ap.add_argument(
        "--client",
        choices=("fast", "requests"),
        default="fast",
        help="Locust's user class: FastHttpUser (default) or the requests-based HttpUser",
    )
    args = ap.parse_args(argv)
    out = HERE / "out"
    out.mkdir(exist_ok=True)
    cases: list[Case] = []
    with tempfile.TemporaryDirectory() as tmp, contextlib.ExitStack() as dbs:
        services = {
            r: Service(
                r,
                Path(tmp),
                dbs.enter_context(fresh_database(args.postgres)) if args.postgres else None,
            )
            for r in RUNTIMES
        }
        try:
            for n in LOADS:
                for runtime in RUNTIMES:
                    cases.append(services[runtime].measure(n, args.seconds, out, args.client))
                    c = cases[-1]
                    print(f"  measured {runtime}, {n} sessions: p99 {c.api['p99_ms']:.0f} ms, "
                          f"{100 * c.on_time:.2f} % on time", file=sys.stderr)  # fmt: skip
        finally:
            for s in services.values():
                s.close()
    result = {
        "seconds": args.seconds,
        "database": "postgresql" if args.postgres else "sqlite",
        "client": args.client,
        "target_rate_per_s": USERS * RATE,
        "cpus": os.cpu_count(),
        "cases": [asdict(c) for c in cases],
    }
    (out / "api_latency.json").write_text(json.dumps(result, indent=2))
    print(f"GET /sessions/{{id}}/trials at {USERS * RATE:.0f} req/s, {args.seconds} s each, "
          f"{os.cpu_count()} CPUs; 5 ms pacing windows; Locust's {args.client} client")  # fmt: skip
    print(f"{'runtime':8} {'sessions':>8} {'req/s':>6} {'p50 ms':>7} {'p99 ms':>7} "
          f"{'max ms':>7} {'failed':>6} {'on time %':>10} {'worst %':>8} {'lag ms':>7} "
          f"{'API CPU':>8} {'loops CPU':>9} {'load CPU':>8} {'worker RSS/PSS MB':>18}")  # fmt: skip
    for c in cases:
        a = c.api
        loops = f"{100 * c.loop_cpu_share:8.1f}%" if c.loop_cpu_share is not None else f"{'-':>9}"
        mem = f"{max(c.worker_rss_mb):.0f}/{max(c.worker_pss_mb):.0f}" if c.worker_rss_mb else "-"
        print(
            f"{c.runtime:8} {c.sessions:8d} {a['rate_per_s']:6.1f} {a['p50_ms']:7.1f} "
            f"{a['p99_ms']:7.1f} {a['max_ms']:7.1f} {a['failures']:6d} "
            f"{100 * c.on_time:10.3f} {100 * c.worst_session_on_time:8.3f} "
            f"{c.worst_lag_ms:7.1f} {100 * c.api_cpu_share:7.1f}% {loops} "
            f"{100 * a['cpu_share']:7.1f}% {mem:>18}"
        )
    target = next(c for c in cases if c.runtime == "process" and c.sessions == max(LOADS))
    ok = (
        all(c.api["failures"] == 0 and c.ended_early == 0 for c in cases)
        and target.on_time >= TARGET_ON_TIME
        and target.api["p99_ms"] <= TARGET_P99_MS
    )
    print(
        f"targets (process runtime, {max(LOADS)} sessions): on time >= {100 * TARGET_ON_TIME}% "
        f"(got {100 * target.on_time:.3f}), p99 <= {TARGET_P99_MS:.0f} ms "
        f"(got {target.api['p99_ms']:.0f}), no failed request: {'met' if ok else 'MISSED'}"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
