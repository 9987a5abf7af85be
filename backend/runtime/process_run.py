"""The loop in a device worker process (``SESSION_RUNTIME=process``, the default): forked from a
fork server that has the compiled loop loaded, supervised from the service by a thread per
session that exchanges typed messages with it over a pipe (heartbeats and commands in, the
loop's messages and the worker's beat out), with its watchdog: a worker that dies or falls
silent ends its session ``failed``, with the reason."""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session as OrmSession
from sqlalchemy.orm import sessionmaker

from backend.runtime import worker as worker_module
from backend.runtime.channel import (
    HEARTBEAT_PERIOD_S,
    WORKER_BUSY_GRACE_S,
    WORKER_HOLD_S,
    WORKER_SILENCE_S,
    WORKER_START_TIMEOUT_S,
    ChangeSetting,
    Command,
    Delivery,
    Heartbeat,
    Pause,
    ProtectiveStop,
    Resume,
    SessionConfig,
    Stop,
    WorkerArgs,
    WorkerBeat,
    raise_priority,
)
from backend.runtime.live import LiveViews, SessionRecording
from backend.runtime.pacing import SharedEstop
from backend.runtime.procstate import BusyGrace
from backend.runtime.run import GROUP_S, QUEUE_SIZE, Runtime, SessionRun, follow
from backend.runtime.spool import read_spool, spools
from backend.runtime.writer import SessionWriter, import_spool, join_if_started
from backend.sim.messages import (
    End,
    StatusChange,
)

log = logging.getLogger(__name__)

_context_lock = threading.Lock()
_context: Any = None


def worker_context() -> Any:
    """The ``multiprocessing`` context of the device workers: a fork server that has imported
    the worker and the compiled loop once, so each worker starts as a fork of it (~10 ms,
    nothing of the service's threads or sockets in it)."""
    global _context
    with _context_lock:
        if _context is None:
            ctx = multiprocessing.get_context("forkserver")
            # each worker still runs the service's main script again before its first word
            # (multiprocessing's spawn preparation; CPython 3.11's fork server never preloads
            # it): cheap for ``reachassist``, up to seconds under a heavy main (pytest), hence
            # WORKER_START_TIMEOUT_S
            ctx.set_forkserver_preload(["backend.runtime.worker"])
            _context = ctx
        return _context


def warm_workers() -> None:
    """Start the fork server now (it imports the loop once: ~3 s here), so the first session's
    worker starts as fast as the next. Safe from any thread; a start waits for it."""
    from multiprocessing import forkserver

    worker_context()
    forkserver.ensure_running()


def worker_end_words(exitcode: int | None) -> str:
    """Why a worker ended without ending its session, in words."""
    if exitcode is None:
        return "the device worker did not end when asked"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = "unknown signal"
        return f"the device worker ended by signal {-exitcode} ({name})"
    if exitcode == worker_module.EXIT_SPOOLED:
        return (
            "the device worker did not hear from the service for too long: it held the arm, "
            "then gave the session up and spooled its data"
        )
    return f"the device worker exited with code {exitcode} before the session ended"


