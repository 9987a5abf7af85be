"""Which device units are in use, and by which session: one session per unit, across every
service instance sharing the database.

Every instance keeps its own table of the units it holds. On PostgreSQL each held unit and each
session it runs is also a session-level **advisory lock** taken on one connection of the
instance kept for that purpose: two instances can never hold one unit, and when an instance dies
its connection closes and the database releases its locks. Another instance can then tell a
session that nobody runs any more (its lock is free) from one that runs elsewhere (its lock is
held). SQLite has one instance per database file: the local table is the whole truth.
"""

from __future__ import annotations

import hashlib
import logging
import threading

from sqlalchemy import Connection, Engine, text

log = logging.getLogger(__name__)


def _namespace(name: str) -> int:
    """A stable signed 32-bit key for a kind of lock (the first key of an advisory lock)."""
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:4], "big", signed=True)


SESSION_LOCKS = _namespace("reachassist:session")


def unit_namespace(device: str) -> int:
    return _namespace(f"reachassist:unit:{device}")


class UnitLocks:
    """``units`` units of each device kind; ``engine`` a PostgreSQL engine to share them with
    other instances (``None``: this instance alone)."""

    def __init__(self, units: int, engine: Engine | None = None) -> None:
        self.units = units
        self._held: dict[tuple[str, int], int] = {}  # (device, unit) -> session id
        self._sessions: set[int] = set()  # the sessions this instance holds
        self.lost: set[int] = set()  # sessions whose lock was lost with a connection
        self._retake_pending = False
        self._lock = threading.Lock()
        shared = engine is not None and engine.dialect.name == "postgresql"
        self._engine = engine if shared else None
        self._conn: Connection | None = None

    @property
    def shared(self) -> bool:
        """True when the units are shared with other instances through the database."""
        return self._engine is not None

    def _db(self) -> Connection:
        if self._conn is None or self._conn.closed or self._conn.invalidated:
            self._drop()
            assert self._engine is not None
            self._conn = self._engine.connect().execution_options(isolation_level="AUTOCOMMIT")
            if self._retake_pending:  # the old connection and its locks are gone
                self._retake()
                self._retake_pending = False
        return self._conn

    def _drop(self) -> None:
        conn, self._conn = self._conn, None
        if conn is not None:
            # whatever it held must be taken again on the next connection
            self._retake_pending = self._retake_pending or bool(self._held or self._sessions)
            try:
                conn.invalidate()  # never back to the pool with locks still on it
            except Exception:
                log.exception("dropping the lock connection")

    def _retake(self) -> None:
        assert self._conn is not None
        sql = text("SELECT pg_try_advisory_lock(:ns, :key)")
        for (device, unit), sid in list(self._held.items()):
            if not self._conn.scalar(sql, {"ns": unit_namespace(device), "key": unit}):
                self.lost.add(sid)
        for sid in list(self._sessions):
            if not self._conn.scalar(sql, {"ns": SESSION_LOCKS, "key": sid}):
                self.lost.add(sid)
        if self.lost:
            log.critical("the device locks of sessions %s were lost", sorted(self.lost))

    def check(self) -> set[int]:
        """Keep the lock connection alive; after it was lost, hold every lock again. The
        sessions whose lock another instance holds now (they must stop)."""
        if self._engine is None:
            return set()
        with self._lock:
            try:
                self._db().scalar(text("SELECT 1"))
            except Exception:
                log.exception("the lock connection was lost: taking the locks again")
                self._drop()
                self._db()  # reconnects and takes them again (raises while the database is away)
            lost, self.lost = self.lost, set()
            return lost

    def _try(self, ns: int, key: int) -> bool:
        sql = text("SELECT pg_try_advisory_lock(:ns, :key)")
        return bool(self._db().scalar(sql, {"ns": ns, "key": key}))

    def _unlock(self, ns: int, key: int) -> None:
        self._db().scalar(text("SELECT pg_advisory_unlock(:ns, :key)"), {"ns": ns, "key": key})

    def claim_session(self, session_id: int) -> bool:
        """Hold ``session_id`` for this instance (False: another instance holds it)."""
        with self._lock:
            if session_id in self._sessions:
                return False  # already being started or run here
            if self._engine is not None and not self._try(SESSION_LOCKS, session_id):
                return False
            self._sessions.add(session_id)
            return True

    def release_session(self, session_id: int) -> None:
        with self._lock:
            if session_id not in self._sessions:
                return
            self._sessions.discard(session_id)
            if self._engine is not None:
                try:
                    self._unlock(SESSION_LOCKS, session_id)
                except Exception:  # the lock connection is gone: so is the lock
                    log.exception("releasing session %d", session_id)
                    self._drop()

    def claimed(self) -> set[int]:
        """The sessions this instance holds (starting or running)."""
        with self._lock:
            return set(self._sessions)

    def held_elsewhere(self, session_id: int) -> bool:
        """True when another live instance holds ``session_id`` (it runs it)."""
        if self._engine is None:
            return False
        with self._lock:
            if session_id in self._sessions:
                return False
            if self._try(SESSION_LOCKS, session_id):
                self._unlock(SESSION_LOCKS, session_id)
                return False
            return True

    def acquire(self, device: str, session_id: int) -> int | None:
        """A free unit of ``device`` for ``session_id`` (1..units), held until
        :meth:`release`; ``None`` when every unit is in use (here or elsewhere)."""
        with self._lock:
            for unit in range(1, self.units + 1):
                if (device, unit) in self._held:
                    continue
                if self._engine is not None and not self._try(unit_namespace(device), unit):
                    continue
                self._held[(device, unit)] = session_id
                return unit
            return None

    def release(self, device: str, unit: int) -> None:
        with self._lock:
            if self._held.pop((device, unit), None) is None:
                return
            if self._engine is not None:
                try:
                    self._unlock(unit_namespace(device), unit)
                except Exception:  # the lock connection is gone: so is the lock
                    log.exception("releasing %s unit %d", device, unit)
                    self._drop()

    def held(self) -> dict[tuple[str, int], int]:
        with self._lock:
            return dict(self._held)

    def close(self) -> None:
        with self._lock:
            self._drop()  # every advisory lock of this instance goes with it
