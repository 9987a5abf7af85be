"""Backups of the clinic's data and their restore (``reachassist backup`` / ``restore``).

A backup is a folder: the database (SQLite: its online backup API, a consistent copy while the
service runs and sessions record; PostgreSQL: ``pg_dump`` of one snapshot), the sessions'
recordings and the device workers' spool from ``DATA_DIR``, the token signing key only when
asked (``--with-key``), and ``manifest.json``: each file's size and SHA-256, each table's row
count and the audit trail's head (an anchor) as the database snapshot had them.

A restore goes into an empty ``DATABASE_URL`` and an empty ``DATA_DIR``: it checks every file
against the manifest first, loads the database, copies the files, applies the migrations of a
newer release, and then checks what it restored: every table's rows counted again and the audit
chain verified through the backup's anchor. Anything wrong is refused in words
(:class:`BackupError`), before anything is written where it can be.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sqlite3
import subprocess
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from sqlalchemy import Connection, Engine, func, inspect, select, table, text
from sqlalchemy.engine import URL, make_url

from backend import __version__
from backend.core.config import Settings
from backend.core.secret import KEY_FILE
from backend.models import Base
from backend.models.audit_chain import Anchor, check, verify
from backend.runtime.spool import spool_dir

MANIFEST = "manifest.json"
FORMAT = 1
#: the database's file in a backup, by database
DATABASE_FILES = {"sqlite": "database.sqlite3", "postgresql": "database.pgdump"}
#: what of DATA_DIR a backup holds (the key only with --with-key)
RECORDINGS = "recordings"
SPOOL = "spool"
HASH_BLOCK = 1 << 20


class BackupError(RuntimeError):
    """A backup or a restore that cannot go on, in words."""


@dataclass(frozen=True)
class Entry:
    path: str  # relative to the backup's folder
    size: int
    sha256: str


@dataclass(frozen=True)
class Manifest:
    format: int
    created_at: str
    version: str
    database: str  # sqlite | postgresql
    revision: str | None  # the migrations' revision of the copy
    rows: dict[str, int]
    audit_anchor: str | None  # ID:HASH of the trail's last row in the copy
    with_key: bool
    files: list[Entry] = field(default_factory=list)

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2, sort_keys=True) + "\n"

    @classmethod
    def read(cls, folder: Path) -> Manifest:
        path = folder / MANIFEST
        try:
            doc = json.loads(path.read_text())
            files = [Entry(**e) for e in doc.pop("files")]
            manifest = cls(**doc, files=files)
        except (OSError, ValueError, TypeError, KeyError) as exc:
            raise BackupError(f"{path} is not a ReachAssist backup's manifest ({exc})") from None
        if manifest.format != FORMAT:
            raise BackupError(f"{path}: backup format {manifest.format}, this release reads 1")
        return manifest


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        while block := f.read(HASH_BLOCK):
            h.update(block)
    return h.hexdigest()


#: the migrations' own table: copied with the rest, but it holds no clinic data
_MIGRATIONS_TABLE = "alembic_version"


def _tables() -> list[str]:
    return [t.name for t in Base.metadata.sorted_tables] + [_MIGRATIONS_TABLE]


def data_rows(rows: dict[str, int]) -> int:
    """The rows of the clinic's tables among ``rows`` (table -> rows), the migrations' apart."""
    return sum(n for table, n in rows.items() if table != _MIGRATIONS_TABLE)


def _counts(conn: Connection) -> dict[str, int]:
    present = set(inspect(conn).get_table_names())
    return {
        name: int(conn.execute(select(func.count()).select_from(table(name))).scalar_one())
        for name in _tables()
        if name in present
    }


def _revision(conn: Connection) -> str | None:
    if _MIGRATIONS_TABLE not in inspect(conn).get_table_names():
        return None
    value = conn.execute(text("SELECT version_num FROM alembic_version")).scalar()
    return None if value is None else str(value)


def _anchor(conn: Connection) -> str | None:
    """The trail's head as ``ID:HASH`` (the chain verified), None for an empty trail."""
    from backend.models import AuditEvent

    verdict = check(conn.execute(select(AuditEvent.__table__).order_by(AuditEvent.id)))
    if verdict.broken is not None:
        raise BackupError(
            f"the audit trail is broken at row {verdict.broken.row_id} "
            f"({verdict.broken.problem}): see 'reachassist audit verify' before a backup"
        )
    if verdict.last_id is None or verdict.last_hash is None:
        return None
    return str(Anchor(verdict.last_id, verdict.last_hash))


