"""The tamper-evident audit trail on SQLite and a real PostgreSQL: rows cannot be replaced,
upserted, truncated, updated or deleted; each row is hash-chained to the previous one, also
under concurrent writers; ``reachassist audit verify`` names the first row edited behind the
app's back."""

from __future__ import annotations

import itertools
import os
import sqlite3
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import Engine, select, text
from sqlalchemy.engine import make_url
from sqlalchemy.exc import DBAPIError
from sqlalchemy.orm import Session as OrmSession

from backend.core.audit import audit
from backend.core.config import Settings
from backend.core.db import make_engine, upgrade_database
from backend.models import AuditEvent
from backend.models.audit_chain import GENESIS, row_hash, verify

ROW = (
    "(id, at, user_id, action, resource_type, resource_id, outcome, client_addr, detail, "
    "prev_hash, row_hash)"
)
VALUES = (
    "VALUES (1, '2026-12-16 10:00:00.000000', NULL, 'read', 'patient', '99', 'ok', NULL, '{}', "
    f"'{GENESIS}', '{'f' * 64}')"
)


@pytest.fixture
def engine(database_url: str) -> Iterator[Engine]:
    settings = Settings(DATABASE_URL=database_url)
    upgrade_database(settings)
    eng = make_engine(settings)
    yield eng
    eng.dispose()


def _write(engine: Engine, n: int, **kw: object) -> None:
    with OrmSession(engine) as db:
        for i in range(n):
            audit(
                db,
                user_id=None,
                action=str(kw.get("action", "read")),
                resource_type="patient",
                resource_id=str(i),
                client_addr="10.0.0.1",
                detail={"i": i, "nested": {"b": [1, 2.5, None], "a": "é"}},
            )
        db.commit()


def _rows(engine: Engine) -> list[AuditEvent]:
    with OrmSession(engine) as db:
        return list(db.scalars(select(AuditEvent).order_by(AuditEvent.id)))


def _verify(engine: Engine) -> tuple[int, object]:
    with OrmSession(engine) as db:
        v = verify(db)
    return v.rows, v.broken


def test_rows_are_chained_from_genesis(engine: Engine) -> None:
    _write(engine, 3)
    _write(engine, 2)
    rows = _rows(engine)
    assert [r.id for r in rows] == [1, 2, 3, 4, 5]
    assert rows[0].prev_hash == GENESIS
    for before, r in itertools.pairwise(rows):
        assert r.prev_hash == before.row_hash
    for r in rows:  # what was hashed at insert is what the database gives back
        fields = {k: getattr(r, k) for k in ("id", "at", "user_id", "action", "resource_type")}
        fields |= {k: getattr(r, k) for k in ("resource_id", "outcome", "client_addr", "detail")}
        assert r.row_hash == row_hash(fields, r.prev_hash)
    assert _verify(engine) == (5, None)


def test_replace_upsert_update_delete_truncate_are_refused(engine: Engine) -> None:
    _write(engine, 1)
    sqlite = engine.dialect.name == "sqlite"
    attempts = [
        "UPDATE audit_event SET outcome = 'tampered'",
        "DELETE FROM audit_event",
        f"INSERT INTO audit_event {ROW} {VALUES} ON CONFLICT (id) DO UPDATE SET outcome = 'x'",
    ]
    if sqlite:
        attempts += [
            f"INSERT OR REPLACE INTO audit_event {ROW} {VALUES}",
            f"REPLACE INTO audit_event {ROW} {VALUES}",
        ]
    else:
        attempts += ["TRUNCATE audit_event", "TRUNCATE audit_event CASCADE"]
    for sql in attempts:
        with engine.connect() as conn, pytest.raises(DBAPIError, match="append-only"):
            conn.execute(text(sql))
    rows = _rows(engine)
    assert [(r.id, r.resource_id, r.outcome) for r in rows] == [(1, "0", "ok")]
    assert _verify(engine) == (1, None)


def test_concurrent_writers_do_not_fork_the_chain(engine: Engine) -> None:
    threads, each = 8, 6
    errors: list[BaseException] = []
    start = threading.Barrier(threads)

    def writer(k: int) -> None:
        try:
            start.wait()
            for _ in range(each):
                _write(engine, 2, action=f"w{k}")
        except BaseException as exc:  # reported below
            errors.append(exc)

    pool = [threading.Thread(target=writer, args=(k,)) for k in range(threads)]
    for t in pool:
        t.start()
    for t in pool:
        t.join()
    assert errors == []
    rows = _rows(engine)
    assert [r.id for r in rows] == list(range(1, threads * each * 2 + 1))
    assert len({r.prev_hash for r in rows}) == len(rows)  # no two rows share a predecessor
    assert _verify(engine) == (threads * each * 2, None)


