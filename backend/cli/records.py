"""The records' commands: ``users``, ``audit verify|anchor``, ``backup``, ``restore``."""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

T = TypeVar("T")

if TYPE_CHECKING:
    from sqlalchemy import Engine
    from sqlalchemy.orm import Session as OrmSession

    from backend.core.config import Settings
    from backend.models.audit_chain import Anchor, Verdict


def _password_from_stdin(what: str) -> str | None:
    """A password read from standard input (never from the command line), or None (with a
    message) when none was given."""
    password = sys.stdin.readline().rstrip("\n")
    if not password:
        print(f"error: give {what} on standard input", file=sys.stderr)
        return None
    return password


@contextlib.contextmanager
def _migrated_db() -> Iterator[OrmSession]:
    """A session on the settings' database, migrated to the head first."""
    from sqlalchemy.orm import Session

    from backend.core.config import get_settings
    from backend.core.db import make_engine, upgrade_database

    settings = get_settings()
    upgrade_database(settings)
    engine = make_engine(settings)
    try:
        with Session(engine) as db:
            yield db
    finally:
        engine.dispose()


def _audit_user_change(
    db: OrmSession, action: str, user_id: int, detail: dict[str, object]
) -> None:
    """A user change made on the server's command line, in the audit trail as the API's are
    (``create`` / ``update`` of the ``user``, the password never): no API user made it, so the
    row says so and names the operating-system account that ran the command."""
    import pwd

    from backend.core.audit import audit

    try:
        os_user = pwd.getpwuid(os.getuid()).pw_name
    except KeyError:  # an account without a name (a container's bare uid)
        os_user = f"uid {os.getuid()}"
    audit(
        db,
        user_id=None,
        action=action,
        resource_type="user",
        resource_id=str(user_id),
        detail={**detail, "via": "command line", "os_user": os_user},
    )


def users_create(args: argparse.Namespace) -> int:
    from backend.services.users import create_user

    password = _password_from_stdin("the password")
    if password is None:
        return 2
    try:
        with _migrated_db() as db:
            user = create_user(db, args.email, password, args.role, args.name or "")
            _audit_user_change(db, "create", user.id, {"role": user.role})
            db.commit()
            print(f"created {user.role} {user.email} (id {user.id})")
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


def _audit_verdict(anchors: list[Anchor], *, on_disk: bool = False) -> Verdict | None:
    """The chain's verdict (through ``anchors``), or None said in words (exit 2). ``on_disk``:
    every row it read is on the disk before it is given (a read's audit row may be committed
    a moment before it is flushed: backend.core.db.relax_commit)."""
    from sqlalchemy.orm import Session

    from backend.core.db import make_durable
    from backend.models.audit_chain import verify

    def walk(_settings: Settings, engine: Engine) -> Verdict:
        with Session(engine) as db:
            verdict = verify(db, anchors)
        if on_disk:
            make_durable(engine)
        return verdict

    return _on_the_database(walk, "cannot read the audit trail: ")


def audit_verify(args: argparse.Namespace) -> int:
    """Recompute the audit trail's hash chain, through every ``--anchor``; exit 1 at the first
    broken link or anchor not reached."""
    from backend.models.audit_chain import Anchor

    try:
        anchors = [Anchor.parse(a) for a in args.anchor]
    except ValueError as exc:
        print(f"error: --anchor: {exc}", file=sys.stderr)
        return 2
    verdict = _audit_verdict(anchors)
    if verdict is None:
        return 2
    if verdict.broken is not None:
        b = verdict.broken
        print(f"audit trail BROKEN at row {b.row_id}: {b.problem}")
        if verdict.last_id is not None:
            print(f"rows up to id {verdict.last_id} verify (row_hash {verdict.last_hash})")
        return 1
    print(f"audit trail intact: {verdict.rows} rows")
    if anchors:
        print(f"it reaches the {len(anchors)} anchor(s) given")
    if verdict.last_id is not None:
        print(f"last row: id {verdict.last_id}, row_hash {verdict.last_hash}")
    return 0


