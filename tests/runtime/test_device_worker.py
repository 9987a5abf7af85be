"""The device worker and its watchdogs, against the real server (``reachassist serve``, process
runtime, both databases):

1. ``kill -9`` of the API mid-session: the worker's channel closes, it holds the arm, spools what
   was not stored and exits; the next start marks the session ``interrupted`` and imports the
   spool, so the stored samples equal those the loop generated up to the safe stop (checked
   against the same protocol replayed here, sample for sample);
2. ``kill -9`` of the worker: the session ends ``failed`` "ended by signal 9" within 500 ms, the
   chunks received are kept, the unit is free and the next session on it runs;
3. ``SIGSTOP`` of the worker (hung): the same, "stopped answering".
"""

from __future__ import annotations

import os
import signal
import stat
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from sqlalchemy import func, select
from sqlalchemy.orm import Session as OrmSession

from backend.core.config import Settings
from backend.core.db import make_engine
from backend.devices.play import run_protocol
from backend.models import Session, SignalChunk, Trial
from backend.runtime.spool import read_spool
from backend.sim import signal_codec
from backend.sim.loop import LoopHooks, StopFlag
from tests.api.helpers import PASSWORD, PATIENT, body
from tests.serving import Server, database_with_users

EMAIL = "worker@w.example"


def descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (the fork server and its device workers)."""
    out: list[int] = []
    todo = [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                kids = [int(k) for k in (task / "children").read_text().split()]
            except OSError:
                continue
            out += kids
            todo += kids
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def worker_pids(server: Server) -> list[int]:
    """The device workers of a server: the children of its fork server."""
    kids = descendants(server.proc.pid)
    return [p for p in kids if Path(f"/proc/{p}/stat").exists() and _ppid(p) in kids]


def _ppid(pid: int) -> int:
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
    except (OSError, IndexError, ValueError):
        return -1


class Served:
    def __init__(self, url: str, data_dir: Path, **env: str) -> None:
        self.settings = Settings(DATABASE_URL=url, DATA_DIR=data_dir)
        self.env = {"DATABASE_URL": url, "DATA_DIR": str(data_dir), **env}
        self.data_dir = data_dir

    def serve(self) -> Server:
        server = Server(self.data_dir, self.env)
        server.wait_healthy()
        return server

    def chunks(self, sid: int) -> int:
        engine = make_engine(self.settings)
        try:
            with OrmSession(engine) as db:
                n = db.scalar(
                    select(func.count())
                    .select_from(SignalChunk)
                    .join(Trial, SignalChunk.trial_id == Trial.id)
                    .where(Trial.session_id == sid)
                )
                return int(n or 0)
        finally:
            engine.dispose()

    def signals(self, sid: int) -> dict[int, dict[str, np.ndarray]]:
        """Trial index -> its stored signals, in order."""
        engine = make_engine(self.settings)
        out: dict[int, dict[str, np.ndarray]] = {}
        try:
            with OrmSession(engine) as db:
                for trial in db.scalars(
                    select(Trial).where(Trial.session_id == sid).order_by(Trial.index)
                ):
                    blocks = [
                        signal_codec.decode(c.data)
                        for c in db.scalars(
                            select(SignalChunk)
                            .where(SignalChunk.trial_id == trial.id)
                            .order_by(SignalChunk.seq)
                        )
                    ]
                    out[trial.index] = {
                        k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]
                    }
        finally:
            engine.dispose()
        return out

    def session(self, sid: int) -> Session:
        engine = make_engine(self.settings)
        try:
            with OrmSession(engine) as db:
                row = db.get(Session, sid)
                assert row is not None
                db.expunge(row)
                return row
        finally:
            engine.dispose()


@pytest.fixture
def served(database_url: str, tmp_path: Path) -> Served:
    database_with_users(database_url, tmp_path, {EMAIL: "therapist"})
    return Served(database_url, tmp_path, SIM_DEVICE_UNITS="1", SESSION_RUNTIME="process")


_MRNS = iter(range(1, 1_000_000))


def start(server: Server, h: dict[str, str], **kw: Any) -> dict[str, Any]:
    patient = {**PATIENT, "mrn": f"W-{next(_MRNS)}"}
    pid = httpx.post(f"{server.base}/api/v1/patients", json=patient, headers=h).json()["id"]
    s = httpx.post(f"{server.base}/api/v1/sessions", json=body(pid, **kw), headers=h).json()
    r = httpx.post(f"{server.base}/api/v1/sessions/{s['id']}/start", headers=h)
    assert r.status_code == 202, r.text
    return dict(s)


def wait_chunks(served: Served, server: Server, sid: int, n: int) -> None:
    deadline = time.monotonic() + 60
    while served.chunks(sid) < n:
        assert time.monotonic() < deadline, server.output()
        time.sleep(0.1)


def replay(session: dict[str, Any], until_s: float) -> dict[int, dict[str, np.ndarray]]:
    """The same protocol played here, as fast as possible, up to simulated time ``until_s``:
    what the worker's loop generated, sample for sample."""
    got: dict[int, list[dict[str, np.ndarray]]] = {}
    flag = StopFlag()

    def sink(index: int, block: dict[str, np.ndarray]) -> bool:
        got.setdefault(index, []).append(block)
        return True

    def pace(t: float) -> None:
        if t >= until_s + 0.01:
            flag.stop()

    run_protocol(
        session["task"],
        session["sim_profile"],
        session["controller"],
        trials=session["trials"],
        seed=session["seed"],
        hooks=LoopHooks(pace=pace, stop=flag, sink=sink),
        **session["params"],
    )
    return {i: {k: np.concatenate([b[k] for b in bs]) for k in bs[0]} for i, bs in got.items()}