def test_the_migration_chains_the_rows_already_there(database_url: str) -> None:
    settings = Settings(DATABASE_URL=database_url)
    upgrade_database(settings, "0002")
    eng = make_engine(settings)
    try:
        with eng.begin() as conn:
            for i in range(3):
                conn.execute(
                    text(
                        "INSERT INTO audit_event (at, user_id, action, resource_type, "
                        "resource_id, outcome, client_addr, detail) VALUES "
                        "(:at, NULL, 'read', 'patient', :rid, 'ok', '127.0.0.1', :detail)"
                    ),
                    {"at": f"2026-12-0{i + 1} 08:00:00", "rid": str(i), "detail": '{"k": 1}'},
                )
        upgrade_database(settings)
        assert _verify(eng) == (3, None)
        _write(eng, 2)
        assert [r.id for r in _rows(eng)] == [1, 2, 3, 4, 5]
        assert _verify(eng) == (5, None)
    finally:
        eng.dispose()


def _cli_verify(database_url: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "DATABASE_URL": database_url}
    return subprocess.run(
        [sys.executable, "-m", "backend.cli", "audit", "verify"],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=120,
    )


def _tamper_behind_the_apps_back(engine: Engine, database_url: str, row_id: int) -> None:
    """What someone with the database (file) would do: lift the trigger, edit, put it back."""
    if engine.dialect.name == "sqlite":
        path = make_url(database_url).database
        assert path
        con = sqlite3.connect(path)
        con.execute("DROP TRIGGER audit_event_no_update")
        con.execute(
            "UPDATE audit_event SET detail = json_set(detail, '$.i', 1000) WHERE id = ?",
            (row_id,),
        )
        con.commit()
        con.close()
    else:
        with engine.begin() as conn:
            conn.execute(text("ALTER TABLE audit_event DISABLE TRIGGER audit_event_no_change"))
            conn.execute(
                text("UPDATE audit_event SET detail = CAST('{\"i\": 1000}' AS json) WHERE id = :i"),
                {"i": row_id},
            )
            conn.execute(text("ALTER TABLE audit_event ENABLE TRIGGER audit_event_no_change"))


def test_audit_verify_passes_an_intact_trail_and_names_an_edited_row(
    engine: Engine, database_url: str, tmp_path: Path
) -> None:
    _write(engine, 6)
    ok = _cli_verify(database_url, tmp_path)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert "audit trail intact: 6 rows" in ok.stdout
    _tamper_behind_the_apps_back(engine, database_url, 4)
    assert [r.detail["i"] for r in _rows(engine)] == [0, 1, 2, 1000, 4, 5]
    bad = _cli_verify(database_url, tmp_path)
    assert bad.returncode == 1, bad.stdout + bad.stderr
    assert "row 4: content changed" in bad.stdout
    assert "rows up to id 3 verify" in bad.stdout


def test_verify_names_a_missing_row_and_a_broken_link(engine: Engine, database_url: str) -> None:
    _write(engine, 5)
    rows = _rows(engine)
    with OrmSession(engine) as db:
        v = verify(db)
    assert v.broken is None and v.last_id == 5 and v.last_hash == rows[-1].row_hash

    from backend.models.audit_chain import check

    without_3 = [r for r in rows if r.id != 3]
    broken = check(without_3).broken
    assert broken is not None and broken.row_id == 4 and "row missing" in broken.problem
    relinked = check([rows[0], rows[2]]).broken  # row 2 gone, ids re-used would differ anyway
    assert relinked is not None and relinked.row_id == 3
    rows[2].prev_hash = rows[0].row_hash  # a forged link on a contiguous id
    forged = check(rows[:3]).broken
    assert forged is not None and forged.row_id == 3 and "link broken" in forged.problem


WRITER = """
import sys
from sqlalchemy.orm import Session
from backend.core.audit import audit
from backend.core.config import Settings
from backend.core.db import make_engine

engine = make_engine(Settings(DATABASE_URL=sys.argv[1]))
for i in range(int(sys.argv[2])):
    with Session(engine) as db:
        audit(db, user_id=None, action="p", resource_type="patient", resource_id=str(i))
        db.commit()
"""


def test_concurrent_processes_do_not_fork_the_chain(engine: Engine, database_url: str) -> None:
    procs, each = 4, 15
    running = [
        subprocess.Popen([sys.executable, "-c", WRITER, database_url, str(each)])
        for _ in range(procs)
    ]
    assert [p.wait(timeout=120) for p in running] == [0] * procs
    assert [r.id for r in _rows(engine)] == list(range(1, procs * each + 1))
    assert _verify(engine) == (procs * each, None)


# -- anchors: the head kept outside the database ---------------------------------------------


