"""The session writer: stores what a session's loop produces, in the service, whatever runtime
runs the loop (a thread of the service or a device worker process).

It takes the loop's typed messages off a queue and commits them as they come: ~100 ms signal
chunks, automaton events, trial results, status changes, the end. It also feeds the session's
Rerun recording, after each commit. ``stored`` counts the messages handled so far: the process
runtime tells the worker, which keeps every message until it is stored.

:func:`import_spool` stores a worker's spool (``backend.runtime.spool``) with the same functions,
skipping what the database already has: a spool may repeat messages stored just before the
service died.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable

import numpy as np
from sqlalchemy import func, select, update
from sqlalchemy.orm import Session as OrmSession
from sqlalchemy.orm import sessionmaker

from backend.models import Session, SessionChange, SignalChunk, Trial, TrialEvent, utcnow
from backend.runtime.channel import SessionConfig
from backend.runtime.live import LiveViews, SessionRecording
from backend.runtime.spool import Spool, StoredTrial
from backend.sim import signal_codec
from backend.sim.events import Event
from backend.sim.messages import (
    Chunk,
    End,
    Message,
    SettingApplied,
    StatusChange,
    TrialDone,
)
from backend.vocabulary.kinds import IN_PROGRESS, ChangeStatus, SessionStatus

log = logging.getLogger(__name__)

ACTIVE = tuple(s.value for s in SessionStatus if s.active)
#: the most messages one transaction of the writer stores
BATCH = 64


def join_if_started(thread: threading.Thread, timeout: float | None) -> None:
    """Wait for ``thread`` if it was started: a session run whose start failed half-way is in
    the service's list of runs too, and the service's shutdown must not fail on it."""
    if thread.ident is not None:
        thread.join(timeout)


class TrialRows:
    """A session's trial rows and chunk numbers, made as its messages arrive."""

    def __init__(self, session_id: int, config: SessionConfig, device: str) -> None:
        self.session_id = session_id
        self.config = config
        self.device = device
        self._ids: dict[int, int] = {}
        self._seqs: dict[int, int] = {}

    def trial_id(self, db: OrmSession, index: int, t0: float) -> int:
        if index in self._ids:
            return self._ids[index]
        row = db.scalar(
            select(Trial).where(Trial.session_id == self.session_id, Trial.index == index)
        )
        if row is None:
            c = self.config
            row = Trial(
                session_id=self.session_id,
                index=index,
                device=self.device,
                kind=IN_PROGRESS,
                measures={},
                t_start_s=t0,
                controller=c.controller,
                controller_version=c.controller_version,
                params_hash=c.params_hash,
                sim_model_version=c.sim_model_version,
                seed=c.seed,
            )
            db.add(row)
            db.flush()  # its id; committed with the message that made it
        self._ids[index] = row.id
        return row.id

    def next_seq(self, db: OrmSession, trial_id: int, index: int) -> int:
        if index not in self._seqs:
            last = db.scalar(
                select(func.max(SignalChunk.seq)).where(SignalChunk.trial_id == trial_id)
            )
            self._seqs[index] = -1 if last is None else int(last)
        self._seqs[index] += 1
        return self._seqs[index]


def store_event(db: OrmSession, rows: TrialRows, ev: Event) -> None:
    if ev.trial:
        tid = rows.trial_id(db, ev.trial, ev.t)
        db.add(
            TrialEvent(
                trial_id=tid, t=ev.t, from_state=ev.from_state, to_state=ev.to_state, eps=ev.eps
            )
        )


def store_chunk(db: OrmSession, rows: TrialRows, chunk: Chunk) -> None:
    block = chunk.block
    t = block["t"]
    tid = rows.trial_id(db, chunk.trial, float(t[0]))
    db.add(
        SignalChunk(
            trial_id=tid,
            seq=rows.next_seq(db, tid, chunk.trial),
            t_start=float(t[0]),
            t_end=float(t[-1]),
            n_samples=len(t),
            columns=",".join(block),
            data=chunk.data if chunk.data is not None else signal_codec.encode(block),
        )
    )


def store_trial(db: OrmSession, rows: TrialRows, trial: StoredTrial) -> None:
    row = db.get(Trial, rows.trial_id(db, trial.index, trial.t_start))
    assert row is not None
    values = trial.values
    row.kind = str(values["kind"])
    row.completed = bool(values["completed"])
    row.measures = values