@pytest.mark.timing
def test_kill_9_of_the_api_spools_the_unstored_samples_and_the_restart_imports_them(
    served: Served,
) -> None:
    server = served.serve()
    try:
        h = server.login(EMAIL, PASSWORD)
        s = start(server, h, speed=5.0, trials=5)
        sid = s["id"]
        wait_chunks(served, server, sid, 20)
        workers = worker_pids(server)
        assert len(workers) == 1, workers
        server.kill()
    finally:
        server.stop()
    # the worker holds the arm, spools and exits on its own
    spool = served.data_dir / "spool"
    deadline = time.monotonic() + 5
    while not list(spool.glob(f"session-{sid}-*.jsonl")):
        assert time.monotonic() < deadline, "no spool written"
        time.sleep(0.05)
    deadline = time.monotonic() + 5
    while alive(workers[0]):
        assert time.monotonic() < deadline, "the orphaned worker did not exit"
        time.sleep(0.05)
    (file,) = spool.glob(f"session-{sid}-*.jsonl")
    assert stat.S_IMODE(file.stat().st_mode) == 0o600
    assert stat.S_IMODE(spool.stat().st_mode) == 0o700
    assert not list(spool.glob("*.partial"))
    before = served.chunks(sid)
    assert served.session(sid).status == "running"  # as the crash left it

    again = served.serve()
    try:
        h = again.login(EMAIL, PASSWORD)
        row = httpx.get(f"{again.base}/api/v1/sessions/{sid}", headers=h).json()
        assert row["status"] == "interrupted", row
        reason = row["status_reason"]
        assert "stopped while it ran" in reason and "held the arm" in reason
        assert "no heartbeat" in reason or "channel to the service closed" in reason
        assert not list(spool.glob("*.jsonl"))  # imported, then removed
        assert served.chunks(sid) > before  # the spool added what the dead service had not
        stored = served.signals(sid)
        last_t = max(float(sig["t"][-1]) for sig in stored.values())
        reference = replay(s, last_t)
        for index, sig in stored.items():
            ref = reference[index]
            n = len(sig["t"])
            assert np.array_equal(sig["t"], ref["t"][:n]), f"trial {index}: samples differ"
            if index == max(stored):  # the last trial ends at the safe stop
                assert sig["t"][-1] == last_t
                n -= 1  # its last tick is the protective stop's (zero assistance)
            else:
                assert n == len(ref["t"])  # every sample of an earlier trial
            for name in sig:
                assert np.array_equal(sig[name][:n], ref[name][:n]), f"{name} of trial {index}"
        # the interrupted session cannot start again; the unit is free for the next one
        r = httpx.post(f"{again.base}/api/v1/sessions/{sid}/start", headers=h)
        assert r.status_code == 409 and "interrupted" in r.json()["detail"]
        nxt = start(again, h, trials=2)
        done = _wait(again, h, nxt["id"], {"completed"})
        assert done["status"] == "completed"
    finally:
        again.stop()


