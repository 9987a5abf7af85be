"""A soak: the real service for a long stretch, as a busy clinic day runs it.

``python -m bench.soak [--minutes 30] [--database sqlite|postgresql]``: 8 real-time sessions
(4 exoskeleton, 4 end-effector, one on each unit) back to back, each slot starting a new
session as soon as its last one ends; the API read at 20 requests a second by a therapist's
pages' mix (4 pages at once); the live view watched throughout (recording streams and status
sockets of running sessions, opened again on the next session). It samples the service, its
fork server and every device worker, and checks at the end:

- the service's resident memory after the warm-up grows by less than 5 %, and so does each
  worker's over its life after its own warm-up (its session's first trial: the sample buffer
  then holds a trial; the service's metrics give each session's worker), and the fork server's;
- the service's open files and threads stay flat (the last quarter's median no higher than the
  first quarter's after the warm-up, give or take two), the database's connections apart: a
  pool opens one when more requests need one at once than ever before and keeps it, so they
  step up to a plateau, which must be within what the pools keep (``POOLED_CONNECTIONS``);
- every session ends ``completed`` (none failed), and every stored trial's samples are complete:
  one sample period apart from its first to its last, nothing missing (no lost chunk);
- no API request failed.

It prints the figures, writes them as JSON (``--out``), and exits 1 if a check fails. The suite
runs a 3-minute version (tests/runtime/test_soak.py); bench/README.md has the 30-minute figures.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import os
import statistics
import sys
import tempfile
import threading
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np
from sqlalchemy import make_url

from backend.core.db import REQUEST_POOL, WRITER_POOL
from bench.api_latency import fresh_database, memory_mb
from bench.service import METRICS_TOKEN, BenchService, client
from tests.databases import POSTGRES_ADMIN_URL

#: one slot a unit: (device, task, controller, virtual patient), four of each device kind
SLOTS = [
    ("exoskeleton", "table_to_mouth", "fasf_aan", "P07"),
    ("exoskeleton", "pick_and_place", "fasf_aan", "P03"),
    ("exoskeleton", "table_to_mouth", "fasf_aan", "P01"),
    ("exoskeleton", "pick_and_place", "fasf_aan", "P05"),
    ("end_effector", "circle_tracking", "motion_trend", "S01"),
    ("end_effector", "circle_tracking", "motion_trend", "S02"),
    ("end_effector", "circle_tracking", "motion_trend", "S03"),
    ("end_effector", "circle_tracking", "motion_trend", "S01"),
]
UNITS = 4
#: a session's trials (laps): short sessions, so that workers start and end all day
TRIALS = 2
#: the therapists' pages reading the API at once (the rate shared among them)
READERS = 4
RSS_GROWTH_MAX = 0.05
FLAT_SLACK = 2
#: open files and threads come and go with the sessions and streams open at a sample: flat
#: is the last quarter within this share of the first (a descriptor a session is hundreds)
FLAT_SHARE = 0.05
SAMPLE_S = 2.0


@dataclass
class Sample:
    t: float
    service_rss_mb: float
    fork_server_rss_mb: float
    fds: int
    threads: int
    #: the open files by kind (:func:`fd_kinds`): what grew, when the count does
    fd_kinds: dict[str, int] = field(default_factory=dict)


@dataclass
class WorkerLife:
    """A session's device worker, as the service's metrics report it
    (``reachassist_device_worker_rss_bytes`` by session), and when the session's first trial
    ended: the end of the worker's warm-up (its sample buffer at the session's trial length)."""

    session_id: int
    rss_mb: list[tuple[float, float]] = field(default_factory=list)  # (t, RSS)
    warm_at: float | None = None


@dataclass
class Result:
    minutes: float
    database: str
    sessions: int = 0
    completed: int = 0
    failed: list[str] = field(default_factory=list)
    trials_checked: int = 0
    incomplete_trials: list[str] = field(default_factory=list)
    requests: int = 0
    failed_requests: int = 0
    request_rate: float = 0.0
    streams_opened: int = 0
    service_rss_growth: float = 0.0
    fork_server_rss_growth: float = 0.0
    worst_worker_rss_growth: float = 0.0
    #: that worker's RSS (MB) every sample of its life, and the sample its first trial ended
    worst_worker_rss_mb: list[float] = field(default_factory=list)
    worst_worker_warm_sample: int = 0
    workers_seen: int = 0
    fds_first_last: tuple[float, float] = (0.0, 0.0)
    #: each kind of open file's median over the first and the last quarter (after warm-up)
    fd_kinds_first_last: dict[str, tuple[float, float]] = field(default_factory=dict)
    threads_first_last: tuple[float, float] = (0.0, 0.0)
    #: the service's RSS (MB) at each tenth of the run: a leak climbs, a warm-up levels off
    service_rss_by_tenth: list[float] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)


def _status(pid: int) -> tuple[int, int]:
    """(open files, threads) of a process."""
    fds = len(list(Path(f"/proc/{pid}/fd").iterdir()))
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("Threads:"):
            return fds, int(line.split()[1])
    return fds, 0


#: a database connection's open file: SQLite's main file, or a socket to PostgreSQL
DATABASE = "database connection"
DATABASE_KINDS = (DATABASE, "database wal", "database shm", "database journal")
#: what the service's pools keep open at most (each its size: a connection over it, the
#: pool's overflow, is closed when it comes back), and a few more: SQLite keeps the file of a
#: connection closed while another holds a lock on it, for the next one it opens
POOLED_CONNECTIONS = int(REQUEST_POOL["pool_size"] + WRITER_POOL["pool_size"]) + 2 * FLAT_SLACK


def _without(
    first: list[Sample], last: list[Sample], kinds: tuple[str, ...]
) -> tuple[float, float]:
    """The medians of the open files over ``first`` and ``last``, those of ``kinds`` apart."""

    def rest(x: Sample) -> int:
        return x.fds - sum(x.fd_kinds.get(k, 0) for k in kinds)

    return statistics.median(map(rest, first)), statistics.median(map(rest, last))


def _database_sockets(pid: int, port: int) -> set[str]:
    """The inodes of ``pid``'s TCP sockets to ``port`` (a PostgreSQL server's connections)."""
    found = set()
    for table in ("tcp", "tcp6"):
        with contextlib.suppress(OSError):
            for line in Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]:
                cols = line.split()
                if int(cols[2].rpartition(":")[2], 16) == port:
                    found.add(cols[9])
    return found


def fd_kinds(pid: int, database_port: int | None = None) -> dict[str, int]:
    """A process's open files by kind: a database connection's (SQLite's main file, or a socket
    to PostgreSQL's ``database_port``), SQLite's ``-wal`` and ``-shm``, a socket, a pipe, an
    anonymous inode (eventfd, epoll), a recording (``.rrd``), any other file by its suffix."""
    kinds: Counter[str] = Counter()
    to_db = _database_sockets(pid, database_port) if database_port else set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:  # closed since the listing
            continue
        if target.startswith("socket:[") and target[8:-1] in to_db:
            kinds[DATABASE] += 1
        elif target.startswith(("socket:", "pipe:")):
            kinds[target.partition(":")[0]] += 1
        elif target.startswith("anon_inode:"):
            kinds[target.removeprefix("anon_inode:").strip("[]")] += 1
        elif target.endswith(("-wal", "-shm", "-journal")):
            kinds["database " + target.rpartition("-")[2]] += 1
        elif target.endswith((".db", ".sqlite")):
            kinds[DATABASE] += 1
        else:
            kinds[Path(target).suffix or target] += 1
    return dict(kinds)


class Soak:
    def __init__(
        self, svc: BenchService, minutes: float, rate: float, database_port: int | None = None
    ) -> None:
        self.svc = svc
        self.database_port = database_port  # PostgreSQL's: its connections are sockets
        self.seconds = 60.0 * minutes
        self.rate = rate
        self.t0 = time.monotonic()
        self.end = self.t0 + self.seconds
        self.warm_s = min(120.0, 0.15 * self.seconds)
        self.stop = threading.Event()
        self.lock = threading.Lock()
        self.current: dict[int, int] = {}  # slot -> running session id
        self.ended: list[tuple[int, str, str | None]] = []  # (session, status, reason)
        self.samples: list[Sample] = []
        self.lives: dict[int, WorkerLife] = {}
        self.requests = self.failed_requests = self.streams = 0
        self.errors: list[str] = []
        self.http = client(base_url=f"{svc.base}/api/v1", headers=svc.h, timeout=30)

    def now(self) -> float:
        return time.monotonic() - self.t0

    # -- the sessions -----------------------------------------------------------------------

    def slot(self, k: int) -> None:
        device, task, controller, profile = SLOTS[k]
        patient = self.svc.patient()
        while time.monotonic() < self.end and not self.stop.is_set():
            sid = self.svc.create(
                patient,
                device=device,
                task=task,
                controller=controller,
                trials=TRIALS,
                speed="realtime",
                sim_profile=profile,
            )
            self.svc.start(sid)
            with self.lock:
                self.current[k] = sid
            polls = 0
            while True:
                status = self.svc.status(sid)
                if status not in ("running", "paused", "configured"):
                    break
                if time.monotonic() >= self.end + 300:  # a session that never ends
                    break
                polls += 1
                if polls % 4 == 0:  # every 2 s until the first trial has ended (a page's read)
                    self._first_trial(sid)
                time.sleep(0.5)
            row = self.http.get(f"/sessions/{sid}").json()
            with self.lock:
                self.current.pop(k, None)
                self.ended.append((sid, row["status"], row.get("status_reason")))

    # -- the API and the live view ------------------------------------------------------------

    def reads(self, k: int) -> None:
        """Reader ``k`` of :data:`READERS` (a therapist's page, its own connection), paced at
        its share of the rate: a slow answer on a loaded host delays that page only."""
        pages = itertools.cycle(["sessions", "session", "trials", "patients", "me", "devices"])
        for _ in range(k):
            next(pages)
        period = READERS / self.rate
        http = client(base_url=f"{self.svc.base}/api/v1", headers=self.svc.h, timeout=30)
        nxt = time.monotonic() + k * period / READERS
        n = 0
        while time.monotonic() < self.end:
            time.sleep(max(0.0, nxt - time.monotonic()))
            with self.lock:
                sids = list(self.current.values())
            sid = sids[n % len(sids)] if sids else None
            n += 1
            path = {
                "sessions": "/sessions?limit=50",
                "session": f"/sessions/{sid}" if sid else "/health",
                "trials": f"/sessions/{sid}/trials" if sid else "/health",
                "patients": "/patients?limit=50",
                "me": "/auth/me",
                "devices": "/devices",
            }[next(pages)]
            try:
                ok = http.get(path).status_code < 400
            except httpx.HTTPError:
                ok = False
            with self.lock:
                self.requests += 1
                self.failed_requests += not ok
            nxt += period
        http.close()

    def watch(self, k: int) -> None:
        """The recording stream of slot ``k``'s running session, read to its end, then the
        next session's."""
        stream = client(base_url=f"{self.svc.base}/api/v1", headers=self.svc.h, timeout=30)
        seen: set[int] = set()
        while time.monotonic() < self.end:
            with self.lock:
                sid = self.current.get(k)
            if sid is None or sid in seen:
                time.sleep(0.5)
                continue
            seen.add(sid)
            with (
                contextlib.suppress(httpx.HTTPError),
                stream.stream("GET", f"/sessions/{sid}/recording/stream") as r,
            ):
                if r.status_code == 200:
                    self.streams += 1
                    for _ in r.iter_bytes():
                        if time.monotonic() >= self.end:
                            break
        stream.close()

    def status_socket(self, k: int) -> None:
        """The live status socket of slot ``k``'s running session, read until it closes."""
        from websockets.exceptions import WebSocketException
        from websockets.sync.client import connect

        url = self.svc.base.replace("http", "ws", 1) + "/api/v1/sessions/{}/live"
        seen: set[int] = set()
        while time.monotonic() < self.end:
            with self.lock:
                sid = self.current.get(k)
            if sid is None or sid in seen:
                time.sleep(0.5)
                continue
            seen.add(sid)
            bearer: Any = ["bearer", self.svc.token]  # the token as the second subprotocol
            with (
                contextlib.suppress(WebSocketException, OSError, TimeoutError),
                connect(url.format(sid), subprotocols=bearer) as ws,
            ):
                self.streams += 1
                while time.monotonic() < self.end:
                    ws.recv(timeout=5)

    # -- the process -----------------------------------------------------------------------

    def _life(self, sid: int) -> WorkerLife:
        with self.lock:
            return self.lives.setdefault(sid, WorkerLife(sid))

    def _first_trial(self, sid: int) -> None:
        """Mark the end of session ``sid``'s worker's warm-up once its first trial has ended (a
        trial is listed from its start, ``in_progress`` until its end)."""
        life = self._life(sid)
        if life.warm_at is not None:
            return
        with contextlib.suppress(httpx.HTTPError):
            r = self.http.get(f"/sessions/{sid}/trials")
            if r.status_code == 200 and any(t["kind"] != "in_progress" for t in r.json()):
                life.warm_at = self.now()

    def _workers_rss(self, metrics: httpx.Client) -> None:
        """Every running session's worker RSS, from the service's own metrics."""
        from prometheus_client.parser import text_string_to_metric_families

        try:
            r = metrics.get("/metrics")
        except httpx.HTTPError:
            return
        if r.status_code != 200:
            return
        t = self.now()
        for family in text_string_to_metric_families(r.text):
            if family.name == "reachassist_device_worker_rss_bytes":
                for sample in family.samples:
                    sid = int(sample.labels["session_id"])
                    self._life(sid).rss_mb.append((t, sample.value / 1e6))

    def sample(self) -> None:
        pid = self.svc.server.proc.pid
        forks = [c for c in _children(pid)]
        metrics = client(
            base_url=f"{self.svc.base}/api/v1",
            headers={"Authorization": f"Bearer {METRICS_TOKEN}"},
            timeout=30,
        )
        while time.monotonic() < self.end:
            t = self.now()
            fds, threads = _status(pid)
            fork_rss = max((memory_mb(f)[0] for f in forks), default=0.0)
            self.samples.append(
                Sample(
                    t, memory_mb(pid)[0], fork_rss, fds, threads, fd_kinds(pid, self.database_port)
                )
            )
            self._workers_rss(metrics)
            forks = _children(pid) or forks
            time.sleep(SAMPLE_S)
        metrics.close()

    def run(self) -> None:
        threads = [threading.Thread(target=self.slot, args=(k,), daemon=True) for k in range(8)]
        threads += [
            threading.Thread(target=self.reads, args=(k,), daemon=True) for k in range(READERS)
        ]
        threads += [threading.Thread(target=self.watch, args=(k,), daemon=True) for k in (0, 4)]
        threads += [
            threading.Thread(target=self.status_socket, args=(k,), daemon=True) for k in (1, 5)
        ]
        threads += [threading.Thread(target=self.sample, daemon=True)]
        for th in threads:
            th.start()
        for th in threads:
            th.join(self.seconds + 600)


def _children(pid: int) -> list[int]:
    from bench.api_latency import children

    return children(pid)


def _life_growth(life: WorkerLife) -> float | None:
    """A worker's RSS from the end of its warm-up (its session's first trial ended: the sample
    buffer at the session's trial length, the libraries' pages in) to the end of its life, the
    median of the first and of the last third of those samples; None for a life too short to
    say (a session that ended before two samples of its second trial)."""
    if life.warm_at is None:
        return None
    after = [v for t, v in life.rss_mb if t >= life.warm_at]
    if len(after) < 4:
        return None
    k = len(after) // 3 or 1
    base = statistics.median(after[:k])
    return (statistics.median(after[-k:]) - base) / base


def _growth(series: list[tuple[float, float]], warm_s: float) -> float | None:
    """(last - at warm-up) / at warm-up of a (t, value) series, after ``warm_s`` from its start;
    None for a series too short to say."""
    if not series:
        return None
    start = series[0][0] + warm_s
    after = [v for t, v in series if t >= start]
    if len(after) < 3:
        return None
    base = statistics.median(after[:3])
    return (statistics.median(after[-3:]) - base) / base


def _complete(http: httpx.Client, sid: int) -> tuple[int, list[str]]:
    """How many of the session's trials were checked, and those whose samples are not."""
    bad = []
    trials = http.get(f"/sessions/{sid}/trials").json()
    for tr in trials:
        r = http.get(f"/trials/{tr['id']}/signals")
        t = np.asarray(r.json()["columns"]["t"]) if r.status_code == 200 else np.array([])
        steps = np.diff(t)
        # one sample period apart throughout (the device's own rate): a lost chunk is a gap
        period = float(np.median(steps)) if len(steps) else 0.0
        even = np.isclose(steps, period, rtol=1e-6, atol=1e-9)
        if len(t) < 2 or period <= 0.0 or not even.all():
            bad.append(
                f"session {sid} trial {tr['index']}: {len(t)} samples, {int((~even).sum())} gaps"
            )
    return len(trials), bad


def _judge_files(samples: list[Sample], warm_s: float, result: Result) -> None:
    """The service's open files and threads after ``warm_s``: their figures into ``result``,
    and what grew into its problems."""
    after = [x for x in samples if x.t >= warm_s]
    q = max(1, len(after) // 4)
    for name in ("fds", "threads"):
        first = statistics.median(getattr(x, name) for x in after[:q])
        last = statistics.median(getattr(x, name) for x in after[-q:])
        setattr(result, f"{name}_first_last", (first, last))
    for k in sorted({k for x in after for k in x.fd_kinds}):
        result.fd_kinds_first_last[k] = (
            statistics.median(x.fd_kinds.get(k, 0) for x in after[:q]),
            statistics.median(x.fd_kinds.get(k, 0) for x in after[-q:]),
        )
    # the database's connections are the pools': a pool opens one when more requests or
    # writers than ever before need one at once, and keeps it (up to its size), so their
    # count steps up to a plateau within the pools' sizes (a leak goes past them); the rest
    # of the open files, and the threads, stay flat
    flat = {
        "threads": result.threads_first_last,
        "fds": _without(after[:q], after[-q:], DATABASE_KINDS),
    }
    for name, (first, last) in flat.items():
        # the API's worker threads come and go with the requests in flight (anyio starts one
        # when all are busy and ends it after 10 s idle): one a reader more either way
        slack = FLAT_SLACK + (READERS if name == "threads" else 0)
        if last > first + max(slack, FLAT_SHARE * first):
            what = "open files (the database's apart)" if name == "fds" else name
            result.problems.append(f"the service's {what} grew: {first:g} -> {last:g}")
    connections = result.fd_kinds_first_last.get(DATABASE, (0.0, 0.0))[1]
    if connections > POOLED_CONNECTIONS:
        result.problems.append(
            f"the service holds {connections:g} database connections, more than its pools "
            f"keep ({POOLED_CONNECTIONS})"
        )


def _judge(s: Soak, result: Result) -> None:
    """The run's figures into ``result``, and what fails a check into its problems."""
    result.sessions = len(s.ended)
    result.completed = sum(status == "completed" for _, status, _ in s.ended)
    result.failed = [f"{sid}: {st} ({why})" for sid, st, why in s.ended if st != "completed"]
    for sid, status, _ in s.ended:
        if status == "completed":
            n, bad = _complete(s.http, sid)
            result.trials_checked += n
            result.incomplete_trials += bad
    result.requests, result.failed_requests = s.requests, s.failed_requests
    result.request_rate = s.requests / s.seconds
    result.streams_opened = s.streams
    svc_series = [(x.t, x.service_rss_mb) for x in s.samples]
    fork_series = [(x.t, x.fork_server_rss_mb) for x in s.samples if x.fork_server_rss_mb]
    result.service_rss_growth = _growth(svc_series, s.warm_s) or 0.0
    step = max(1, len(svc_series) // 10)
    result.service_rss_by_tenth = [round(v, 1) for _, v in svc_series[::step]]
    result.fork_server_rss_growth = _growth(fork_series, s.warm_s) or 0.0
    grown = [(g, life) for life in s.lives.values() if (g := _life_growth(life)) is not None]
    if grown:
        worst, life = max(grown, key=lambda x: x[0])
        result.worst_worker_rss_growth = worst
        result.worst_worker_rss_mb = [round(v, 1) for _, v in life.rss_mb]
        warm = life.warm_at or 0.0
        result.worst_worker_warm_sample = sum(t < warm for t, _ in life.rss_mb)
    result.workers_seen = len(grown)
    _judge_files(s.samples, s.warm_s, result)
    for what, growth in (
        ("the service's", result.service_rss_growth),
        ("the fork server's", result.fork_server_rss_growth),
        ("a worker's (over its life)", result.worst_worker_rss_growth),
    ):
        if growth >= RSS_GROWTH_MAX:
            result.problems.append(f"{what} RSS grew {100 * growth:.1f} %")
    if result.failed:
        result.problems.append(f"{len(result.failed)} sessions did not complete")
    if result.incomplete_trials:
        result.problems.append(f"{len(result.incomplete_trials)} trials lost samples")
    if result.failed_requests:
        result.problems.append(f"{result.failed_requests} API requests failed")
    if result.sessions < len(SLOTS) or result.trials_checked == 0:
        result.problems.append("too few sessions ran to say anything")


def soak(minutes: float, database: str = "sqlite", rate: float = 20.0) -> Result:
    """Run the soak for ``minutes`` on a new database of ``database``'s kind."""
    result = Result(minutes=minutes, database=database)
    with contextlib.ExitStack() as stack:
        tmp = stack.enter_context(tempfile.TemporaryDirectory(prefix="reachassist-soak-"))
        url = None
        if database == "postgresql":
            url = stack.enter_context(fresh_database(POSTGRES_ADMIN_URL))
        # the run's therapist stays signed in for the whole run (a token lives 30 minutes)
        svc = BenchService(
            "process",
            Path(tmp),
            units=UNITS,
            database_url=url,
            token_minutes=min(720, int(minutes) + 15),
        )
        stack.callback(svc.stop)
        s = Soak(svc, minutes, rate, make_url(url).port or 5432 if url else None)
        stack.callback(s.http.close)
        s.run()
        _judge(s, result)
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--database", choices=["sqlite", "postgresql"], default="sqlite")
    ap.add_argument("--rate", type=float, default=20.0, help="API requests a second")
    ap.add_argument("--out", type=Path, default=Path("bench/out/soak.json"))
    a = ap.parse_args(argv)
    r = soak(a.minutes, a.database, a.rate)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(asdict(r), indent=2) + "\n")
    print(
        f"soak of {r.minutes:g} min on {r.database}: {r.sessions} sessions, {r.completed} "
        f"completed, {r.trials_checked} trials checked ({len(r.incomplete_trials)} incomplete); "
        f"{r.requests} requests ({r.request_rate:.1f}/s, {r.failed_requests} failed); "
        f"{r.streams_opened} streams opened"
    )
    print(
        f"RSS growth after warm-up: service {100 * r.service_rss_growth:+.1f} %, fork server "
        f"{100 * r.fork_server_rss_growth:+.1f} %, worst of {r.workers_seen} workers "
        f"{100 * r.worst_worker_rss_growth:+.1f} %; open files {r.fds_first_last[0]:g} -> "
        f"{r.fds_first_last[1]:g}, threads {r.threads_first_last[0]:g} -> "
        f"{r.threads_first_last[1]:g}"
    )
    print("the service's RSS (MB) by tenth of the run:", r.service_rss_by_tenth)
    print(
        "the worst worker's RSS (MB) over its life:",
        r.worst_worker_rss_mb,
        f"(its first trial ended at sample {r.worst_worker_warm_sample})",
    )
    print(
        "its open files by kind (first -> last quarter):",
        ", ".join(f"{k} {a:g} -> {b:g}" for k, (a, b) in r.fd_kinds_first_last.items()),
    )
    for p in r.problems:
        print(f"PROBLEM: {p}")
    return 1 if r.problems else 0


if __name__ == "__main__":
    sys.exit(main())