def _libpq(url: URL) -> tuple[list[str], dict[str, str]]:
    """``pg_dump``/``pg_restore`` connection arguments for ``url`` and their environment: the
    password in ``PGPASSWORD``, never on a command line another user's ``ps`` shows."""
    args = ["--dbname", url.database or ""]
    if url.host:
        args += ["--host", url.host]
    if url.port:
        args += ["--port", str(url.port)]
    if url.username:
        args += ["--username", url.username]
    env = {**os.environ, "PGCONNECT_TIMEOUT": "10"}
    if url.password is not None:
        env["PGPASSWORD"] = str(url.password)
    return args, env


def _run(cmd: list[str], env: dict[str, str], what: str) -> None:
    try:
        done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=3600)
    except FileNotFoundError:
        raise BackupError(
            f"{cmd[0]} is not installed: a PostgreSQL {what} needs PostgreSQL's client tools "
            "(Debian: apt install postgresql-client)"
        ) from None
    if done.returncode != 0:
        raise BackupError(f"{cmd[0]} failed: {done.stderr.strip()[-2000:]}")


def _private_dir(path: Path) -> None:
    path.mkdir(mode=0o700, parents=True, exist_ok=True)
    os.chmod(path, 0o700)


def _empty_or_absent(path: Path) -> bool:
    return not path.exists() or (path.is_dir() and not any(path.iterdir()))


def _copy_tree(src: Path, dst: Path) -> Iterator[Path]:
    """Every file under ``src`` copied to ``dst`` (private modes); the copies' paths."""
    for path in sorted(src.rglob("*")):
        if not path.is_file() or path.name.endswith(".partial"):
            continue
        target = dst / path.relative_to(src)
        _private_dir(target.parent)
        shutil.copyfile(path, target)
        os.chmod(target, 0o600)
        yield target


# -- backup -----------------------------------------------------------------------------------


def _backup_sqlite(engine: Engine, out: Path) -> tuple[dict[str, int], str | None, str | None]:
    """SQLite's online backup API into ``out``: one consistent copy while others write. The
    counts, revision and anchor are read from the copy itself."""
    database = make_url(str(engine.url)).database
    if not database or database == ":memory:":
        raise BackupError("an in-memory database has nothing to back up")
    src = sqlite3.connect(database, timeout=30)
    dst = sqlite3.connect(out)
    try:
        src.backup(dst, pages=4096)  # a step at a time: writers are not held for the whole copy
    finally:
        dst.close()
        src.close()
    os.chmod(out, 0o600)
    from sqlalchemy import create_engine

    copy = create_engine(f"sqlite:///{out}")
    try:
        with copy.connect() as conn:
            return _counts(conn), _revision(conn), _anchor(conn)
    finally:
        copy.dispose()


def _backup_postgresql(engine: Engine, out: Path) -> tuple[dict[str, int], str | None, str | None]:
    """``pg_dump`` of one snapshot, exported by a repeatable-read transaction that counts the
    rows and reads the trail's head in that same snapshot."""
    url = engine.url
    args, env = _libpq(url)
    with engine.connect() as conn:
        conn.execution_options(isolation_level="REPEATABLE READ")
        with conn.begin():
            snapshot = str(conn.execute(text("SELECT pg_export_snapshot()")).scalar_one())
            counts, revision, anchor = _counts(conn), _revision(conn), _anchor(conn)
            _run(
                [
                    "pg_dump",
                    "--format=custom",
                    "--no-owner",
                    "--no-privileges",
                    f"--snapshot={snapshot}",
                    "--file",
                    str(out),
                    *args,
                ],
                env,
                "backup",
            )
    os.chmod(out, 0o600)
    return counts, revision, anchor


def backup(settings: Settings, engine: Engine, out: Path, *, with_key: bool = False) -> Manifest:
    """Write a backup of the database and ``DATA_DIR`` into ``out`` (empty or new)."""
    if not _empty_or_absent(out):
        raise BackupError(f"--out {out} is not empty: give a new folder for each backup")
    kind = engine.dialect.name
    if kind not in DATABASE_FILES:
        raise BackupError(f"a {kind} database cannot be backed up by this release")
    _private_dir(out)
    db_file = out / DATABASE_FILES[kind]
    taker = _backup_sqlite if kind == "sqlite" else _backup_postgresql
    counts, revision, anchor = taker(engine, db_file)
    # the files after the database: a recording may hold a little more than its session's rows
    copies = [db_file]
    copies += _copy_tree(settings.data_dir / RECORDINGS, out / RECORDINGS)
    copies += _copy_tree(spool_dir(settings.data_dir), out / SPOOL)
    key = settings.data_dir / KEY_FILE
    if with_key:
        if not key.is_file():
            raise BackupError(
                f"--with-key: there is no {key} (the key is SECRET_KEY, kept where you keep it)"
            )
        shutil.copyfile(key, out / KEY_FILE)
        os.chmod(out / KEY_FILE, 0o600)
        copies.append(out / KEY_FILE)
    manifest = Manifest(
        format=FORMAT,
        created_at=datetime.now(UTC).isoformat(timespec="seconds"),
        version=__version__,
        database=kind,
        revision=revision,
        rows=counts,
        audit_anchor=anchor,
        with_key=with_key,
        files=[
            Entry(str(p.relative_to(out)), p.stat().st_size, _sha256(p)) for p in sorted(copies)
        ],
    )
    (out / MANIFEST).write_text(manifest.to_json())
    os.chmod(out / MANIFEST, 0o600)
    return manifest