def _wait(server: Server, h: dict[str, str], sid: int, want: set[str]) -> dict[str, Any]:
    deadline = time.monotonic() + 120
    while True:
        row = dict(httpx.get(f"{server.base}/api/v1/sessions/{sid}", headers=h).json())
        if row["status"] in want:
            return row
        assert time.monotonic() < deadline, row
        time.sleep(0.02)


@contextmanager
def one_worker_running(served: Served) -> Iterator[tuple[Server, dict[str, str], int, int]]:
    """A server with one real-time session running in its device worker (10 chunks stored):
    the server, the therapist's headers, the session's id and the worker's pid."""
    server = served.serve()
    try:
        h = server.login(EMAIL, PASSWORD)
        sid = start(server, h, speed="realtime", trials=3)["id"]
        wait_chunks(served, server, sid, 10)
        (worker,) = worker_pids(server)
        yield server, h, sid, worker
    finally:
        server.stop()


@pytest.mark.timing
@pytest.mark.parametrize(
    ("how", "words"),
    [
        (signal.SIGKILL, "the device worker ended by signal 9 (SIGKILL)"),
        (signal.SIGSTOP, "the device worker stopped answering"),
    ],
    ids=["kill-9", "sigstop"],
)
def test_a_worker_that_dies_or_hangs_fails_its_session_in_words_and_frees_the_unit(
    served: Served, how: signal.Signals, words: str
) -> None:
    with one_worker_running(served) as (server, h, sid, worker):
        received = served.chunks(sid)
        t0 = time.monotonic()
        os.kill(worker, how)
        row = _wait(server, h, sid, {"failed"})
        seen_s = time.monotonic() - t0
        assert words in row["status_reason"], row
        if how == signal.SIGSTOP:
            heard = int(row["status_reason"].split("nothing heard for ")[1].split(" ms")[0])
            assert heard <= 500  # the supervisor's own count of the silence
        assert seen_s <= 1.0, f"the service saw it after {seen_s:.3f} s"
        deadline = time.monotonic() + 5
        while alive(worker):
            assert time.monotonic() < deadline, "the worker is still there"
            time.sleep(0.05)
        assert served.chunks(sid) >= received  # every chunk received is kept
        live = httpx.get(f"{server.base}/api/v1/devices", headers=h).json()
        exo = next(d for d in live if d["id"] == "exoskeleton")
        assert exo["units"] == 1 and exo["units_in_use"] == 0  # the unit is free again
        nxt = start(server, h, trials=2)
        assert _wait(server, h, nxt["id"], {"completed", "failed"})["status"] == "completed"


