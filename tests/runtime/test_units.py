"""Device units and sessions held by advisory locks on PostgreSQL (two instances on one
database), and what happens when an instance's lock connection is lost."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import Engine, create_engine, text

from backend.runtime.pacing import Pacer, SharedEstop
from backend.runtime.units import UnitLocks
from backend.sim.loop import StopFlag
from tests.databases import fresh_database


@pytest.fixture
def engine(tmp_path: Path) -> Iterator[Engine]:
    with fresh_database("postgresql", tmp_path) as url:
        eng = create_engine(url)
        yield eng
        eng.dispose()


def _kill_lock_connections(engine: Engine) -> int:
    with engine.connect() as conn:
        n = conn.scalar(
            text(
                "SELECT count(pg_terminate_backend(pid)) FROM pg_locks "
                "WHERE locktype = 'advisory' AND pid <> pg_backend_pid()"
            )
        )
        conn.commit()
        return int(n or 0)


def test_two_instances_never_hold_one_unit(engine: Engine) -> None:
    a, b = UnitLocks(1, engine), UnitLocks(1, engine)
    assert a.shared and b.shared
    assert a.claim_session(1) and a.acquire("exoskeleton", 1) == 1
    assert b.acquire("exoskeleton", 2) is None  # the one exoskeleton is a's
    assert b.acquire("end_effector", 2) == 1  # another kind has its own units
    assert not b.claim_session(1) and b.held_elsewhere(1) and not a.held_elsewhere(1)
    a.release("exoskeleton", 1)
    a.release_session(1)
    assert b.acquire("exoskeleton", 3) == 1 and not b.held_elsewhere(1)
    a.close()
    b.close()


def test_a_lost_lock_connection_takes_its_locks_again_or_says_which_are_lost(
    engine: Engine,
) -> None:
    a = UnitLocks(1, engine)
    assert a.claim_session(7) and a.acquire("exoskeleton", 7) == 1
    assert _kill_lock_connections(engine) >= 1  # e.g. an idle timeout or a failover
    assert a.check() == set()  # nobody took them meanwhile: held again
    other = UnitLocks(1, engine)
    assert other.acquire("exoskeleton", 8) is None and other.held_elsewhere(7)
    _kill_lock_connections(engine)
    assert other.acquire("exoskeleton", 8) == 1  # another instance took the unit meanwhile
    assert a.check() == {7}  # so session 7 must stop: it no longer holds its unit
    a.close()
    other.close()


def test_nothing_holds_a_loop_once_the_e_stop_is_seen() -> None:
    """A pause or a protective hold that comes after the e-stop does not hold the loop: the
    e-stop's zero-assistance tick and the end follow."""
    flag, word = StopFlag(), SharedEstop()
    pacer = Pacer(1.0, flag, word)
    pacer(0.0)
    word.press("therapist")
    pacer(0.001)  # the loop's pacing hook sees the word
    assert flag.kind == "estop" and flag.who == "therapist"
    pacer.pause()  # e.g. a protective stop's hold on the same tick
    done = threading.Event()
    threading.Thread(target=lambda: (pacer.hold(), done.set()), daemon=True).start()
    assert done.wait(1.0), "the hold did not return after the e-stop"
    flag.protective("another thread asks for a protective stop")
    pacer(0.002)
    assert flag.kind == "estop"  # the word puts the e-stop back
    assert pacer.estop_zeroed_at is not None


@pytest.mark.timing
def test_a_slow_speed_reads_the_e_stop_between_slices_of_its_sleep() -> None:
    flag, word = StopFlag(), SharedEstop()
    pacer = Pacer(0.1, flag, word)  # a 5 ms window lasts 50 ms of wall time
    pacer(0.0)
    threading.Timer(0.01, word.press, args=("therapist",)).start()
    t0 = time.monotonic()
    pacer(0.005)
    assert time.monotonic() - t0 < 0.03 and flag.kind == "estop"
