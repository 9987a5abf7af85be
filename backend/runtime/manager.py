"""Session runtime: how a session's closed loop runs and is supervised by the service.

Two runtimes, one loop (``backend.devices.play.run_protocol``), chosen by ``SESSION_RUNTIME``:

- ``process`` (the default): a **device worker process** for the device unit the session runs
  on (``backend.runtime.worker``), forked from a fork server that has the compiled loop loaded.
  In the service a **supervisor thread** per session exchanges typed messages with it over a
  pipe (``backend.runtime.channel``): heartbeats and commands in, the loop's messages and the
  worker's beat out. The e-stop is a word of shared memory the loop reads every tick. The
  supervisor sees a worker that dies or stops answering within 500 ms and ends the session
  ``failed`` with the reason; the worker, hearing no heartbeat for 250 ms, holds the arm and
  spools what the service has not stored (``backend.runtime.spool``).
- ``thread``: the loop is a thread of the service (the same loop code; for tests and the
  embedded case).

Either way one writer thread (``backend.runtime.writer``) stores what the loop produces and
feeds the live recording; the loop never waits on the database. A full queue (thread) or a full
window of unstored messages (process) is a protective stop, never a silent drop. Pausing holds
the loop in its pacing hook (simulated time stands still).
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import queue
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from sqlalchemy import select, update
from sqlalchemy.orm import Session as OrmSession
from sqlalchemy.orm import sessionmaker

from backend.devices.declare import result_values
from backend.devices.kinds import SessionStatus
from backend.devices.registry import DeviceSpec, device
from backend.models import Session, utcnow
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
from backend.runtime.pacing import Pacer, SharedEstop, speed_factor, waits_for_the_writer
from backend.runtime.procstate import BusyGrace
from backend.runtime.relay import Action, CommandRelay, RelayedCommand, SettingPayload
from backend.runtime.spool import read_spool, spools
from backend.runtime.units import UnitLocks
from backend.runtime.writer import SessionWriter, import_spool, join_if_started
from backend.sim.loop import SettingChange, SettingsBox, StopFlag
from backend.sim.messages import (
    Chunk,
    End,
    Event,
    Message,
    SettingApplied,
    StatusChange,
    TrialDone,
)
from backend.sim.results import TrialRecord
from backend.viz.recording import STATE_NAMES

__all__ = [
    "ACTIVE",
    "TERMINAL",
    "LiveStatus",
    "ManagerBusyError",
    "Pacer",
    "ProcessSessionRun",
    "SessionConfig",
    "SessionManager",
    "SessionNotFoundError",
    "SessionRun",
    "SessionStateError",
    "ThreadSessionRun",
    "speed_factor",
]

log = logging.getLogger(__name__)

ACTIVE = tuple(s.value for s in SessionStatus if s.active)
TERMINAL = tuple(s.value for s in SessionStatus if s.terminal)
QUEUE_SIZE = 256  # ~25 s of 100 ms chunks: far more than a healthy writer ever lags
WRITER_WAIT_S = worker_module.WRITER_WAIT_S  # as fast as possible: how long the loop may wait
#: process runtime: how long the writer's transaction gathers the worker's messages
GROUP_S = 0.2
Runtime = Literal["process", "thread"]
RUNTIMES: tuple[Runtime, ...] = ("process", "thread")


class SessionStateError(ValueError):
    """The session is not in a state that allows the action."""


class RunsElsewhereError(SessionStateError):
    """The session runs on another service instance (and no relay can reach it)."""


class SessionNotFoundError(LookupError):
    """No session with that id."""


class ManagerBusyError(RuntimeError):
    """The manager could not take the request now (another start holds it): try again."""


@dataclass
class LiveStatus:
    """What the live view shows: status, automaton state, trial, latest torque, FA.

    Written by the loop's hooks (plain attribute writes), read by the service's threads."""

    status: str = "running"
    state: str = "Q0"
    state_since_s: float = 0.0
    t_s: float = 0.0
    trial: int = 0
    trials: int = 0
    assist: bool = False
    latest_torque_nm: float = 0.0
    latest_force_n: float | None = None
    tau_aan_nm: float | None = None
    #: the current phase's assistance onset, s after the phase's entry (None: none to wait for)
    assist_after_s: float | None = None
    last_fa: float | None = None
    last_trial: dict[str, Any] | None = None
    queue_depth: int = 0
    reason: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def assistance(self) -> str:
        """What the device gives now: ``off`` (paused, ended, or no assistance engaged), ``on``, or
        ``resisting`` (the trial's tau_AAN is negative, k > 1: the torque opposes the movement)."""
        if self.status != "running" or not self.assist:
            return "off"
        if self.latest_force_n is None and self.tau_aan_nm is not None and self.tau_aan_nm < 0.0:
            return "resisting"
        return "on"

    def assist_starts_in_s(self) -> float | None:
        """While a phase waits for its assistance onset: the seconds left (the phase's time
        limit, seed 1 Table 5); else None (already assisting, immediate, no assistance)."""
        after = self.assist_after_s
        if after is None or after <= 0.0 or self.assist or self.status not in ("running", "paused"):
            return None
        return max(0.0, after - max(0.0, self.t_s - self.state_since_s))

    def snapshot(self) -> dict[str, Any]:
        mode = self.assistance()
        return {
            "status": self.status,
            "state": self.state,
            "state_name": STATE_NAMES.get(int(self.state[1:]) if self.state[1:].isdigit() else -1),
            "time_in_state_s": max(0.0, self.t_s - self.state_since_s),
            "t_s": self.t_s,
            "trial": self.trial,
            "trials": self.trials,
            "assist": mode != "off",
            "assistance": mode,
            "latest_torque_nm": self.latest_torque_nm,
            "latest_force_n": self.latest_force_n,
            "tau_aan_nm": self.tau_aan_nm,
            "assist_starts_in_s": self.assist_starts_in_s(),
            "last_fa": self.last_fa,
            "last_trial": self.last_trial,
            "queue_depth": self.queue_depth,
            "reason": self.reason,
        }


def follow(live: LiveStatus, spec: DeviceSpec, msg: Message) -> None:
    """Bring the live status up to date with one of the loop's messages (either runtime)."""
    match msg:
        case Chunk(trial=index, block=block):
            live.trial = index
            if len(block["t"]):
                live.t_s = float(block["t"][-1])
                reading = spec.live_reading(block)
                if reading.torque_nm is not None:
                    live.latest_torque_nm = reading.torque_nm
                if reading.force_n is not None:
                    live.latest_force_n = reading.force_n
                live.assist = reading.engaged
        case Event():
            live.t_s = msg.t
            live.trial = msg.trial
            if msg.tau_aan_nm is not None:
                live.tau_aan_nm = msg.tau_aan_nm
            if msg.to_state != msg.from_state or msg.to_state != live.state:
                # a new state: its own time and its own onset (or none)
                live.state = msg.to_state
                live.state_since_s = msg.t
                live.assist_after_s = msg.assist_after_s
            else:
                # within the state (seed 1 Table 5's intra-state jump): the phase's onset has
                # come, the state's time goes on (a countdown must not start again here)
                live.assist_after_s = None
        case TrialDone(record=rec):
            values = result_values(rec.result)
            fa = values.get("fa")
            live.last_fa = float(fa) if isinstance(fa, float) else None
            live.last_trial = values
        case StatusChange(status=status, reason=reason) | End(status=status, reason=reason):
            live.status, live.reason = status, reason


class SessionRun:
    """One running session, whatever runs its loop: its live status, its writer, its commands.

    ``alive`` until its end is stored; ``misses`` / ``windows`` / ``max_lag_s`` are its pacing
    figures; ``estop_zeroed_at`` the ``time.monotonic()`` at which an e-stop's zero-assistance
    tick ran (``None`` before)."""

    runtime: Runtime

    def __init__(self, session_id: int, config: SessionConfig, unit: int) -> None:
        self.session_id = session_id
        self.config = config
        self.unit = unit
        self.spec = device(config.device)
        self.live = LiveStatus(trials=config.trials)
        self.writer: SessionWriter
        self.starting = True  # until start() has returned: counts as alive

    @property
    def ended(self) -> threading.Event:
        return self.writer.ended

    @property
    def recording(self) -> SessionRecording | None:
        return self.writer.recording

    @property
    def queue_depth(self) -> int:
        return self.writer.queue.qsize()

    @property
    def pid(self) -> int | None:
        """The device worker's process id (None: the loop is a thread of the service)."""
        return None

    def _running(self) -> bool:
        raise NotImplementedError

    @property
    def alive(self) -> bool:
        """Until its end is stored (a loop that has finished counts until then)."""
        if self.ended.is_set():
            return False
        if self.starting:
            return True
        if self.live.status in TERMINAL:  # the loop has finished: its end is being stored
            self.ended.wait(5.0)
            return not self.ended.is_set()
        return self._running() or self.writer.is_alive()

    def start(self) -> None:
        raise NotImplementedError

    def join(self, timeout: float | None = None) -> None:
        raise NotImplementedError

    #: the longest time between two heartbeats to the device worker (None: no worker)
    heartbeat_gap_s: float | None = None

    # pacing figures
    misses: int
    windows: int
    max_lag_s: float
    estop_zeroed_at: float | None
    paused: bool

    def pause(self) -> None:
        raise NotImplementedError

    def resume(self) -> None:
        raise NotImplementedError

    def stop(self) -> None:
        raise NotImplementedError

    def estop(self, who: str) -> None:
        """Zero assistance at the next control tick, ahead of anything queued."""
        raise NotImplementedError

    def protective(self, reason: str) -> None:
        """Ask the loop for a protective stop (it holds until the operator resumes or ends)."""
        raise NotImplementedError

    def change_setting(self, change_id: int, name: str, value: float) -> None:
        """Hand the loop a setting change for the trials to come (taken between trials)."""
        raise NotImplementedError


class ThreadSessionRun(SessionRun, worker_module.SessionPlayer):
    """The loop as a thread of the service (``SESSION_RUNTIME=thread``), and its writer."""

    runtime: Runtime = "thread"

    def __init__(
        self,
        session_id: int,
        config: SessionConfig,
        factory: sessionmaker[OrmSession],
        *,
        unit: int = 1,
        queue_size: int = QUEUE_SIZE,
        recording: SessionRecording | None = None,
        views: LiveViews | None = None,
    ) -> None:
        super().__init__(session_id, config, unit)
        self.flag = StopFlag()
        self.settings = SettingsBox()
        # the e-stop as a word too (in this process's memory): the pacer puts it back into the
        # flag every tick, whatever another thread wrote there meanwhile
        self._estop = SharedEstop()
        self.pacer = Pacer(speed_factor(config.speed), self.flag, self._estop)
        self.writer = SessionWriter(
            session_id,
            config,
            self.spec.kind,
            factory,
            maxsize=queue_size,
            recording=recording,
            views=views,
            on_failure=self.flag.protective,
        )
        self._loop = threading.Thread(
            target=self._run_loop, name=f"session-{session_id}", daemon=True
        )

    def start(self) -> None:
        self.writer.start()
        self._loop.start()

    def join(self, timeout: float | None = None) -> None:
        join_if_started(self._loop, timeout)
        self.writer.join(timeout)

    def _running(self) -> bool:
        return self._loop.is_alive()

    @property
    def misses(self) -> int:  # type: ignore[override]
        return self.pacer.misses

    @property
    def windows(self) -> int:  # type: ignore[override]
        return self.pacer.windows

    @property
    def max_lag_s(self) -> float:  # type: ignore[override]
        return self.pacer.max_lag_s

    @property
    def estop_zeroed_at(self) -> float | None:  # type: ignore[override]
        return self.pacer.estop_zeroed_at

    @property
    def paused(self) -> bool:  # type: ignore[override]
        return self.pacer.paused

    # -- the control loop's side: never blocks ------------------------------------------------

    def _offer(self, item: Message) -> bool:
        """Hand an item to the writer; a full queue is a protective stop.

        In real time (or slower) the loop never waits. As fast as possible, or at a factor
        faster than real time, the simulated world may wait for the writer, as it waits for
        nothing else: up to WRITER_WAIT_S, after which the writer counts as stuck.
        """
        follow(self.live, self.spec, item)
        try:
            if waits_for_the_writer(self.pacer.factor):
                self.writer.queue.put(item, timeout=WRITER_WAIT_S)
            else:
                self.writer.queue.put_nowait(item)
        except queue.Full:
            self.flag.protective("the sample writer fell behind (queue full)")
            return False
        return True

    def _sink(self, trial_index: int, block: dict[str, Any]) -> bool:
        return self._offer(Chunk(trial_index, block))

    def _on_event(self, ev: Event) -> None:
        self._offer(ev)

    def _on_trial(self, rec: TrialRecord) -> None:
        self._offer(TrialDone(rec))

    def _on_setting(self, applied: SettingApplied) -> None:
        self._offer(applied)

    def _on_protective_stop(self, reason: str) -> bool:
        """The device holds (simulated time stands still) until the operator resumes or ends."""
        self.pacer.pause()
        item = StatusChange("paused", f"protective stop: {reason}")
        follow(self.live, self.spec, item)
        while self.flag.kind not in ("stop", "estop"):
            try:
                self.writer.queue.put(item, timeout=0.1)  # the loop holds anyway: safe here
                break
            except queue.Full:
                continue
        self.pacer.hold()
        if self.flag.kind in ("stop", "estop"):
            return False
        self.live.status, self.live.reason = "running", None
        return True

    def _run_loop(self) -> None:
        status, reason = self.play(self.config)
        end = End(status, reason)
        follow(self.live, self.spec, end)
        self.writer.queue.put(end)  # the one blocking put, after the loop

    # -- commands from the service -------------------------------------------------------------

    def pause(self) -> None:
        self.pacer.pause()
        self.live.status = "paused"

    def resume(self) -> None:
        self.pacer.resume()
        self.live.status = "running"

    def stop(self) -> None:
        self.flag.stop()
        self.pacer.resume()

    def estop(self, who: str) -> None:
        self._estop.press(who)
        self.flag.estop(who)  # zero assistance at the next control tick
        self.pacer.resume()

    def protective(self, reason: str) -> None:
        self.flag.protective(reason)

    def change_setting(self, change_id: int, name: str, value: float) -> None:
        self.settings.ask(SettingChange(change_id, name, value))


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
    def misses(self) -> int:  # type: ignore[override]
        return self.beat.misses

    @property
    def windows(self) -> int:  # type: ignore[override]
        return self.beat.windows

    @property
    def max_lag_s(self) -> float:  # type: ignore[override]
        return self.beat.max_lag_s

    @property
    def estop_zeroed_at(self) -> float | None:  # type: ignore[override]
        return self.beat.estop_zeroed_at

    @property
    def paused(self) -> bool:  # type: ignore[override]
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


class SessionManager:
    """Owns the running sessions of the service (built in the app's lifespan).

    ``runtime``: ``process`` (a device worker per unit in use) or ``thread``; ``units``: how
    many simulated devices of each kind, one session on each at a time; ``locks``: the unit
    table (pass one built on the PostgreSQL engine to share the units with other instances);
    ``spool_dir``: where workers spool (``DATA_DIR/spool``)."""

    def __init__(
        self,
        factory: sessionmaker[OrmSession],
        queue_size: int = QUEUE_SIZE,
        views: LiveViews | None = None,
        units: int = 1,
        *,
        runtime: Runtime = "process",
        spool_dir: Path | None = None,
        locks: UnitLocks | None = None,
        worker_hold_s: float = WORKER_HOLD_S,
    ) -> None:
        if runtime not in RUNTIMES:
            raise ValueError(f"SESSION_RUNTIME must be one of {', '.join(RUNTIMES)}")
        self.factory = factory
        self.queue_size = queue_size
        self.views = views
        self.runtime: Runtime = runtime
        self.locks = locks or UnitLocks(units)
        self.spool_dir = spool_dir or Path("data") / "spool"
        #: a device worker that hears nothing from this service holds the arm this long
        self.worker_hold_s = worker_hold_s
        self.relay: CommandRelay | None = None
        self._runs: dict[int, SessionRun] = {}
        #: who pressed the emergency stop of a session run here (its loop zeroes the
        #: assistance at its next tick; the stored status follows when the run has ended)
        self._estopped: dict[int, str] = {}
        self._lock = threading.Lock()
        self._janitor_stop = threading.Event()
        self._janitor: threading.Thread | None = None

    def share(self, relay: CommandRelay, sweep_s: float = 2.0) -> None:
        """Work beside other instances on one PostgreSQL database: take their relayed
        commands, and every ``sweep_s`` mark ``interrupted`` the sessions an instance that died
        left running (nobody holds their lock any more)."""
        self.relay = relay
        relay.start()

        def sweep() -> None:
            while not self._janitor_stop.wait(sweep_s):
                try:
                    for sid in self.locks.check():  # another instance may run on its unit now
                        run = self._runs.get(sid)
                        if run is not None and run.alive:
                            run.protective(
                                "this service lost its hold on the device unit (database "
                                "connection lost)"
                            )
                    self.sweep()
                except Exception:
                    log.exception("the sweep of abandoned sessions failed")

        self._janitor = threading.Thread(target=sweep, name="session-sweep", daemon=True)
        self._janitor.start()

    def sweep(self) -> int:
        """Sessions active in the database that no live instance runs become interrupted."""
        with self.factory() as db:
            ids = list(db.scalars(select(Session.id).where(Session.status.in_(ACTIVE))))
        mine = {sid for sid, r in list(self._runs.items()) if r.alive} | self.locks.claimed()
        gone = [sid for sid in ids if sid not in mine and not self.locks.held_elsewhere(sid)]
        if not gone:
            return 0
        with self.factory() as db:
            res = db.execute(
                update(Session)
                .where(Session.id.in_(gone), Session.status.in_(ACTIVE))
                .values(
                    status="interrupted",
                    status_reason="the service instance that ran it stopped while it ran",
                    ended_at=utcnow(),
                )
            )
            db.commit()
        return int(getattr(res, "rowcount", 0) or 0)

    @property
    def units(self) -> int:
        return self.locks.units

    def _config(self, db: OrmSession, row: Session) -> SessionConfig:
        return SessionConfig(
            task=row.task,
            controller=row.controller,
            trials=row.trials,
            seed=row.seed,
            speed=row.speed,
            device=row.device,
            params=dict(row.params),
            sim_profile=self._profile_id(db, row),
            controller_version=row.controller_version,
            params_hash=row.params_hash,
            sim_model_version=row.sim_model_version,
        )

    def import_spools(self) -> int:
        """Store every spool a worker left when it lost the service; the sessions concerned
        become ``interrupted`` with the worker's reason. A damaged spool is set aside
        (``rejected/``) and said in the log, never half-imported twice."""
        count = 0
        for path in spools(self.spool_dir):
            try:
                spool = read_spool(path)
            except ValueError as exc:  # damaged: set aside for someone to look at
                rejected = path.parent / "rejected"
                rejected.mkdir(mode=0o700, exist_ok=True)
                with contextlib.suppress(OSError):
                    path.replace(rejected / path.name)
                log.error("the spool %s cannot be read (%s): set aside", path.name, exc)
                continue
            try:
                with self.factory() as db:
                    row = db.get(Session, spool.header.session_id)
                    config = self._config(db, row) if row is not None else None
                if config is None:
                    raise ValueError(f"no session {spool.header.session_id}")
                added = import_spool(self.factory, spool, config)
                path.unlink()
                count += 1
                log.warning(
                    "session %s: %d records imported from the spool %s",
                    spool.header.session_id,
                    added,
                    path.name,
                )
            except Exception as exc:  # the database, or another instance at it: next start
                log.error("the spool %s could not be imported now (%s): kept", path.name, exc)
        return count

    def recover(self) -> int:
        """At start: import the workers' spools, then sessions left running or paused by a
        crash become ``interrupted`` (data kept) - except those another live instance runs."""
        self.import_spools()
        with self.factory() as db:
            ids = list(db.scalars(select(Session.id).where(Session.status.in_(ACTIVE))))
        orphans = [sid for sid in ids if not self.locks.held_elsewhere(sid)]
        if not orphans:
            return 0
        with self.factory() as db:
            res = db.execute(
                update(Session)
                .where(Session.id.in_(orphans), Session.status.in_(ACTIVE))
                .values(
                    status="interrupted",
                    status_reason="the service stopped while it ran",
                    ended_at=utcnow(),
                )
            )
            db.commit()
            return int(getattr(res, "rowcount", 0) or 0)

    def _row(self, db: OrmSession, session_id: int) -> Session:
        row = db.get(Session, session_id)
        if row is None:
            raise SessionNotFoundError(f"no session {session_id}")
        return row

    #: how long a start waits for another start to finish before it answers "busy"
    LOCK_WAIT_S = 2.0

    def start(self, session_id: int) -> SessionRun:
        """Start a configured session on a free unit. The database says ``running`` only once
        its loop and writer are started; anything failing on the way leaves it ``configured``."""
        if not self._lock.acquire(timeout=self.LOCK_WAIT_S):
            raise ManagerBusyError("the device service is busy starting sessions: try again")
        try:
            if session_id in self.locks.claimed():  # it starts or runs here already
                with self.factory() as db:
                    row = self._row(db, session_id)
                    raise SessionStateError(
                        f"session {session_id} is {row.status}; only a configured session can start"
                    )
            if not self.locks.claim_session(session_id):
                raise SessionStateError(
                    f"session {session_id} is being started or run by another ReachAssist instance"
                )
            try:
                return self._start(session_id)
            except BaseException:
                self.locks.release_session(session_id)
                raise
        finally:
            self._lock.release()

    def _start(self, session_id: int) -> SessionRun:
        with self.factory() as db:
            row = self._row(db, session_id)
            if row.status != "configured":
                raise SessionStateError(
                    f"session {session_id} is {row.status}; only a configured session can start"
                )
            config = self._config(db, row)
            unit = self.locks.acquire(row.device, session_id)
            if unit is None:
                raise SessionStateError(
                    f"every simulated {row.device} ({self.units}) is in use: wait until a "
                    "session ends"
                )
            recording = None
            try:
                if self.views is not None:
                    recording = self.views.open(
                        session_id, row.task, config.sim_profile, dict(row.params)
                    )
                run = self._make_run(session_id, config, unit, recording)
                row.status = "running"
                row.started_at = utcnow()
                db.commit()
            except BaseException:
                db.rollback()
                self.locks.release(row.device, unit)
                if recording is not None:
                    (self.views.close(recording) if self.views else recording.close())
                raise
            self._forget_ended()
            self._runs[session_id] = run
            try:
                run.start()
                run.starting = False
            except BaseException as exc:  # nothing runs: the database must not say running
                run.starting = False
                run.live.status = "failed"
                run.ended.set()
                self._release(run)
                self._end_in_database(session_id, "failed", f"could not start: {exc}")
                raise
            return run

    def _make_run(
        self, session_id: int, config: SessionConfig, unit: int, rec: SessionRecording | None
    ) -> SessionRun:
        run: SessionRun
        if self.runtime == "process":
            run = ProcessSessionRun(
                session_id,
                config,
                self.factory,
                unit=unit,
                spool_dir=self.spool_dir,
                window=self.queue_size,
                recording=rec,
                views=self.views,
                hold_s=self.worker_hold_s,
            )
        else:
            run = ThreadSessionRun(
                session_id,
                config,
                self.factory,
                unit=unit,
                queue_size=self.queue_size,
                recording=rec,
                views=self.views,
            )
        run.writer.on_end = lambda: self._release(run)
        return run

    def _release(self, run: SessionRun) -> None:
        """The session has ended (its end is stored): its unit is free."""
        self.locks.release(run.config.device, run.unit)
        self.locks.release_session(run.session_id)

    def _end_in_database(self, session_id: int, status: str, reason: str) -> None:
        with self.factory() as db:
            db.execute(
                update(Session)
                .where(Session.id == session_id, Session.status.in_(ACTIVE))
                .values(status=status, status_reason=reason, ended_at=utcnow())
            )
            db.commit()

    def _profile_id(self, db: OrmSession, row: Session) -> str:
        from backend.models import SimProfile

        prof = db.scalar(select(SimProfile).where(SimProfile.id == row.sim_profile_id))
        if prof is None:
            raise SessionStateError("the session has no virtual patient profile")
        return prof.cohort_id

    def run(self, session_id: int) -> SessionRun:
        run = self._runs.get(session_id)
        if run is None or not run.alive:
            if run is not None:
                # its threads are gone: if its end was never stored, store it now, so the
                # database never shows a running session that nothing runs
                self._end_in_database(
                    session_id, "failed", "the session's runtime ended without storing its end"
                )
            elif self.locks.held_elsewhere(session_id):
                raise RunsElsewhereError(
                    f"session {session_id} runs on another ReachAssist instance: send the "
                    "command there"
                )
            raise SessionStateError(f"session {session_id} is not running")
        return run

    def _set_status(self, session_id: int, status: str) -> None:
        """Paused or running again: only while the session is active (never over its end)."""
        with self.factory() as db:
            db.execute(
                update(Session)
                .where(Session.id == session_id, Session.status.in_(ACTIVE))
                .values(status=status)
            )
            db.commit()

    def _elsewhere(
        self,
        session_id: int,
        action: Action,
        who: str,
        setting: SettingPayload | None = None,
    ) -> SessionRun | None:
        """The local run of the session, or None when the command was relayed to the instance
        that runs it (``RunsElsewhereError`` without a relay)."""
        try:
            return self.run(session_id)
        except RunsElsewhereError:
            if self.relay is None:
                raise
            self.relay.send(RelayedCommand(session_id, action, who, self.relay.instance, setting))
            return None

    def take_relayed(self, command: RelayedCommand) -> None:
        """A command another instance received for a session that runs here."""
        run = self._runs.get(command.session_id)
        deadline = time.monotonic() + self.LOCK_WAIT_S
        while run is None and command.session_id in self.locks.claimed():
            if time.monotonic() > deadline:  # still starting here after 2 s
                break
            time.sleep(0.01)  # being started here: the command is for it
            run = self._runs.get(command.session_id)
        if run is None or not run.alive:
            log.warning(
                "session %s: a relayed %s found no session running here",
                command.session_id,
                command.action,
            )
            return
        log.warning(
            "session %s: %s relayed from %s",
            command.session_id,
            command.action,
            command.sender,
        )
        match command.action:
            case "estop":
                run.estop(command.who)
            case "stop":
                run.stop()
            case "pause":
                if not run.paused:
                    run.pause()
                    self._set_status(command.session_id, "paused")
            case "resume":
                if run.paused:
                    self._set_status(command.session_id, "running")
                    run.resume()
            case "change":
                st = command.setting
                if st is not None:
                    run.change_setting(st.change_id, st.name, st.value)

    def pause(self, session_id: int, who: str = "operator") -> None:
        run = self._elsewhere(session_id, "pause", who)
        if run is None:
            return
        if run.paused:
            raise SessionStateError(f"session {session_id} is paused already")
        run.pause()
        self._set_status(session_id, "paused")

    def resume(self, session_id: int, who: str = "operator") -> None:
        run = self._elsewhere(session_id, "resume", who)
        if run is None:
            return
        if not run.paused:
            raise SessionStateError(f"session {session_id} is not paused")
        self._set_status(session_id, "running")
        run.resume()

    def change_setting(
        self, session_id: int, change_id: int, name: str, value: float, who: str = "operator"
    ) -> None:
        """A setting for the trials to come (the stored request ``change_id``): here, or
        relayed to the instance that runs the session; the loop takes it between trials."""
        setting = SettingPayload(change_id, name, value)
        run = self._elsewhere(session_id, "change", who, setting)
        if run is not None:
            run.change_setting(change_id, name, value)

    def stop(self, session_id: int, who: str = "operator") -> None:
        run = self._elsewhere(session_id, "stop", who)
        if run is not None:
            run.stop()

    def estop(self, session_id: int, who: str = "operator") -> bool:
        """Zero assistance at the next control tick: here (True: in force now), or relayed to
        the instance that runs the session (False). A session e-stopped here before, whose run has
        ended meanwhile, answers True as well: a harmless repeat, with nothing left to stop."""
        try:
            run = self._elsewhere(session_id, "estop", who)
        except SessionStateError:
            if session_id in self._estopped:
                return True
            raise
        if run is None:
            return False
        self._estopped.setdefault(session_id, who)
        run.estop(who)
        return True

    def estop_pressed(self, session_id: int) -> str | None:
        """Who e-stopped the session here, if anyone did."""
        return self._estopped.get(session_id)

    def live(self, session_id: int) -> LiveStatus:
        run = self._runs.get(session_id)
        if run is None:
            raise SessionNotFoundError(f"session {session_id} has not run in this service")
        return run.live

    def running(self) -> list[SessionRun]:
        """The sessions whose loop or writer is alive."""
        return [r for r in list(self._runs.values()) if r.alive]

    def all_runs(self) -> list[SessionRun]:
        """The sessions this process runs and the last :data:`KEEP_ENDED` it ran (counters)."""
        return list(self._runs.values())

    #: how many ended runs the service keeps (their counters in the metrics): a clinic's day of
    #: sessions must not grow the service's memory (the soak: +11 % in 3 minutes before)
    KEEP_ENDED = 32

    def _forget_ended(self) -> None:
        """Drop all but the newest :data:`KEEP_ENDED` ended runs (under the start lock)."""
        ended = [sid for sid, r in list(self._runs.items()) if r.ended.is_set() and not r.alive]
        for sid in ended[: max(0, len(ended) - self.KEEP_ENDED)]:
            self._runs.pop(sid, None)
            self._estopped.pop(sid, None)

    def busy_devices(self) -> dict[str, list[int]]:
        """Device kind -> the ids of the sessions running on its units: this instance's, and
        with shared units the database's active sessions of every instance."""
        out: dict[str, set[int]] = {}
        for sid, r in sorted(self._runs.items()):
            if r.alive:
                out.setdefault(r.config.device, set()).add(sid)
        if self.locks.shared:
            with self.factory() as db:
                for sid, dev in db.execute(
                    select(Session.id, Session.device).where(Session.status.in_(ACTIVE))
                ):
                    out.setdefault(dev, set()).add(sid)
        return {d: sorted(ids) for d, ids in sorted(out.items())}

    def wait(self, session_id: int, timeout: float | None = None) -> None:
        run = self._runs.get(session_id)
        if run is not None:
            run.join(timeout)

    def shutdown(self, timeout: float = 10.0) -> None:
        """Stop every running session and wait for its data to be stored."""
        for run in list(self._runs.values()):
            if run.alive:
                run.stop()
        for run in list(self._runs.values()):
            run.join(timeout)
        self._janitor_stop.set()
        if self.relay is not None:
            self.relay.close()
        if self.views is not None:
            self.views.shutdown()
        self.locks.close()