@pytest.mark.timing
def test_a_service_that_stops_answering_for_a_while_finds_its_session_held_to_resume(
    served: Served,
) -> None:
    """The API process stopped for 1.5 s (SIGSTOP: as busy as a host can make it, and more):
    the worker hears no heartbeat, holds the arm within 250 ms (a protective stop) and waits.
    Let go, the service finds the session paused, in words the therapist reads, its trials so
    far kept; resumed, it completes every trial (an attacker's probe found such a session
    ended "failed" after one missed heartbeat)."""
    with one_worker_running(served) as (server, h, sid, worker):
        before = served.chunks(sid)
        os.kill(server.proc.pid, signal.SIGSTOP)
        try:
            time.sleep(1.5)
            assert alive(worker), "the worker gave the session up"
        finally:
            os.kill(server.proc.pid, signal.SIGCONT)
        row = _wait(server, h, sid, {"paused", "failed", "interrupted", "completed"})
        assert row["status"] == "paused", row
        reason = row["status_reason"]
        assert "protective stop" in reason and "the service did not answer for" in reason, row
        assert "the arm was held" in reason and "resume when ready" in reason, row
        assert not list((served.data_dir / "spool").glob("*.jsonl"))  # nothing given up
        assert served.chunks(sid) >= before
        time.sleep(0.5)  # held: it stays paused until the therapist resumes
        assert httpx.get(f"{server.base}/api/v1/sessions/{sid}", headers=h).json()["status"] == (
            "paused"
        )
        r = httpx.post(f"{server.base}/api/v1/sessions/{sid}/resume", headers=h)
        assert r.status_code == 202, r.text
        done = _wait(server, h, sid, {"completed", "failed", "interrupted", "stopped"})
        assert done["status"] == "completed", done
        trials = httpx.get(f"{server.base}/api/v1/sessions/{sid}/trials", headers=h).json()
        assert [t["index"] for t in trials] == [1, 2, 3]
        assert "the service answers again" in server.output()


@pytest.mark.timing
def test_a_service_gone_longer_than_the_hold_makes_the_worker_spool_and_exit_and_nothing_is_lost(
    served: Served,
) -> None:
    """The API process stopped for longer than the worker holds the arm for it (WORKER_HOLD_S,
    2 s here): the worker holds within 250 ms, then gives the session up, spools and exits. Let
    go again, the service finds its worker gone, ends the session in words and imports the
    spool: every sample up to the safe stop is stored."""
    served.env["WORKER_HOLD_S"] = "2"
    with one_worker_running(served) as (server, h, sid, worker):
        spool = served.data_dir / "spool"
        os.kill(server.proc.pid, signal.SIGSTOP)
        try:
            t0 = time.monotonic()
            while alive(worker):
                assert time.monotonic() - t0 < 8, "the worker did not leave a stopped service"
                time.sleep(0.01)
            gone_s = time.monotonic() - t0
            (file,) = spool.glob(f"session-{sid}-*.jsonl")
            header = read_spool(file).header
            assert "no heartbeat from the service for" in header.reason, header.reason
            silent_ms = int(header.reason.split(" for ")[1].split(" ms")[0])
            # the silence as the worker counts it: 250 ms, then the 2 s hold, less any time the
            # worker itself was not given a CPU (a starved machine's, not the service's silence)
            assert 250 <= silent_ms < 4000, header.reason
            assert 2.0 < gone_s < 5.0, gone_s  # held, then spooled and exited
        finally:
            os.kill(server.proc.pid, signal.SIGCONT)
        row = _wait(server, h, sid, {"failed", "interrupted"})
        assert "it held the arm, then gave the session up and spooled" in row["status_reason"], row
        deadline = time.monotonic() + 10
        while list(spool.glob("*.jsonl")):
            assert time.monotonic() < deadline, "the spool was not imported"
            time.sleep(0.05)
        stored = served.signals(sid)
        last_t = max(float(sig["t"][-1]) for sig in stored.values())
        assert last_t >= header.t_stop_s  # stored up to the safe stop
        nxt = start(server, h, trials=2)  # the unit is free again
        assert _wait(server, h, nxt["id"], {"completed", "failed"})["status"] == "completed"


def test_the_worker_has_no_database_and_no_web_framework() -> None:
    """What the device worker imports (the fork server preloads it): the loop, the devices and
    the channel; never the ORM, a database driver or the web framework."""
    import subprocess
    import sys

    code = (
        "import sys, backend.runtime.worker; "
        "print(sorted(m for m in ('sqlalchemy', 'backend.models', 'psycopg', 'fastapi', "
        "'starlette', 'backend.runtime.writer', 'backend.runtime.manager') if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    assert out.stdout.strip() == "[]", out.stdout
