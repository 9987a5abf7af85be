"""The session runtime on the real simulator and both databases."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sqlalchemy import Engine, func, select
from sqlalchemy.orm import Session as OrmSession
from sqlalchemy.orm import sessionmaker

from backend.core.config import Settings
from backend.core.db import make_engine, upgrade_database
from backend.devices.play import params_hash
from backend.models import (
    Patient,
    Session,
    SignalChunk,
    SimProfile,
    Trial,
    TrialEvent,
    User,
)
from backend.runtime import process_run
from backend.runtime.manager import (
    RUNTIMES,
    Pacer,
    Runtime,
    SessionManager,
    SessionStateError,
    speed_factor,
)
from backend.sim import signal_codec


@pytest.fixture(params=RUNTIMES)
def runtime(request: pytest.FixtureRequest) -> str:
    """Each runtime test runs on both runtimes: a device worker process, and a thread."""
    return str(request.param)


@pytest.fixture
def manager(
    factory: sessionmaker[OrmSession], runtime: Runtime, tmp_path: Path
) -> Callable[..., SessionManager]:
    """Builds a manager of the test's runtime (its workers spool under tmp_path)."""

    def make(**kw: Any) -> SessionManager:
        return SessionManager(factory, runtime=runtime, spool_dir=tmp_path / "spool", **kw)

    return make


@pytest.fixture
def factory(database_url: str) -> Iterator[sessionmaker[OrmSession]]:
    settings = Settings(DATABASE_URL=database_url)
    upgrade_database(settings)
    eng: Engine = make_engine(settings)
    yield sessionmaker(eng, expire_on_commit=False)
    eng.dispose()


def configure(
    factory: sessionmaker[OrmSession],
    *,
    cohort: str = "P01",
    trials: int = 2,
    speed: str = "as_fast_as_possible",
    task: str = "table_to_mouth",
    device: str = "exoskeleton",
    controller: str = "fasf_aan",
    mrn: str = "M1",
) -> int:
    with factory() as db:
        user = db.scalar(select(User)) or User(
            email="t@x.org", full_name="T", role="therapist", hashed_password="x"
        )
        db.add(user)
        db.flush()
        prof = db.scalar(select(SimProfile).where(SimProfile.cohort_id == cohort))
        if prof is None:
            prof = SimProfile(cohort_id=cohort, parameters={})
            db.add(prof)
        pat = Patient(
            mrn=mrn,
            display_name="X",
            birth_year=1960,
            sex="female",
            weight_kg=70,
            height_cm=165,
            affected_side="right",
            therapist_id=user.id,
        )
        db.add(pat)
        db.flush()
        params: dict[str, object] = {}
        s = Session(
            patient_id=pat.id,
            therapist_id=user.id,
            device=device,
            task=task,
            controller=controller,
            params=params,
            trials=trials,
            speed=speed,
            sim_profile_id=prof.id,
            seed=1,
            controller_version="1",
            params_hash=params_hash(params),
            sim_model_version="exo-1",
        )
        db.add(s)
        db.commit()
        return s.id


def status(factory: sessionmaker[OrmSession], sid: int) -> tuple[str, str | None]:
    with factory() as db:
        row = db.get(Session, sid)
        assert row is not None
        return row.status, row.status_reason


