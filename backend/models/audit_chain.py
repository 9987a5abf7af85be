"""The audit trail's hash chain: each ``audit_event`` row carries ``prev_hash`` (the previous
row's ``row_hash``; 64 zeros for the first row) and ``row_hash``, the SHA-256 of the row's fields
and ``prev_hash`` serialised as sorted-key JSON. Editing, removing or inserting a row behind the
application's back breaks the chain, and :func:`verify` names the first broken link.

Rows get their id, time and hashes in a ``before_flush`` hook, for every ORM session: under a lock
that serialises appends (PostgreSQL: a transaction-level advisory lock; SQLite: the database's
write lock, taken before the last row is read) the last row is read and the new rows numbered
``last id + 1, + 2, ...``. The primary key makes a fork impossible even without the lock: two rows
claiming the same predecessor would have the same id.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import Connection, event, insert, select, text
from sqlalchemy import inspect as orm_inspect
from sqlalchemy.orm import Session, UOWTransaction

from backend.models.tables import AuditEvent, utcnow

GENESIS = "0" * 64
#: the key of PostgreSQL's transaction-level advisory lock that serialises appends
PG_APPEND_LOCK = 0x5241_4155_4449_54  # "RAAUDIT"
FIELDS = (
    "id",
    "at",
    "user_id",
    "action",
    "resource_type",
    "resource_id",
    "outcome",
    "client_addr",
    "detail",
)


def _iso_utc(at: datetime) -> str:
    """``at`` in UTC, ISO 8601 with microseconds (SQLite gives back naive UTC datetimes)."""
    aware = at.replace(tzinfo=UTC) if at.tzinfo is None else at.astimezone(UTC)
    return aware.isoformat(timespec="microseconds")


def row_hash(fields: Mapping[str, Any], prev_hash: str) -> str:
    """SHA-256 (hex) of a row's fields (:data:`FIELDS`) and ``prev_hash``, as sorted-key JSON."""
    doc = {name: fields[name] for name in FIELDS}
    doc["at"] = _iso_utc(doc["at"])
    doc["prev_hash"] = prev_hash
    blob = json.dumps(doc, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def _fields(ev: Any) -> dict[str, Any]:
    return {name: getattr(ev, name) for name in FIELDS}


def _take_append_lock(conn: Connection) -> None:
    if conn.dialect.name == "postgresql":
        conn.execute(_PG_LOCK, {"k": PG_APPEND_LOCK})
    elif conn.dialect.name == "sqlite":
        # a write statement (matching no row) makes this transaction the writer now, before
        # the last row is read; the write lock is held until commit or rollback
        conn.execute(_SQLITE_LOCK)


_PG_LOCK = text("SELECT pg_advisory_xact_lock(:k)")
_SQLITE_LOCK = text("UPDATE audit_event SET id = id WHERE id = -1")
_HEAD = select(AuditEvent.id, AuditEvent.row_hash).order_by(AuditEvent.id.desc()).limit(1)
_INSERT = insert(AuditEvent)


def _head(conn: Connection) -> tuple[int, str]:
    """Under the append lock (held to the transaction's end): the next row's id and its
    ``prev_hash``."""
    _take_append_lock(conn)
    row = conn.execute(_HEAD).first()
    return (row.id + 1, row.row_hash) if row is not None else (1, GENESIS)


def _link(fields: dict[str, Any], row_id: int, prev: str) -> dict[str, Any]:
    """``fields`` made the chain's row ``row_id`` after ``prev``: its id, time (now if unset),
    detail as the database gives it back (JSON types, string keys) and hashes, in place."""
    fields["id"] = row_id
    at = fields.get("at")
    fields["at"] = utcnow() if at is None else at.astimezone(UTC)
    fields["detail"] = json.loads(json.dumps(fields.get("detail") or {}))
    fields["prev_hash"] = prev
    fields["row_hash"] = row_hash(fields, prev)
    return fields


def append(conn: Connection, **fields: Any) -> None:
    """Append one row (:data:`FIELDS` but ``id`` and ``at``) to the chain in ``conn``'s
    transaction: one Core insert, no unit of work (the API's audit rows: one a request)."""
    row_id, prev = _head(conn)
    conn.execute(_INSERT, _link(fields, row_id, prev))


@event.listens_for(Session, "before_flush")
def _chain_new_events(db: Session, _flush: UOWTransaction, _instances: object) -> None:
    new = [o for o in db.new if isinstance(o, AuditEvent)]
    if not new:
        return
    new.sort(key=lambda o: orm_inspect(o).insert_order or 0)
    row_id, prev = _head(db.connection())
    for ev in new:
        for name, value in _link(_fields(ev), row_id, prev).items():
            setattr(ev, name, value)
        prev = ev.row_hash
        row_id += 1


@dataclass(frozen=True)
class Break:
    """The first broken link: the row's id and what is wrong with it."""

    row_id: int
    problem: str


@dataclass(frozen=True)
class Verdict:
    rows: int
    last_id: int | None
    last_hash: str | None
    broken: Break | None


@dataclass(frozen=True)
class Anchor:
    """The chain's head at some moment: its last row's id and ``row_hash``, written as
    ``ID:HASH``. Kept outside the database (docs/operations.md), it is what someone with the
    database's rights cannot rewrite: a chain rewritten and recomputed, cut short or emptied no
    longer reaches it."""

    row_id: int
    row_hash: str

    def __str__(self) -> str:
        return f"{self.row_id}:{self.row_hash}"

    @classmethod
    def parse(cls, text: str) -> Anchor:
        """``ID:HASH`` as :meth:`__str__` writes it (ValueError, in words, otherwise)."""
        row_id, sep, digest = text.strip().partition(":")
        digest = digest.lower()
        if (
            not sep
            or not row_id.isdigit()
            or not 1 <= len(row_id) <= 19
            or len(digest) != 64
            or any(c not in "0123456789abcdef" for c in digest)
        ):
            raise ValueError(
                "an anchor is ID:HASH as 'reachassist audit anchor' prints it (a row id, a "
                "colon and 64 hexadecimal digits)"
            )
        return cls(int(row_id), digest)


def check(rows: Iterable[Any], anchors: Iterable[Anchor] = ()) -> Verdict:
    """Walk rows (objects with :data:`FIELDS`, ``prev_hash``, ``row_hash``) in id order; the
    chain must pass through every one of ``anchors`` (a head kept outside the database)."""
    expected = {a.row_id: a.row_hash for a in anchors}
    n = 0
    prev_id: int | None = None
    prev_hash = GENESIS
    for r in rows:
        n += 1
        if r.prev_hash != prev_hash:
            expected_id = 1 if prev_id is None else prev_id + 1
            if r.id != expected_id:
                first = "the start" if prev_id is None else f"row {prev_id}"
                what = f"row missing: the chain is broken between {first} and row {r.id}"
            elif prev_id is None:
                what = "link broken: the first row does not start the chain"
            else:
                what = f"link broken: prev_hash is not row {prev_id}'s row_hash"
            return Verdict(n, prev_id, prev_hash, Break(r.id, what))
        if r.row_hash != row_hash(_fields(r), r.prev_hash):
            return Verdict(n, prev_id, prev_hash, Break(r.id, "content changed"))
        anchored = expected.pop(r.id, None)
        if anchored is not None and anchored != r.row_hash:
            return Verdict(
                n,
                prev_id,
                prev_hash,
                Break(r.id, "rewritten: its hash is not the one in the anchor kept outside"),
            )
        prev_id, prev_hash = r.id, r.row_hash
    if expected:
        unreached = min(expected)
        return Verdict(
            n,
            prev_id,
            prev_hash if prev_id is not None else None,
            Break(unreached, "rows removed: the chain no longer reaches the anchor kept outside"),
        )
    return Verdict(n, prev_id, prev_hash if prev_id is not None else None, None)


def verify(db: Session, anchors: Iterable[Anchor] = ()) -> Verdict:
    """Recompute every row's hash and link, in id order (streamed), through ``anchors``."""
    rows = db.execute(
        select(AuditEvent.__table__).order_by(AuditEvent.id).execution_options(yield_per=500)
    )
    return check(rows, anchors)
