"""Session runtime: one runner thread per running session, driving the one closed loop
(``backend.devices.play.run_protocol``), and one writer thread that stores what it produces.

The control loop never waits on the database: samples, automaton events and trial results go
into a bounded queue; the writer commits ~100 ms signal chunks, events and results as they come.
A full queue is a protective stop, never a silent drop. Pausing holds the loop in its pacing hook
(simulated time stands still); realtime or a speed factor is paced to the wall clock,
``as_fast_as_possible`` is not paced.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import select, update
from sqlalchemy.orm import Session as OrmSession
from sqlalchemy.orm import sessionmaker

from backend.devices.declare import result_values
from backend.devices.kinds import SessionStatus
from backend.devices.play import run_protocol
from backend.devices.registry import device
from backend.models import Session, SignalChunk, Trial, TrialEvent, signal_codec, utcnow
from backend.runtime.live import LiveViews, SessionRecording
from backend.sim.loop import LoopHooks, StopFlag
from backend.sim.messages import Chunk, End, Event, Message, StatusChange, TrialDone
from backend.sim.results import TrialRecord
from backend.viz.recording import STATE_NAMES

log = logging.getLogger(__name__)

ACTIVE = tuple(s.value for s in SessionStatus if s.active)
TERMINAL = tuple(s.value for s in SessionStatus if s.terminal)
QUEUE_SIZE = 256  # ~25 s of 100 ms chunks: far more than a healthy writer ever lags
WRITER_WAIT_S = 10.0  # as fast as possible: how long the loop may wait for a slow writer


class SessionStateError(ValueError):
    """The session is not in a state that allows the action."""


class SessionNotFoundError(LookupError):
    """No session with that id."""


class ManagerBusyError(RuntimeError):
    """The manager could not take the request now (another start holds it): try again."""


def speed_factor(speed: str) -> float | None:
    """``realtime`` -> 1.0, ``as_fast_as_possible`` -> None, a number -> that factor (> 0)."""
    if speed == "realtime":
        return 1.0
    if speed == "as_fast_as_possible":
        return None
    try:
        factor = float(speed)
    except ValueError:
        raise ValueError(
            f"speed must be realtime, as_fast_as_possible or a number, got {speed!r}"
        ) from None
    if not (math.isfinite(factor) and 0.1 <= factor <= 1000.0):
        raise ValueError(f"a speed factor must lie in [0.1, 1000], got {factor}")
    return factor


class Pacer:
    """The loop's pacing hook: follows the wall clock at ``factor`` and holds while paused.

    It looks at the clock every 5 ms of simulated time. A look that finds the loop behind its
    wall-clock schedule by more than one control period counts as a tick-deadline miss
    (``misses``; ``max_lag_s`` is the worst lag seen)."""

    CHECK_S = 0.005
    MISS_AFTER_S = 0.001

    def __init__(self, factor: float | None) -> None:
        self.factor = factor
        self._resume = threading.Event()
        self._resume.set()
        self._t0: float | None = None
        self._held = 0.0
        self._next_check = 0.0
        self.misses = 0
        self.max_lag_s = 0.0

    def pause(self) -> None:
        self._resume.clear()

    def resume(self) -> None:
        self._resume.set()

    @property
    def paused(self) -> bool:
        return not self._resume.is_set()

    def hold(self) -> None:
        """Wait while paused; the time held does not count against the schedule."""
        if self._resume.is_set():
            return
        start = time.monotonic()
        while not self._resume.wait(0.05):
            pass
        self._held += time.monotonic() - start

    def __call__(self, t_sim: float) -> None:
        self.hold()
        if self.factor is None or t_sim < self._next_check:
            return
        self._next_check = t_sim + self.CHECK_S
        now = time.monotonic()
        if self._t0 is None:
            self._t0 = now - t_sim / self.factor
        ahead = self._t0 + self._held + t_sim / self.factor - now
        if ahead > 0.0:
            time.sleep(ahead)
        elif -ahead > self.MISS_AFTER_S:
            self.misses += 1
            self.max_lag_s = max(self.max_lag_s, -ahead)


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
            "last_fa": self.last_fa,
            "last_trial": self.last_trial,
            "queue_depth": self.queue_depth,
            "reason": self.reason,
        }


@dataclass(frozen=True)
class SessionConfig:
    """What a session runs with, read once from its row when it starts."""

    task: str
    controller: str
    trials: int
    seed: int
    speed: str
    device: str
    params: dict[str, Any]  # the stored JSON; the device's ParamSet checks it again on play
    sim_profile: str  # the virtual patient's cohort id
    controller_version: str
    params_hash: str
    sim_model_version: str


class SessionRun:
    """One running session: the loop thread and its writer thread."""

    def __init__(
        self,
        session_id: int,
        config: SessionConfig,
        factory: sessionmaker[OrmSession],
        queue_size: int = QUEUE_SIZE,
        recording: SessionRecording | None = None,
        views: LiveViews | None = None,
    ) -> None:
        self.session_id = session_id
        self.config = config
        self.factory = factory
        self.spec = device(config.device)
        self.flag = StopFlag()
        self.pacer = Pacer(speed_factor(config.speed))
        self.queue: queue.Queue[Message] = queue.Queue(maxsize=queue_size)
        self.live = LiveStatus(trials=config.trials)
        self.recording = recording
        self._views = views
        self.ended = threading.Event()
        self._loop = threading.Thread(
            target=self._run_loop, name=f"session-{session_id}", daemon=True
        )
        self._writer = threading.Thread(
            target=self._run_writer, name=f"session-{session_id}-writer", daemon=True
        )

    def start(self) -> None:
        self._writer.start()
        self._loop.start()

    def join(self, timeout: float | None = None) -> None:
        self._loop.join(timeout)
        self._writer.join(timeout)

    @property
    def alive(self) -> bool:
        """Until its end is stored (a loop that has finished counts until then)."""
        if self.ended.is_set():
            return False
        if self.live.status in TERMINAL:  # the loop has finished: its end is being stored
            self.ended.wait(5.0)
            return not self.ended.is_set()
        return self._loop.is_alive() or self._writer.is_alive()

    # -- the control loop's side: never blocks ------------------------------------------------

    def _offer(self, item: Message) -> bool:
        """Hand an item to the writer; a full queue is a protective stop.

        In real time (or at a speed factor) the loop never waits. As fast as possible no wall
        clock is kept and the simulated world may wait for the writer, as it waits for nothing
        else: up to WRITER_WAIT_S, after which the writer counts as stuck.
        """
        try:
            if self.pacer.factor is None:
                self.queue.put(item, timeout=WRITER_WAIT_S)
            else:
                self.queue.put_nowait(item)
        except queue.Full:
            self.flag.protective("the sample writer fell behind (queue full)")
            return False
        return True

    def _sink(self, trial_index: int, block: dict[str, Any]) -> bool:
        live = self.live
        live.trial = trial_index
        if len(block["t"]):
            live.t_s = float(block["t"][-1])
            self._live_signals(block)
        return self._offer(Chunk(trial_index, block))

    def _live_signals(self, block: dict[str, Any]) -> None:
        """The live status's latest assistance, read by the device's registry entry."""
        live = self.live
        reading = self.spec.live_reading(block)
        if reading.torque_nm is not None:
            live.latest_torque_nm = reading.torque_nm
        if reading.force_n is not None:
            live.latest_force_n = reading.force_n
        live.assist = reading.engaged

    def _on_event(self, ev: Event) -> None:
        live = self.live
        live.state = ev.to_state
        live.state_since_s = live.t_s = ev.t
        live.trial = ev.trial
        if ev.tau_aan_nm is not None:
            live.tau_aan_nm = ev.tau_aan_nm
        self._offer(ev)

    def _on_trial(self, rec: TrialRecord) -> None:
        values = result_values(rec.result)
        fa = values.get("fa")
        self.live.last_fa = float(fa) if isinstance(fa, float) else None
        self.live.last_trial = values
        self._offer(TrialDone(rec))

    def _on_protective_stop(self, reason: str) -> bool:
        """The device holds (simulated time stands still) until the operator resumes or ends."""
        self.pacer.pause()
        self.live.status, self.live.reason = "paused", f"protective stop: {reason}"
        item = StatusChange("paused", self.live.reason)
        while self.flag.kind not in ("stop", "estop"):
            try:
                self.queue.put(item, timeout=0.1)  # the loop holds anyway: waiting is safe here
                break
            except queue.Full:
                continue
        self.pacer.hold()
        if self.flag.kind in ("stop", "estop"):
            return False
        self.live.status, self.live.reason = "running", None
        return True

    def _run_loop(self) -> None:
        c = self.config
        try:
            result = run_protocol(
                c.task,
                c.sim_profile,
                c.controller,
                trials=c.trials,
                seed=c.seed,
                hooks=LoopHooks(
                    pace=self.pacer,
                    stop=self.flag,
                    sink=self._sink,
                    on_event=self._on_event,
                    on_trial=self._on_trial,
                    on_protective_stop=self._on_protective_stop,
                ),
                **c.params,
            )
            status, reason = result.status, result.stop_reason
            if status == "protective_stop":
                status, reason = "stopped", f"protective stop: {reason}"
        except Exception as exc:  # a failure of the loop ends the session as failed
            status, reason = "failed", f"{type(exc).__name__}: {exc}"
        self.live.status, self.live.reason = status, reason
        self.queue.put(End(status, reason))  # the one blocking put, after the loop

    # -- the writer's side ---------------------------------------------------------------------

    def _run_writer(self) -> None:
        try:
            self._write()
        except Exception as exc:  # the database failed: hold the device, keep the loop unblocked
            reason = f"storing the session's data failed: {type(exc).__name__}: {exc}"
            log.error("session %s: %s", self.session_id, reason)
            self.flag.protective(reason)
            while not isinstance(self.queue.get(), End):
                pass
            try:
                with self.factory() as db:
                    db.execute(
                        update(Session)
                        .where(Session.id == self.session_id)
                        .values(status="failed", status_reason=reason, ended_at=utcnow())
                    )
                    db.commit()
            except Exception:
                log.exception("session %s: its end could not be stored", self.session_id)
            self.live.status, self.live.reason = "failed", reason
            self._close_recording()
            self.ended.set()

    def _write(self) -> None:
        trial_ids: dict[int, int] = {}
        seqs: dict[int, int] = {}
        with self.factory() as db:
            while True:
                item = self.queue.get()
                self.live.queue_depth = self.queue.qsize()
                match item:
                    case Event():
                        if item.trial:
                            tid = self._trial_id(db, trial_ids, item.trial, item.t)
                            db.add(
                                TrialEvent(
                                    trial_id=tid,
                                    t=item.t,
                                    from_state=item.from_state,
                                    to_state=item.to_state,
                                    eps=item.eps,
                                )
                            )
                            db.commit()
                        if self.recording is not None:
                            self.recording.event(item)
                    case Chunk(trial=idx, block=block):
                        t = block["t"]
                        tid = self._trial_id(db, trial_ids, idx, float(t[0]))
                        seq = seqs.get(idx, 0)
                        seqs[idx] = seq + 1
                        db.add(
                            SignalChunk(
                                trial_id=tid,
                                seq=seq,
                                t_start=float(t[0]),
                                t_end=float(t[-1]),
                                n_samples=len(t),
                                columns=",".join(block),
                                data=signal_codec.encode(block),
                            )
                        )
                        db.commit()
                        if self.recording is not None:
                            self.recording.block(idx, block)
                    case TrialDone(record=rec):
                        tid = self._trial_id(db, trial_ids, rec.index, rec.t_start)
                        row = db.get(Trial, tid)
                        assert row is not None
                        values = result_values(rec.result)
                        row.kind = str(values["kind"])
                        row.completed = bool(values["completed"])
                        row.measures = values
                        db.commit()
                        if self.recording is not None:
                            self.recording.trial(rec)
                    case StatusChange(status=status, reason=reason):
                        db.execute(
                            update(Session)
                            .where(Session.id == self.session_id)
                            .values(status=status, status_reason=reason)
                        )
                        db.commit()
                    case End(status=status, reason=reason):
                        self._close_recording()  # the device and its port are free once it ends
                        db.execute(
                            update(Session)
                            .where(Session.id == self.session_id)
                            .values(status=status, status_reason=reason, ended_at=utcnow())
                        )
                        db.commit()
                        self.ended.set()
                        return

    def _close_recording(self) -> None:
        if self.recording is not None and self._views is not None:
            self._views.close(self.recording)
        elif self.recording is not None:
            self.recording.close()

    def _trial_id(self, db: OrmSession, ids: dict[int, int], index: int, t0: float) -> int:
        if index in ids:
            return ids[index]
        c = self.config
        row = Trial(
            session_id=self.session_id,
            index=index,
            device=self.spec.kind,
            kind="in_progress",
            measures={},
            t_start_s=t0,
            controller=c.controller,
            controller_version=c.controller_version,
            params_hash=c.params_hash,
            sim_model_version=c.sim_model_version,
            seed=c.seed,
        )
        db.add(row)
        db.commit()
        ids[index] = row.id
        return row.id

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
        self.flag.estop(who)  # zero assistance at the next control tick
        self.pacer.resume()


class SessionManager:
    """Owns the running sessions of the service (built in the app's lifespan)."""

    def __init__(
        self,
        factory: sessionmaker[OrmSession],
        queue_size: int = QUEUE_SIZE,
        views: LiveViews | None = None,
        units: int = 1,
    ) -> None:
        self.factory = factory
        self.queue_size = queue_size
        self.views = views
        self.units = units  # simulated devices of each kind: one session on each at a time
        self._runs: dict[int, SessionRun] = {}
        self._lock = threading.Lock()

    def recover(self) -> int:
        """Sessions left running or paused by a crash become ``interrupted`` (data kept)."""
        with self.factory() as db:
            res = db.execute(
                update(Session)
                .where(Session.status.in_(ACTIVE))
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
        """Start a configured session. The database says ``running`` only once its threads
        exist and are started; anything failing on the way leaves it ``configured``."""
        if not self._lock.acquire(timeout=self.LOCK_WAIT_S):
            raise ManagerBusyError("the device service is busy starting sessions: try again")
        try:
            return self._start(session_id)
        finally:
            self._lock.release()

    def _start(self, session_id: int) -> SessionRun:
        with self.factory() as db:
            row = self._row(db, session_id)
            if row.status != "configured":
                raise SessionStateError(
                    f"session {session_id} is {row.status}; only a configured session can start"
                )
            busy = self.busy_devices().get(row.device, [])
            if len(busy) >= self.units:
                raise SessionStateError(
                    f"every simulated {row.device} ({self.units}) is in use: wait until a "
                    "session ends"
                )
            config = SessionConfig(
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
            recording = (
                self.views.open(session_id, row.task, config.sim_profile, dict(row.params))
                if self.views is not None
                else None
            )
            try:
                run = SessionRun(
                    session_id, config, self.factory, self.queue_size, recording, self.views
                )
                row.status = "running"
                row.started_at = utcnow()
                db.commit()
            except BaseException:
                db.rollback()
                if recording is not None:
                    (self.views.close(recording) if self.views else recording.close())
                raise
            self._runs[session_id] = run
            try:
                run.start()
            except BaseException as exc:  # no thread: the database must not say running
                run.live.status = "failed"
                run.ended.set()
                self._end_in_database(session_id, "failed", f"could not start: {exc}")
                raise
            return run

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
            raise SessionStateError(f"session {session_id} is not running")
        return run

    def _set_status(self, session_id: int, status: str) -> None:
        with self.factory() as db:
            db.execute(update(Session).where(Session.id == session_id).values(status=status))
            db.commit()

    def pause(self, session_id: int) -> None:
        run = self.run(session_id)
        if run.pacer.paused:
            raise SessionStateError(f"session {session_id} is paused already")
        run.pause()
        self._set_status(session_id, "paused")

    def resume(self, session_id: int) -> None:
        run = self.run(session_id)
        if not run.pacer.paused:
            raise SessionStateError(f"session {session_id} is not paused")
        self._set_status(session_id, "running")
        run.resume()

    def stop(self, session_id: int) -> None:
        self.run(session_id).stop()

    def estop(self, session_id: int, who: str = "operator") -> None:
        self.run(session_id).estop(who)

    def live(self, session_id: int) -> LiveStatus:
        run = self._runs.get(session_id)
        if run is None:
            raise SessionNotFoundError(f"session {session_id} has not run in this service")
        return run.live

    def running(self) -> list[SessionRun]:
        """The sessions whose threads are alive."""
        return [r for r in list(self._runs.values()) if r.alive]

    def all_runs(self) -> list[SessionRun]:
        """Every session this process has run (for counters)."""
        return list(self._runs.values())

    def busy_devices(self) -> dict[str, list[int]]:
        """Device kind -> the ids of the sessions running on its units."""
        out: dict[str, list[int]] = {}
        for sid, r in sorted(self._runs.items()):
            if r.alive:
                out.setdefault(r.config.device, []).append(sid)
        return out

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
        if self.views is not None:
            self.views.shutdown()