def store_setting(db: OrmSession, session_id: int, applied: SettingApplied) -> bool:
    """What the loop did with a setting change asked for (stored once: a spool may repeat
    it); False when the change was not waiting for it."""
    values: dict[str, object] = {"from_trial": applied.from_trial, "t_s": applied.t}
    if applied.refused is None:
        values |= {"status": ChangeStatus.APPLIED, "old_value": applied.old, "applied_at": utcnow()}
    else:
        values |= {"status": ChangeStatus.REFUSED, "reason": applied.refused[:500]}
    done = db.execute(
        update(SessionChange)
        .where(
            SessionChange.id == applied.change_id,
            SessionChange.session_id == session_id,
            SessionChange.status == ChangeStatus.ASKED,
        )
        .values(**values)
    )
    stored = bool(getattr(done, "rowcount", 0))
    if stored and applied.refused is None:
        # changes of this setting taken at the same rest before this one never held: replaced;
        # the value before this one is the value that held before them
        earlier = (
            SessionChange.session_id == session_id,
            SessionChange.name == applied.name,
            SessionChange.from_trial == applied.from_trial,
            SessionChange.status == ChangeStatus.APPLIED,
            SessionChange.id < applied.change_id,
        )
        first = db.scalars(
            select(SessionChange).where(*earlier).order_by(SessionChange.id).limit(1)
        ).first()
        if first is None:
            return stored
        db.execute(
            update(SessionChange)
            .where(SessionChange.id == applied.change_id)
            .values(old_value=first.old_value)
        )
        db.execute(
            update(SessionChange)
            .where(*earlier)
            .values(
                status=ChangeStatus.REPLACED,
                reason=f"replaced by a later change before trial {applied.from_trial} began",
            )
        )
    return stored


def close_changes(db: OrmSession, session_id: int) -> None:
    """The session has ended: a change still waiting for a trial's end was never taken."""
    db.execute(
        update(SessionChange)
        .where(SessionChange.session_id == session_id, SessionChange.status == ChangeStatus.ASKED)
        .values(
            status=ChangeStatus.NOT_APPLIED,
            reason="the session ended before the change could apply",
        )
    )


def store_status(
    db: OrmSession, session_id: int, status: str, reason: str | None, *, end: bool = False
) -> None:
    """The session's status from its loop; a change while it runs only while it is active."""
    values: dict[str, object] = {"status": status, "status_reason": reason}
    stmt = update(Session).where(Session.id == session_id)
    if end:
        values["ended_at"] = utcnow()
        close_changes(db, session_id)
    else:
        stmt = stmt.where(Session.status.in_(ACTIVE))
    db.execute(stmt.values(**values))