def audit_anchor(args: argparse.Namespace) -> int:
    """Verify the chain, then print its head (``ID:HASH``) on its own: keep it outside."""
    from backend.models.audit_chain import Anchor

    verdict = _audit_verdict([], on_disk=True)  # an anchor a power cut cannot take back
    if verdict is None:
        return 2
    if verdict.broken is not None:
        print(
            f"error: the audit trail is broken at row {verdict.broken.row_id} "
            f"({verdict.broken.problem}): no anchor for it; see 'reachassist audit verify'",
            file=sys.stderr,
        )
        return 1
    if verdict.last_id is None:
        print("error: the audit trail is empty: nothing to anchor yet", file=sys.stderr)
        return 1
    assert verdict.last_hash is not None  # a row's
    print(Anchor(verdict.last_id, verdict.last_hash))
    print(
        f"the audit trail's head after {verdict.rows} rows: keep this line outside the "
        "database (docs/operations.md, 'Audit anchors'); 'reachassist audit verify --anchor "
        "ID:HASH' checks the trail still reaches it",
        file=sys.stderr,
    )
    return 0


def users_change(args: argparse.Namespace) -> int:
    """``users deactivate|reactivate|set-role|set-password``: each revokes the user's tokens."""
    from backend.services.users import (
        UnknownUserError,
        get_user_by_email,
        set_active,
        set_password,
        set_role,
    )

    password = ""
    if args.users_command == "set-password":
        given = _password_from_stdin("the new password")
        if given is None:
            return 2
        password = given
    try:
        with _migrated_db() as db:
            user = get_user_by_email(db, args.email)
            changed: dict[str, object]
            if args.users_command == "deactivate":
                revoked, done = set_active(db, user, False), "deactivated"
                changed = {"is_active": False}
            elif args.users_command == "reactivate":
                revoked, done = set_active(db, user, True), "reactivated"
                changed = {"is_active": True}
            elif args.users_command == "set-role":
                revoked, done = set_role(db, user, args.role), f"made {args.role}"
                changed = {"role": args.role}
            else:
                revoked, done = set_password(db, user, password), "given a new password"
                changed = {"password": "(reset)"}
            _audit_user_change(db, "update", user.id, {**changed, "tokens_revoked": revoked})
            db.commit()
            print(f"{user.email} {done}; {revoked} token(s) revoked")
    except (ValueError, UnknownUserError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


def _on_the_database(work: Callable[[Settings, Engine], T], what: str = "") -> T | None:
    """``work`` on DATABASE_URL's engine (disposed after); what went wrong said in words, with
    ``what`` before it: None."""
    from sqlalchemy.exc import SQLAlchemyError

    from backend.backup import BackupError
    from backend.core.config import get_settings
    from backend.core.db import make_engine

    settings = get_settings()
    engine = make_engine(settings)
    try:
        return work(settings, engine)
    except (BackupError, SQLAlchemyError) as exc:
        print(f"error: {what}{exc}", file=sys.stderr)
        return None
    finally:
        engine.dispose()


def backup(args: argparse.Namespace) -> int:
    """A backup of the database and DATA_DIR into a new folder (docs/operations.md)."""
    from backend.backup import backup, data_rows

    m = _on_the_database(lambda s, e: backup(s, e, Path(args.out), with_key=args.with_key))
    if m is None:
        return 1
    rows = data_rows(m.rows)
    print(
        f"backup written to {args.out}: the {m.database} database ({rows} rows), "
        f"{len(m.files) - 1} other files, manifest.json with their SHA-256"
        + ("" if m.with_key else "; the signing key not included (--with-key)")
    )
    if m.audit_anchor:
        print(f"audit anchor at the backup: {m.audit_anchor} (keep it outside, with its log)")
    return 0


def restore(args: argparse.Namespace) -> int:
    """A backup brought back into an empty DATABASE_URL and DATA_DIR, then checked."""
    from backend.backup import data_rows, restore

    done = _on_the_database(lambda s, e: restore(s, e, Path(args.folder)))
    if done is None:
        return 1
    rows = data_rows(done.rows)
    print(
        f"restored the backup of {done.manifest.created_at}: {rows} rows, as many as it holds; "
        f"{done.files} files into DATA_DIR; the audit trail verifies"
        + (" through the backup's anchor" if done.manifest.audit_anchor else "")
    )
    return 0