# -- restore ----------------------------------------------------------------------------------


def check_files(folder: Path) -> Manifest:
    """The backup's manifest, every file it lists there with its size and SHA-256."""
    manifest = Manifest.read(folder)
    for e in manifest.files:
        path = folder / e.path
        if not path.resolve().is_relative_to(folder.resolve()):
            raise BackupError(f"the manifest names {e.path!r}, outside the backup")
        if not path.is_file():
            raise BackupError(f"{e.path} is missing from the backup")
        if path.stat().st_size != e.size or _sha256(path) != e.sha256:
            raise BackupError(f"{e.path} is not the file the backup wrote (its SHA-256 differs)")
    return manifest


@dataclass(frozen=True)
class Restored:
    manifest: Manifest
    rows: dict[str, int]
    files: int


def _database_is_empty(engine: Engine) -> bool:
    with engine.connect() as conn:
        return not set(inspect(conn).get_table_names()) & set(_tables())


def restore(settings: Settings, engine: Engine, folder: Path) -> Restored:
    """Bring a backup back into an empty database and an empty ``DATA_DIR``, then check it."""
    manifest = check_files(folder)
    kind = engine.dialect.name
    if kind != manifest.database:
        raise BackupError(
            f"the backup is of a {manifest.database} database; DATABASE_URL is {kind}: restore "
            f"into a {manifest.database} database"
        )
    if not _database_is_empty(engine):
        raise BackupError("DATABASE_URL is not empty: restore into a new, empty database")
    data = settings.data_dir
    for name in (RECORDINGS, SPOOL, KEY_FILE):
        if (data / name).exists() and not _empty_or_absent(data / name):
            raise BackupError(f"{data / name} exists: restore into a new, empty DATA_DIR")
    db_file = folder / DATABASE_FILES[kind]
    if kind == "sqlite":
        target = make_url(str(engine.url)).database
        if not target or target == ":memory:":
            raise BackupError("restore into a SQLite file, not an in-memory database")
        engine.dispose()
        Path(target).parent.mkdir(parents=True, exist_ok=True)
        src, dst = sqlite3.connect(db_file), sqlite3.connect(target)
        try:
            src.backup(dst)
        finally:
            dst.close()
            src.close()
        os.chmod(target, 0o600)
    else:
        args, env = _libpq(engine.url)
        _run(
            [
                "pg_restore",
                "--no-owner",
                "--no-privileges",
                "--single-transaction",
                "--exit-on-error",
                *args,
                str(db_file),
            ],
            env,
            "restore",
        )
    files = 0
    _private_dir(data)
    files += sum(1 for _ in _copy_tree(folder / RECORDINGS, data / RECORDINGS))
    files += sum(1 for _ in _copy_tree(folder / SPOOL, data / SPOOL))
    if (folder / KEY_FILE).is_file():
        shutil.copyfile(folder / KEY_FILE, data / KEY_FILE)
        os.chmod(data / KEY_FILE, 0o600)
    with engine.connect() as conn:
        rows = _counts(conn)
    if rows != manifest.rows:
        differ = {t: (manifest.rows.get(t), rows.get(t)) for t in set(rows) | set(manifest.rows)}
        differ = {t: v for t, v in differ.items() if v[0] != v[1]}
        raise BackupError(
            f"the restored rows differ from the backup's (table: backup, now): {differ}"
        )
    from backend.core.db import upgrade_database

    upgrade_database(settings)  # a backup of an older release: its migrations since
    from sqlalchemy.orm import Session as OrmSession

    anchors = [Anchor.parse(manifest.audit_anchor)] if manifest.audit_anchor else []
    with OrmSession(engine) as db:
        verdict = verify(db, anchors)
    if verdict.broken is not None:
        raise BackupError(
            f"the restored audit trail is broken at row {verdict.broken.row_id}: "
            f"{verdict.broken.problem}"
        )
    return Restored(manifest, rows, files)
