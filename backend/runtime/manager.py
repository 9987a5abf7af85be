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
import threading
import time
from pathlib import Path

from sqlalchemy import select, update
from sqlalchemy.orm import Session as OrmSession
from sqlalchemy.orm import sessionmaker

from backend.core.memory import release_free_memory
from backend.models import Session, utcnow
from backend.runtime.channel import (
    WORKER_HOLD_S,
    SessionConfig,
)
from backend.runtime.live import LiveViews, SessionRecording
from backend.runtime.pacing import Pacer, speed_factor
from backend.runtime.process_run import ProcessSessionRun
from backend.runtime.relay import Action, CommandRelay, RelayedCommand, SettingPayload
from backend.runtime.run import (
    ACTIVE,
    QUEUE_SIZE,
    RUNTIMES,
    TERMINAL,
    LiveStatus,
    ManagerBusyError,
    RunsElsewhereError,
    Runtime,
    SessionNotFoundError,
    SessionRun,
    SessionStateError,
    follow,
)
from backend.runtime.spool import read_spool, spools
from backend.runtime.thread_run import ThreadSessionRun
from backend.runtime.units import UnitLocks
from backend.runtime.writer import import_spool

#: the runtime's names, where its callers find them (each declared in its own module)
__all__ = [
    "ACTIVE",
    "RUNTIMES",
    "TERMINAL",
    "LiveStatus",
    "ManagerBusyError",
    "Pacer",
    "ProcessSessionRun",
    "Runtime",
    "SessionConfig",
    "SessionManager",
    "SessionNotFoundError",
    "SessionRun",
    "SessionStateError",
    "ThreadSessionRun",
    "follow",
    "speed_factor",
]

log = logging.getLogger(__name__)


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
        """The session has ended (its end is stored): its unit is free, and the memory its
        buffers left free in the heaps goes back to the system (backend.core.memory)."""
        self.locks.release(run.config.device, run.unit)
        self.locks.release_session(run.session_id)
        release_free_memory()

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