def test_as_fast_as_possible_session_stores_trials_events_and_signals(
    factory: sessionmaker[OrmSession], manager: Callable[..., SessionManager]
) -> None:
    sid = configure(factory)
    mgr = manager()
    mgr.start(sid)
    mgr.wait(sid, timeout=120)
    assert status(factory, sid)[0] == "completed"
    with factory() as db:
        trials = db.scalars(
            select(Trial).where(Trial.session_id == sid).order_by(Trial.index)
        ).all()
        assert [t.index for t in trials] == [1, 2]
        assert trials[0].kind == "evaluation" and trials[1].kind == "assisted"
        assert all(t.measures["fa"] is not None and t.completed for t in trials)
        assert all(t.device == "exoskeleton" for t in trials)
        assert trials[1].measures["tau_aan_nm"] is not None
        assert trials[0].params_hash == params_hash({}) and trials[0].sim_model_version == "exo-1"
        n_events = db.scalar(
            select(func.count()).select_from(TrialEvent).where(TrialEvent.trial_id == trials[0].id)
        )
        assert n_events and n_events >= 3
        chunks = db.scalars(
            select(SignalChunk)
            .where(SignalChunk.trial_id == trials[0].id)
            .order_by(SignalChunk.seq)
        ).all()
        assert [c.seq for c in chunks] == list(range(len(chunks)))
        t = np.concatenate([signal_codec.decode(c.data)["t"] for c in chunks])
        assert np.all(np.diff(t) > 0)  # in order, no gaps or repeats
        # a trial's chunks cover the trial and the rest after it, until the next one starts
        assert t[0] == pytest.approx(trials[0].t_start_s, abs=0.002)
        span = t[-1] - t[0]
        ct = trials[0].measures["completion_time_s"]
        assert ct <= span + 0.002 <= ct + 3.2
    with pytest.raises(SessionStateError, match="configured"):
        mgr.start(sid)


def test_estop_mid_trial_ends_e_stopped_with_data_kept(
    factory: sessionmaker[OrmSession], manager: Callable[..., SessionManager]
) -> None:
    sid = configure(factory, cohort="P05", speed="20")
    mgr = manager()
    run = mgr.start(sid)
    # the evaluation trial under way for 8 simulated seconds (a busy host takes longer: the
    # condition is waited for, not a time guessed)
    until(lambda: run.live.t_s >= 8.0, "8 s of the evaluation trial")
    assert run.live.state.startswith("Q")
    mgr.estop(sid, "therapist")
    mgr.wait(sid, timeout=60)
    st, reason = status(factory, sid)
    assert st == "e_stopped" and "therapist" in (reason or "")
    with factory() as db:
        n = db.scalar(select(func.count()).select_from(SignalChunk))
        assert n and n > 50  # the chunks up to the stop are there


def test_pause_holds_simulated_time_and_resume_continues(
    factory: sessionmaker[OrmSession], manager: Callable[..., SessionManager]
) -> None:
    sid = configure(factory, cohort="P05", speed="10")
    mgr = manager()
    run = mgr.start(sid)
    until(lambda: run.live.t_s >= 3.0, "3 s of the first trial")
    mgr.pause(sid)
    assert status(factory, sid)[0] == "paused"
    time.sleep(0.3)
    with factory() as db:
        before = db.scalar(select(func.count()).select_from(SignalChunk))
    time.sleep(0.6)
    with factory() as db:
        after = db.scalar(select(func.count()).select_from(SignalChunk))
    assert after == before  # nothing produced while paused
    with pytest.raises(SessionStateError, match="paused already"):
        mgr.pause(sid)
    mgr.resume(sid)
    time.sleep(0.4)
    mgr.stop(sid)
    mgr.wait(sid, timeout=60)
    assert status(factory, sid)[0] == "stopped"
    assert run.live.status == "stopped"


def until(condition: Callable[[], bool], what: str, timeout: float = 60.0) -> None:
    """Wait for ``condition`` (polled every 20 ms), failing with ``what`` after ``timeout``."""
    end = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < end, f"not within {timeout:g} s: {what}"
        time.sleep(0.02)


def wait_status(
    factory: sessionmaker[OrmSession], sid: int, want: str, timeout: float = 60.0
) -> str:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        st, reason = status(factory, sid)
        if st == want:
            return reason or ""
        time.sleep(0.05)
    raise AssertionError(f"session {sid} is {status(factory, sid)}, not {want}")