def _cli(database_url: str, cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "DATABASE_URL": database_url}
    return subprocess.run(
        [sys.executable, "-m", "backend.cli", "audit", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=120,
    )


def _as_the_databases_owner(engine: Engine, database_url: str, sql: list[str]) -> None:
    """Statements run with the audit table's triggers out of the way, as someone with the
    database's rights (or its file) would: SQLite's dropped, PostgreSQL's disabled."""
    if engine.dialect.name == "sqlite":
        path = make_url(database_url).database
        assert path
        con = sqlite3.connect(path)
        names = [
            n
            for (n,) in con.execute(
                "SELECT name FROM sqlite_master WHERE type = 'trigger' AND tbl_name = 'audit_event'"
            )
        ]
        for name in names:
            con.execute(f"DROP TRIGGER {name}")
        for stmt in sql:
            con.execute(stmt)
        con.commit()
        con.close()
    else:
        with engine.begin() as conn:
            conn.execute(text("ALTER TABLE audit_event DISABLE TRIGGER USER"))
            for stmt in sql:
                conn.execute(text(stmt))
            conn.execute(text("ALTER TABLE audit_event ENABLE TRIGGER USER"))


def _rewritten_and_recomputed(engine: Engine, row_id: int) -> list[str]:
    """UPDATEs that change row ``row_id``'s detail and recompute its hash and every later row's
    link and hash, so that the chain verifies on its own."""
    from backend.models.audit_chain import _fields

    rows = _rows(engine)
    out, prev = [], rows[row_id - 2].row_hash if row_id > 1 else GENESIS
    for r in rows[row_id - 1 :]:
        if r.id == row_id:
            r.detail = {"i": 1000}
        fields = _fields(r)
        new = row_hash(fields, prev)
        detail = "'{\"i\": 1000}'" if r.id == row_id else None
        sets = f"prev_hash = '{prev}', row_hash = '{new}'"
        if detail:
            cast = detail if engine.dialect.name == "sqlite" else f"CAST({detail} AS json)"
            sets += f", detail = {cast}"
        out.append(f"UPDATE audit_event SET {sets} WHERE id = {r.id}")
        prev = new
    return out


def test_an_anchor_kept_outside_catches_a_rewritten_a_shortened_and_an_emptied_trail(
    engine: Engine, database_url: str, tmp_path: Path
) -> None:
    _write(engine, 6)
    made = _cli(database_url, tmp_path, "anchor")
    assert made.returncode == 0, made.stderr
    anchor = made.stdout.strip()
    rows = _rows(engine)
    assert anchor == f"6:{rows[-1].row_hash}"
    assert "keep this line outside the database" in made.stderr
    # the trail goes on after the anchor: it still passes through it
    _write(engine, 2)
    ok = _cli(database_url, tmp_path, "verify", "--anchor", anchor)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert "intact: 8 rows" in ok.stdout and "reaches the 1 anchor" in ok.stdout

    # row 3 rewritten and the rest recomputed: the chain alone verifies, the anchor does not
    _as_the_databases_owner(engine, database_url, _rewritten_and_recomputed(engine, 3))
    assert _cli(database_url, tmp_path, "verify").returncode == 0
    bad = _cli(database_url, tmp_path, "verify", "--anchor", anchor)
    assert bad.returncode == 1, bad.stdout + bad.stderr
    assert "BROKEN at row 6: rewritten" in bad.stdout

    # the last rows deleted, then the whole table emptied
    _as_the_databases_owner(engine, database_url, ["DELETE FROM audit_event WHERE id >= 5"])
    assert _cli(database_url, tmp_path, "verify").returncode == 0
    cut = _cli(database_url, tmp_path, "verify", "--anchor", anchor)
    assert cut.returncode == 1 and "BROKEN at row 6: rows removed" in cut.stdout, cut.stdout
    _as_the_databases_owner(engine, database_url, ["DELETE FROM audit_event"])
    gone = _cli(database_url, tmp_path, "verify", "--anchor", anchor)
    assert gone.returncode == 1 and "rows removed" in gone.stdout, gone.stdout
    empty = _cli(database_url, tmp_path, "anchor")
    assert empty.returncode == 1 and "empty" in empty.stderr


@pytest.mark.parametrize("text_", ["6", "six:" + "a" * 64, "6:" + "g" * 64, "6:abc", ""])
def test_a_malformed_anchor_is_refused_in_words(text_: str) -> None:
    from backend.models.audit_chain import Anchor

    with pytest.raises(ValueError, match="ID:HASH"):
        Anchor.parse(text_)
    assert str(Anchor.parse("12:" + "A" * 64)) == "12:" + "a" * 64


def test_no_anchor_is_printed_for_a_broken_trail(
    engine: Engine, database_url: str, tmp_path: Path
) -> None:
    _write(engine, 4)
    _tamper_behind_the_apps_back(engine, database_url, 2)
    r = _cli(database_url, tmp_path, "anchor")
    assert r.returncode == 1 and r.stdout == "" and "broken at row 2" in r.stderr