class ProcessSessionRun(SessionRun):
    """The loop in a device worker process, supervised by a thread of the service."""

    runtime: Runtime = "process"

    def __init__(
        self,
        session_id: int,
        config: SessionConfig,
        factory: sessionmaker[OrmSession],
        *,
        unit: int,
        spool_dir: Path,
        window: int = QUEUE_SIZE,
        recording: SessionRecording | None = None,
        views: LiveViews | None = None,
        hold_s: float = WORKER_HOLD_S,
    ) -> None:
        super().__init__(session_id, config, unit)
        self.factory = factory
        self.spool_dir = spool_dir
        self.writer = SessionWriter(
            session_id,
            config,
            self.spec.kind,
            factory,
            recording=recording,
            views=views,
            on_failure=self.protective,
            # the worker keeps every message until it is stored: a transaction may gather a
            # fifth of a second of them (fewer commits and recording calls) at no risk
            group_s=GROUP_S,
        )
        ctx = worker_context()
        self._estop = SharedEstop(ctx)
        self._conn, self._child = ctx.Pipe(duplex=True)
        self._send_lock = threading.Lock()
        args = WorkerArgs(
            session_id,
            unit,
            config,
            window,
            str(spool_dir),
            service_pid=os.getpid(),
            hold_s=hold_s,
        )
        self.proc = ctx.Process(
            target=worker_module.main,
            args=(args, self._child, self._estop),
            name=f"reachassist-worker-{config.device}-{unit}",
            daemon=True,
        )
        self.beat = WorkerBeat(0, 0, 0.0, False, None)
        self._pid: int | None = None
        #: how the worker's process ended (a signal as a negative number), once it has
        self.exitcode: int | None = None
        self._paused = False
        self.failure: str | None = None  # why the supervisor ended the session
        self.heartbeat_gap_s: float | None = 0.0
        #: how long the worker took from its start to its first word (None: not yet)
        self.start_s: float | None = None
        self._supervisor = threading.Thread(
            target=self._supervise, name=f"session-{session_id}-supervisor", daemon=True
        )

    def start(self) -> None:
        self.writer.start()
        self.proc.start()
        self._pid = self.proc.pid
        self._child.close()  # the worker's end: only the worker holds it now
        self._supervisor.start()

    def join(self, timeout: float | None = None) -> None:
        join_if_started(self._supervisor, timeout)
        self.writer.join(timeout)

    def _running(self) -> bool:
        return self._supervisor.is_alive()

    @property
    def misses(self) -> int:
        return self.beat.misses

    @property
    def windows(self) -> int:
        return self.beat.windows

    @property
    def max_lag_s(self) -> float:
        return self.beat.max_lag_s

    @property
    def estop_zeroed_at(self) -> float | None:
        return self.beat.estop_zeroed_at

    @property
    def paused(self) -> bool:
        return self._paused

    @property
    def pid(self) -> int | None:
        """The worker's process id once started (kept after its process object is closed)."""
        return self._pid

    def _command(self, cmd: Command) -> None:
        # the worker gone: the supervisor sees it and ends the session
        with self._send_lock, contextlib.suppress(BrokenPipeError, EOFError, OSError):
            self._conn.send(cmd)

    def _supervise(self) -> None:
        raise_priority("a session's supervisor thread")  # the heartbeats go out first
        try:
            got_end = self._watch()
        except Exception as exc:  # never leave a worker unsupervised: end it
            log.exception("session %s: its supervisor failed", self.session_id)
            self.failure = f"the device worker's supervisor failed: {type(exc).__name__}: {exc}"
            self.proc.kill()
            self.proc.join(1.0)
            got_end = False
        if not got_end:
            reason = self.failure or worker_end_words(self.proc.exitcode)
            self.failure = reason
            log.error("session %s: %s", self.session_id, reason)
            end = End("failed", reason)
            follow(self.live, self.spec, end)
            self.writer.queue.put(end)
        self.writer.ended.wait()
        self._conn.close()
        self._import_spools()
        # the worker has exited and was waited for: its process object's pipe to the fork
        # server is closed now, not when the run is forgotten (the service keeps its runs: one
        # descriptor a session for its life, as the soak found)
        self.exitcode = self.proc.exitcode
        with contextlib.suppress(ValueError):
            self.proc.close()

    def _watch(self) -> bool:
        """Heartbeats out, reports in, until the worker has ended; True if it said its end."""
        conn = self._conn
        got_end = False
        closed = False
        # a silent worker whose threads are runnable is starved by the machine, not hung: it
        # has until WORKER_BUSY_GRACE_S in all; stopped (SIGSTOP) or all asleep: hung now
        grace = BusyGrace(
            self.proc.pid or 0,
            WORKER_BUSY_GRACE_S,
            lambda silent: log.warning(
                "session %s: nothing from the device worker for %.0f ms, but it is working: "
                "waiting up to %.0f ms",
                self.session_id,
                1e3 * silent,
                1e3 * WORKER_BUSY_GRACE_S,
            ),
        )
        last_heard = started = time.monotonic()
        # until its first word the worker is starting, not silent (WORKER_START_TIMEOUT_S)
        heard = False
        next_heartbeat = last_sent = 0.0
        while True:
            now = time.monotonic()
            if now >= next_heartbeat:
                self._command(Heartbeat(self.writer.stored))
                if last_sent:
                    self.heartbeat_gap_s = max(self.heartbeat_gap_s or 0.0, now - last_sent)
                last_sent = now
                next_heartbeat = now + HEARTBEAT_PERIOD_S
            wait = max(0.0, next_heartbeat - now)
            try:
                # wait for the worker until the next heartbeat is due, then take all it sent
                if not closed and conn.poll(wait):
                    # take what it sent, but never past the next heartbeat: a worker running as
                    # fast as possible keeps the pipe full, and must still hear the service
                    while True:
                        got_end = self._receive(conn.recv()) or got_end
                        if time.monotonic() >= next_heartbeat or not conn.poll(0):
                            break
                    last_heard = time.monotonic()
                    if not heard:
                        heard, self.start_s = True, last_heard - started
                    continue
            except (EOFError, OSError):
                closed = True
            if not closed and not self.proc.is_alive():
                # what it sent just before it exited is still in the pipe: take it
                with contextlib.suppress(EOFError, OSError):
                    while conn.poll(0):
                        got_end = self._receive(conn.recv()) or got_end
            if closed or not self.proc.is_alive():
                self.proc.join(1.0)
                if self.proc.is_alive():  # it closed its end but did not exit
                    self.proc.kill()
                    self.proc.join(1.0)
                break
            late = time.monotonic() - (now + wait)
            if late > worker_module.OVERSLEEP_S:
                last_heard += late  # this thread was not running: not the worker's silence
            silent = time.monotonic() - last_heard
            if not heard:
                if silent > WORKER_START_TIMEOUT_S:
                    self.failure = (
                        f"the device worker did not start within {WORKER_START_TIMEOUT_S:.0f} s"
                        " and was ended"
                    )
                    self.proc.kill()
                    self.proc.join(1.0)
                    break
                continue
            if silent > WORKER_SILENCE_S and not grace.allows(silent):
                self.failure = (
                    f"the device worker stopped answering (nothing heard for "
                    f"{1e3 * silent:.0f} ms) and was ended"
                )
                self.proc.kill()
                self.proc.join(1.0)
                break
        return got_end

    def _receive(self, report: object) -> bool:
        """Take one of the worker's reports; True for the session's end."""
        match report:
            case Delivery(message=msg):
                self.writer.queue.put(msg)  # queued before anyone can act on what it says
                if isinstance(msg, StatusChange):
                    self._paused = msg.status == "paused"
                follow(self.live, self.spec, msg)
                return isinstance(msg, End)
            case WorkerBeat():
                self.beat = report
        return False

    def _import_spools(self) -> None:
        """A worker that lost this service for a while (it was stopped, or starved) spooled
        what was not stored before it exited: store it now."""
        for path in spools(self.spool_dir, self.session_id):
            try:
                added = import_spool(self.factory, read_spool(path), self.config)
                path.unlink()
                log.warning(
                    "session %s: %d records imported from %s", self.session_id, added, path.name
                )
            except Exception:
                log.exception(
                    "session %s: the spool %s could not be imported", self.session_id, path.name
                )

    # -- commands from the service -------------------------------------------------------------

    def pause(self) -> None:
        self._paused = True
        self._command(Pause())
        self.live.status = "paused"

    def resume(self) -> None:
        self._paused = False
        self._command(Resume())
        self.live.status, self.live.reason = "running", None

    def stop(self) -> None:
        self._command(Stop())

    def estop(self, who: str) -> None:
        self._estop.press(who)  # shared memory: read by the loop at its next tick

    def protective(self, reason: str) -> None:
        self._command(ProtectiveStop(reason))

    def change_setting(self, change_id: int, name: str, value: float) -> None:
        self._command(ChangeSetting(change_id, name, value))