def test_a_full_queue_is_a_protective_stop_that_pauses(
    factory: sessionmaker[OrmSession],
    manager: Callable[..., SessionManager],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # in real time the loop keeps the clock and never waits for its writer (faster than real
    # time it may wait: test_the_fastest_speed_factor_runs_to_its_end in tests/api)
    from backend.runtime import writer

    store_chunk = writer.store_chunk

    def slow_store_chunk(*args: Any, **kw: Any) -> Any:
        time.sleep(0.5)  # a database that takes half a second a chunk
        return store_chunk(*args, **kw)

    monkeypatch.setattr(writer, "store_chunk", slow_store_chunk)
    sid = configure(factory, cohort="P05", speed="realtime")
    mgr = manager(queue_size=1)  # a writer that cannot keep up
    run = mgr.start(sid)
    reason = wait_status(factory, sid, "paused")
    assert "protective stop" in reason and "queue full" in reason
    assert run.live.status == "paused" and run.alive  # held, not ended
    mgr.stop(sid)
    mgr.wait(sid, timeout=120)
    st, reason2 = status(factory, sid)
    assert st == "stopped" and "protective stop" in (reason2 or "")


def test_resume_after_a_protective_stop_continues_the_protocol(
    factory: sessionmaker[OrmSession], manager: Callable[..., SessionManager]
) -> None:
    sid = configure(factory, cohort="P01", speed="10")
    mgr = manager()
    run = mgr.start(sid)
    time.sleep(0.5)
    run.protective("injected: torque sensor fault")
    reason = wait_status(factory, sid, "paused")
    assert "injected: torque sensor fault" in reason
    t_held = run.live.t_s
    time.sleep(0.5)
    assert run.live.t_s == t_held  # the device holds: simulated time stands still
    with pytest.raises(SessionStateError, match="paused already"):
        mgr.pause(sid)
    mgr.resume(sid)
    wait_status(factory, sid, "running")
    mgr.wait(sid, timeout=120)
    assert status(factory, sid)[0] == "completed"
    with factory() as db:
        fas = [
            t.measures.get("fa") for t in db.scalars(select(Trial).where(Trial.session_id == sid))
        ]
    assert len(fas) == 2 and all(f is not None for f in fas)


def test_estop_during_a_protective_hold_ends_e_stopped(
    factory: sessionmaker[OrmSession], manager: Callable[..., SessionManager]
) -> None:
    sid = configure(factory, cohort="P01", speed="10")
    mgr = manager()
    run = mgr.start(sid)
    time.sleep(0.3)
    run.protective("injected")
    wait_status(factory, sid, "paused")
    mgr.estop(sid, "therapist")
    mgr.wait(sid, timeout=60)
    st, reason = status(factory, sid)
    assert st == "e_stopped" and "therapist" in (reason or "")


def test_recover_marks_running_sessions_interrupted(factory: sessionmaker[OrmSession]) -> None:
    sid = configure(factory)
    with factory() as db:
        row = db.get(Session, sid)
        assert row is not None
        row.status = "running"
        db.commit()
    assert SessionManager(factory).recover() == 1
    assert status(factory, sid)[0] == "interrupted"


@pytest.mark.timing
def test_speed_and_pacer() -> None:
    assert speed_factor("realtime") == 1.0
    assert speed_factor("as_fast_as_possible") is None
    assert speed_factor("2.5") == 2.5
    with pytest.raises(ValueError, match="speed"):
        speed_factor("fast")
    with pytest.raises(ValueError, match="factor"):
        speed_factor("0")
    p = Pacer(50.0)
    start = time.monotonic()
    for k in range(1001):
        p(k * 1e-3)  # 1 s of simulated time at 50x: ~20 ms of wall time
    assert 0.015 < time.monotonic() - start < 0.5


def test_as_fast_as_possible_waits_for_a_slow_writer_instead_of_stopping(
    factory: sessionmaker[OrmSession], manager: Callable[..., SessionManager]
) -> None:
    sid = configure(factory, cohort="P01", trials=2)
    mgr = manager(queue_size=4)  # the loop outruns the writer many times over
    run = mgr.start(sid)
    mgr.wait(sid, timeout=120)
    assert status(factory, sid) == ("completed", None)
    assert run.misses == 0


def _stopped_before_its_first_word(
    factory: sessionmaker[OrmSession], mgr: SessionManager
) -> tuple[int, Any]:
    """A process-runtime session whose worker was stopped (SIGSTOP) before it said a word: as a
    worker the machine is slow to start. Tried again if the worker spoke first (a race)."""
    for attempt in range(5):
        sid = configure(factory, trials=1, mrn=f"S{attempt}")
        run = mgr.start(sid)
        os.kill(run.pid, signal.SIGSTOP)
        time.sleep(0.05)  # a word sent just before the stop is received by now
        if run.start_s is None:
            return sid, run
        os.kill(run.pid, signal.SIGCONT)
        mgr.wait(sid, timeout=120)
    pytest.fail("the worker spoke before it could be stopped, five times")


def test_a_worker_slow_to_start_is_not_taken_for_a_hung_one(
    factory: sessionmaker[OrmSession], tmp_path: Path
) -> None:
    """Its silence watchdog (400 ms for a stopped worker) starts at the worker's first word; before
    it, the worker has WORKER_START_TIMEOUT_S to start (no assistance is given meanwhile)."""
    mgr = SessionManager(factory, runtime="process", spool_dir=tmp_path / "spool")
    sid, run = _stopped_before_its_first_word(factory, mgr)
    time.sleep(1.5)  # well past the watchdog of a worker that had spoken
    assert status(factory, sid)[0] == "running"
    os.kill(run.pid, signal.SIGCONT)
    mgr.wait(sid, timeout=120)
    assert status(factory, sid) == ("completed", None)
    assert run.start_s is not None and run.start_s >= 1.5


def test_a_worker_that_never_starts_fails_its_session_in_words(
    factory: sessionmaker[OrmSession], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(process_run, "WORKER_START_TIMEOUT_S", 1.0)
    mgr = SessionManager(factory, runtime="process", spool_dir=tmp_path / "spool")
    sid, run = _stopped_before_its_first_word(factory, mgr)
    t0 = time.monotonic()
    mgr.wait(sid, timeout=30)
    assert time.monotonic() - t0 < 5.0
    assert status(factory, sid) == (
        "failed",
        "the device worker did not start within 1 s and was ended",
    )
    assert run.exitcode == -signal.SIGKILL
    nxt = configure(factory, trials=1, mrn="NEXT")  # the unit is free again
    mgr.start(nxt)
    mgr.wait(nxt, timeout=120)
    assert status(factory, nxt) == ("completed", None)


# alone, after the parallel pass: with another worker's tests on the same 2 cores, this test's
# own process (the service side, beating the heartbeat) was once starved past the worker's
# 250 ms watchdog, which then held the arm and spooled, as it must (CI, 2026-12-18)
@pytest.mark.timing
def test_a_setting_change_reaches_the_loop_in_either_runtime(
    factory: sessionmaker[OrmSession], manager: Callable[..., SessionManager]
) -> None:
    """The maximum assistance asked for before the first trial: the thread's settings box or
    the worker's pipe, the loop takes it at rest, the writer stores what it did."""
    from backend.models import SessionChange

    sid = configure(factory, cohort="P12", trials=2)
    with factory() as db:
        user = db.scalar(select(User))
        assert user is not None
        change = SessionChange(session_id=sid, name="tau0", new_value=2.0, requested_by_id=user.id)
        db.add(change)
        db.commit()
        cid = change.id
    mgr = manager()
    mgr.start(sid)
    mgr.change_setting(sid, cid, "tau0", 2.0)
    mgr.wait(sid, timeout=120)
    assert status(factory, sid)[0] == "completed"
    with factory() as db:
        row = db.get(SessionChange, cid)
        assert row is not None and row.status == "applied", (row.status, row.reason)
        assert row.old_value == 3.5 and row.from_trial in (1, 2)
        trials = db.scalars(
            select(Trial).where(Trial.session_id == sid).order_by(Trial.index)
        ).all()
    fa1 = trials[0].measures["fa"]
    assert trials[1].measures["tau_aan_nm"] == pytest.approx(2.0 * (1 - fa1 / 4))