class SessionWriter:
    """The writer thread of one session. ``put`` never blocks when the queue is unbounded
    (``maxsize=0``: the process runtime, whose worker bounds what is in flight)."""

    def __init__(
        self,
        session_id: int,
        config: SessionConfig,
        device: str,
        factory: sessionmaker[OrmSession],
        *,
        maxsize: int = 0,
        recording: SessionRecording | None = None,
        views: LiveViews | None = None,
        on_failure: Callable[[str], None] | None = None,
        group_s: float = 0.0,
    ) -> None:
        self.session_id = session_id
        self.group_s = group_s  # how long a transaction gathers messages (group commit)
        self.factory = factory
        self.rows = TrialRows(session_id, config, device)
        self.queue: queue.Queue[Message] = queue.Queue(maxsize=maxsize)
        self.recording = recording
        self._views = views
        self._on_failure = on_failure
        self.stored = 0  # messages stored (committed)
        self.failure: str | None = None
        self._end_taken = False  # the End is off the queue (a failure after it must not wait)
        self.ended = threading.Event()
        self.on_end: Callable[[], None] | None = None  # called once the end is stored
        self._thread = threading.Thread(
            target=self._run, name=f"session-{session_id}-writer", daemon=True
        )

    def start(self) -> None:
        self._thread.start()

    def join(self, timeout: float | None = None) -> None:
        join_if_started(self._thread, timeout)

    def is_alive(self) -> bool:
        return self._thread.is_alive()

    def _run(self) -> None:
        try:
            self._write()
        except Exception as exc:  # the database failed: hold the device, keep the loop unblocked
            reason = f"storing the session's data failed: {type(exc).__name__}: {exc}"
            log.error("session %s: %s", self.session_id, reason)
            self.failure = reason
            if self._on_failure is not None:
                self._on_failure(reason)
            while not self._end_taken and not isinstance(self.queue.get(), End):
                pass
            try:
                with self.factory() as db:
                    store_status(db, self.session_id, "failed", reason, end=True)
                    db.commit()
            except Exception:
                log.exception("session %s: its end could not be stored", self.session_id)
            self.close_recording()
            self._ended()

    def _ended(self) -> None:
        if self.on_end is not None:
            try:
                self.on_end()
            except Exception:
                log.exception("session %s: after its end", self.session_id)
        self.ended.set()

    def _write(self) -> None:
        """Store what has come, in batches: what is waiting, and what comes within ``group_s``
        of the first (up to BATCH), in one transaction; then the recording is fed with it. A
        lagging writer catches up in fewer, larger commits and recording calls; with
        ``group_s`` 0 an idle one stores each message as it comes."""
        with self.factory() as db:
            while True:
                batch = [self.queue.get()]
                until = time.monotonic() + self.group_s
                # a status change (a protective stop's pause) is stored at once, not grouped
                while len(batch) < BATCH and not isinstance(batch[-1], End | StatusChange):
                    try:
                        left = until - time.monotonic()
                        batch.append(
                            self.queue.get(timeout=left) if left > 0 else self.queue.get_nowait()
                        )
                    except queue.Empty:
                        break
                end = batch[-1] if isinstance(batch[-1], End) else None
                self._end_taken = end is not None
                for item in batch:
                    match item:
                        case Event():
                            store_event(db, self.rows, item)
                        case Chunk():
                            store_chunk(db, self.rows, item)
                        case TrialDone():
                            store_trial(db, self.rows, StoredTrial.of(item))
                        case SettingApplied():
                            store_setting(db, self.session_id, item)
                        case StatusChange(status=status, reason=reason):
                            store_status(db, self.session_id, status, reason)
                db.commit()
                self._record(batch)
                if end is not None:
                    if self.recording is not None:  # its end on the view's timeline
                        self.recording.ended(end.status, end.reason)
                    self.close_recording()  # the device and its port are free once it ends
                    store_status(db, self.session_id, end.status, end.reason, end=True)
                    db.commit()
                self.stored += len(batch)
                if end is not None:
                    self._ended()
                    return

    def _record(self, batch: list[Message]) -> None:
        """Feed the recording; consecutive chunks of one trial go in as one block."""
        rec = self.recording
        if rec is None:
            return
        k = 0
        while k < len(batch):
            item = batch[k]
            match item:
                case Chunk(trial=index):
                    run = [item]
                    while k + 1 < len(batch):
                        nxt = batch[k + 1]
                        if not (isinstance(nxt, Chunk) and nxt.trial == index):
                            break
                        run.append(nxt)
                        k += 1
                    block = (
                        run[0].block
                        if len(run) == 1
                        else {n: np.concatenate([c.block[n] for c in run]) for n in run[0].block}
                    )
                    rec.block(index, block)
                case Event():
                    rec.event(item)
                case TrialDone(record=record):
                    rec.trial(record)
                case SettingApplied():
                    rec.setting(item)
            k += 1

    def close_recording(self) -> None:
        if self.recording is not None and self._views is not None:
            self._views.close(self.recording)
        elif self.recording is not None:
            self.recording.close()


def import_spool(factory: sessionmaker[OrmSession], spool: Spool, config: SessionConfig) -> int:
    """Store what the database does not have of ``spool``; the number of items stored.

    A chunk is known by its trial and first sample time, an event by its trial, time and
    states, a trial result by its trial (a result already stored is kept). A session still
    marked active becomes ``interrupted`` with the spool's reason; a session already ended
    keeps its end."""
    sid = spool.header.session_id
    rows = TrialRows(sid, config, config.device)
    added = 0
    with factory() as db:
        for item in spool.items:
            match item:
                case Chunk(trial=index, block=block):
                    tid = rows.trial_id(db, index, float(block["t"][0]))
                    if (
                        db.scalar(
                            select(SignalChunk.id).where(
                                SignalChunk.trial_id == tid,
                                SignalChunk.t_start == float(block["t"][0]),
                            )
                        )
                        is None
                    ):
                        store_chunk(db, rows, item)
                        added += 1
                case Event(trial=index) if index:
                    tid = rows.trial_id(db, index, item.t)
                    if (
                        db.scalar(
                            select(TrialEvent.id).where(
                                TrialEvent.trial_id == tid,
                                TrialEvent.t == item.t,
                                TrialEvent.to_state == item.to_state,
                            )
                        )
                        is None
                    ):
                        store_event(db, rows, item)
                        added += 1
                case StoredTrial(index=index):
                    trial = db.get(Trial, rows.trial_id(db, index, item.t_start))
                    if trial is not None and trial.kind == IN_PROGRESS:
                        store_trial(db, rows, item)
                        added += 1
                case SettingApplied():
                    added += store_setting(db, sid, item)
                case _:
                    pass
        h = spool.header
        reason = (
            f"the service stopped while it ran ({h.reason}): the device worker held the arm "
            f"(protective stop) at {h.t_stop_s:.1f} s and saved what was not yet stored "
            f"({len(spool.items)} records, imported)"
        )
        db.execute(
            update(Session)
            .where(Session.id == sid, Session.status.in_(ACTIVE))
            .values(status="interrupted", status_reason=reason, ended_at=utcnow())
        )
        close_changes(db, sid)
        db.commit()
    return added
