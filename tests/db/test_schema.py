"""The schema on SQLite and on a real PostgreSQL: migrations, constraints, provenance, audit."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import UTC, datetime

import numpy as np
import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import Engine, inspect, select, text
from sqlalchemy.exc import DBAPIError, IntegrityError
from sqlalchemy.orm import Session as OrmSession

from backend.core.config import Settings
from backend.core.db import make_engine, upgrade_database
from backend.models import (
    AuditEvent,
    Base,
    ClinicalAssessment,
    Patient,
    Session,
    SignalChunk,
    SimProfile,
    Trial,
    TrialEvent,
    User,
)
from backend.sim import signal_codec

TABLES = {
    "user",
    "patient",
    "sim_profile",
    "clinical_assessment",
    "session",
    "trial",
    "trial_event",
    "signal_chunk",
    "audit_event",
}


@pytest.fixture
def engine(database_url: str) -> Iterator[Engine]:
    settings = Settings(DATABASE_URL=database_url)
    upgrade_database(settings)
    eng = make_engine(settings)
    yield eng
    eng.dispose()


def _therapist(db: OrmSession) -> User:
    u = User(email="t@example.org", full_name="T. Therapist", role="therapist", hashed_password="x")
    db.add(u)
    db.flush()
    return u


def _patient(db: OrmSession, therapist: User, mrn: str = "MRN-1") -> Patient:
    p = Patient(
        mrn=mrn,
        display_name="J. D.",
        birth_year=1958,
        sex="male",
        weight_kg=70.0,
        height_cm=164.0,
        affected_side="right",
        diagnosis="ischaemic stroke",
        onset_months=11,
        therapist_id=therapist.id,
    )
    db.add(p)
    db.flush()
    return p


def test_migrations_create_every_table_and_match_the_models(engine: Engine) -> None:
    assert set(inspect(engine).get_table_names()) >= TABLES
    with engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
    assert diff == [], diff


def test_a_session_with_trials_events_and_signals_round_trips(engine: Engine) -> None:
    with OrmSession(engine) as db:
        t = _therapist(db)
        p = _patient(db, t)
        prof = SimProfile(cohort_id="P07", parameters={"strength_nm": 6.0})
        db.add(prof)
        db.flush()
        s = Session(
            patient_id=p.id,
            therapist_id=t.id,
            device="exoskeleton",
            task="table_to_mouth",
            controller="fasf_aan",
            params={"tau0": 3.5},
            trials=10,
            speed="as_fast_as_possible",
            sim_profile_id=prof.id,
            seed=3,
            controller_version="1",
            params_hash="abc123",
            sim_model_version="exo-1",
        )
        db.add(s)
        db.flush()
        tr = Trial(
            session_id=s.id,
            index=1,
            device="exoskeleton",
            kind="evaluation",
            completed=False,
            measures={"index": 1, "kind": "evaluation", "completed": False, "fa": 0.0},
            t_start_s=0.0,
            controller="fasf_aan",
            controller_version="1",
            params_hash="abc123",
            sim_model_version="exo-1",
            seed=3,
        )
        db.add(tr)
        db.flush()
        db.add(TrialEvent(trial_id=tr.id, t=0.0, from_state="Q0", to_state="Q4", eps="eps10"))
        cols = {"t": np.linspace(0, 0.099, 100), "q": np.sin(np.linspace(0, 1, 100))}
        db.add(
            SignalChunk(
                trial_id=tr.id,
                seq=0,
                t_start=0.0,
                t_end=0.099,
                n_samples=100,
                columns="t,q",
                data=signal_codec.encode(cols),
            )
        )
        db.add(
            ClinicalAssessment(
                patient_id=p.id,
                instrument="ARAT",
                score=21.0,
                assessed_at=datetime(2026, 12, 1, tzinfo=UTC),
                assessor_id=t.id,
            )
        )
        db.commit()
        sid = s.id
    with OrmSession(engine) as db:
        s = db.get(Session, sid)
        assert s is not None
        assert (s.params, s.params_hash, s.sim_model_version, s.seed) == (
            {"tau0": 3.5},
            "abc123",
            "exo-1",
            3,
        )
        (trial,) = s.trial_rows
        assert trial.events[0].eps == "eps10"
        assert trial.device == "exoskeleton" and trial.measures["fa"] == 0.0
        chunk = db.scalars(select(SignalChunk).where(SignalChunk.trial_id == trial.id)).one()
        back = signal_codec.decode(chunk.data)
        np.testing.assert_array_equal(back["q"], np.sin(np.linspace(0, 1, 100)))
        assert s.patient.assessments[0].score == 21.0


@pytest.mark.parametrize(
    ("changes", "what"),
    [
        ({"sex": "robot"}, "sex"),
        ({"weight_kg": -1.0}, "weight"),
        ({"birth_year": 1800}, "year"),
        ({"affected_side": "up"}, "side"),
    ],
)
def test_check_constraints(engine: Engine, changes: dict[str, object], what: str) -> None:
    with OrmSession(engine) as db:
        t = _therapist(db)
        p = Patient(
            mrn="M",
            display_name="X",
            birth_year=1960,
            sex="female",
            weight_kg=60,
            height_cm=160,
            affected_side="left",
            therapist_id=t.id,
        )
        for k, v in changes.items():
            setattr(p, k, v)
        db.add(p)
        with pytest.raises(IntegrityError):
            db.flush()


def test_foreign_keys_and_unique_mrn_are_enforced(engine: Engine) -> None:
    with OrmSession(engine) as db:
        db.add(
            Patient(
                mrn="M2",
                display_name="X",
                birth_year=1960,
                sex="female",
                weight_kg=60,
                height_cm=160,
                affected_side="left",
                therapist_id=999,
            )
        )
        with pytest.raises(IntegrityError):
            db.flush()
    with OrmSession(engine) as db:
        t = _therapist(db)
        _patient(db, t, "DUP")
        with pytest.raises(IntegrityError):
            _patient(db, t, "DUP")


def test_audit_is_append_only(engine: Engine) -> None:
    with OrmSession(engine) as db:
        db.add(
            AuditEvent(
                action="read",
                resource_type="patient",
                resource_id="1",
                outcome="ok",
                client_addr="127.0.0.1",
            )
        )
        db.commit()
    with engine.connect() as conn, pytest.raises(DBAPIError, match="append-only"):
        conn.execute(text("UPDATE audit_event SET outcome = 'tampered'"))
    with engine.connect() as conn, pytest.raises(DBAPIError, match="append-only"):
        conn.execute(text("DELETE FROM audit_event"))
    with OrmSession(engine) as db:
        assert db.scalars(select(AuditEvent.outcome)).all() == ["ok"]


def test_signal_codec_refuses_ragged_columns() -> None:
    with pytest.raises(ValueError, match="length"):
        signal_codec.encode({"a": np.zeros(3), "b": np.zeros(4)})
