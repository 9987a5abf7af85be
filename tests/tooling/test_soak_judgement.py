"""The soak's judgement of open files (bench/soak.py), on samples made up here: a pool's
connections stepping up to a plateau within its size pass, open files of any other kind that
grow fail, and so do more database connections than the pools keep. And the kinds are read for
real from this process's /proc."""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path

from bench.soak import DATABASE, POOLED_CONNECTIONS, Result, Sample, _judge_files, fd_kinds


def _samples(db: list[int], pipes: list[int]) -> list[Sample]:
    out = []
    for i, (d, p) in enumerate(zip(db, pipes, strict=True)):
        kinds = {DATABASE: d, "database wal": d, "pipe": p, "socket": 20}
        out.append(Sample(float(i), 100.0, 0.0, sum(kinds.values()), 50, kinds))
    return out


def test_database_connections_stepping_up_to_their_plateau_are_not_a_leak() -> None:
    r = Result(minutes=3, database="sqlite")
    # 12 connections, then 16 once more requests needed one at once (seen in a soak)
    _judge_files(_samples([12] * 20 + [16] * 60, [20] * 80), 0.0, r)
    assert r.problems == []
    assert r.fds_first_last == (64.0, 72.0)
    assert r.fd_kinds_first_last[DATABASE] == (12.0, 16.0)


def test_open_files_of_another_kind_that_grow_are_a_leak() -> None:
    r = Result(minutes=3, database="sqlite")
    _judge_files(_samples([12] * 80, [20 + i // 8 for i in range(80)]), 0.0, r)
    assert any("open files (the database's apart) grew" in p for p in r.problems), r.problems


def test_more_database_connections_than_the_pools_keep_are_a_leak() -> None:
    r = Result(minutes=3, database="sqlite")
    n = POOLED_CONNECTIONS
    _judge_files(_samples([n - 4] * 20 + [n + 3] * 60, [20] * 80), 0.0, r)
    assert any("database connections" in p for p in r.problems), r.problems


def test_the_kinds_of_this_processs_open_files(tmp_path: Path) -> None:
    before = fd_kinds(os.getpid())
    conn = sqlite3.connect(tmp_path / "x.db")
    conn.execute("PRAGMA journal_mode=WAL")
    conn.execute("CREATE TABLE t (x)")
    r, w = os.pipe()
    try:
        after = fd_kinds(os.getpid())
        assert after.get(DATABASE, 0) == before.get(DATABASE, 0) + 1
        assert after.get("database wal", 0) == before.get("database wal", 0) + 1
        assert after.get("pipe", 0) == before.get("pipe", 0) + 2
    finally:
        os.close(r)
        os.close(w)
        conn.close()
