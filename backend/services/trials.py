"""Trials, their automaton events and their full-rate signals (access follows the patient)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from sqlalchemy import bindparam, select
from sqlalchemy.orm import Session as Db

from backend.devices.registry import device
from backend.models import Actor, Patient, Session, SignalChunk, Trial, TrialEvent
from backend.services.errors import NotFoundError, Refusal
from backend.services.patients import get_patient
from backend.services.sessions import get_session, session_not_found
from backend.sim.signal_codec import decode


def signal_units(device_kind: str) -> dict[str, str]:
    """The unit of each signal a device records (its registry entry's ``SignalSpec``)."""
    return {sig.name: sig.unit for sig in device(device_kind).signals}


def get_trial(db: Db, user: Actor, trial_id: int) -> Trial:
    row = db.get(Trial, trial_id)
    if row is None:
        refusal = Refusal(user.id, "trial", str(trial_id), {"exists": False})
        raise NotFoundError(f"trial {trial_id} not found, or not one of yours", refusal)
    try:
        get_session(db, user, row.session_id)
    except NotFoundError as exc:
        known = exc.refusal.detail if exc.refusal else {}
        detail = {"session_id": row.session_id, **known, "exists": True}
        refusal = Refusal(user.id, "trial", str(trial_id), detail)
        raise NotFoundError(f"trial {trial_id} not found, or not one of yours", refusal) from None
    return row


#: a stored trial's columns, read as a mapping of column names (a row's attributes would not
#: do: ``index`` is a tuple's method): lists and reports read them, and building an ORM object
#: for each cost them more than the query (bench/README.md, "Where a read's CPU goes")
_TRIAL_COLUMNS = tuple(c.key for c in Trial.__table__.columns if c.key != "created_at")
_TRIAL_ROWS = select(*(Trial.__table__.c[k] for k in _TRIAL_COLUMNS))
TrialColumns = Mapping[Any, Any]


def columns_of(t: Trial) -> TrialColumns:
    """A loaded trial's columns, as :func:`trials_of` gives them."""
    return {k: getattr(t, k) for k in (*_TRIAL_COLUMNS, "created_at")}


#: what the reports read of a trial: its columns and when it was stored (the clock's time
#: its first samples came: a FHIR Observation's time, not the simulation's)
_REPORTED_ROWS = _TRIAL_ROWS.add_columns(Trial.created_at)
_OF_SESSION = _REPORTED_ROWS.where(Trial.session_id == bindparam("session_id")).order_by(
    Trial.index
)
_OF_PATIENT = (
    _REPORTED_ROWS.join(Session, Session.id == Trial.session_id)
    .where(Session.patient_id == bindparam("patient_id"))
    .order_by(Session.created_at, Session.id, Trial.index)
)


#: a session's trials, with the session's patient, if the user may see it: the access check
#: and the read in one query (no trial: one row of the patient and empty trial columns)
_VISIBLE_FOR_ADMIN = (
    select(Session.patient_id.label("patient_of_session"), *_TRIAL_ROWS.selected_columns)
    .select_from(Session)
    .outerjoin(Trial, Trial.session_id == Session.id)
    .where(Session.id == bindparam("session_id"))
    .order_by(Trial.index)
)
_VISIBLE_FOR_THERAPIST = _VISIBLE_FOR_ADMIN.join(Patient, Patient.id == Session.patient_id).where(
    Patient.therapist_id == bindparam("user_id")
)


def visible_session_trials(
    db: Db, user: Actor, session_id: int
) -> tuple[int, Sequence[TrialColumns]]:
    """The session's patient and its trials in order, as rows, if the user may see the session
    (else :func:`backend.services.sessions.session_not_found`'s answer), in one query."""
    stmt = _VISIBLE_FOR_ADMIN if user.role == "admin" else _VISIBLE_FOR_THERAPIST
    values = {"session_id": session_id, "user_id": user.id}
    rows = db.connection().execute(stmt, values).mappings().all()
    if not rows:
        raise session_not_found(db, user, session_id)
    trials = [r for r in rows if r["id"] is not None]
    return int(rows[0]["patient_of_session"]), trials


def trials_of(db: Db, session: Session) -> Sequence[TrialColumns]:
    """A session's trials in order, as rows (access already checked by the caller)."""
    return db.connection().execute(_OF_SESSION, {"session_id": session.id}).mappings().all()


def trials_of_patient(db: Db, patient: Patient) -> Sequence[TrialColumns]:
    """Every trial of a patient's sessions in one query, as rows: oldest session first, then
    by index (access already checked by the caller)."""
    return db.connection().execute(_OF_PATIENT, {"patient_id": patient.id}).mappings().all()


def patient_trials(db: Db, user: Actor, patient_id: int) -> Sequence[TrialColumns]:
    return trials_of_patient(db, get_patient(db, user, patient_id))


def trial_events(db: Db, trial: Trial) -> list[TrialEvent]:
    return list(
        db.scalars(
            select(TrialEvent)
            .where(TrialEvent.trial_id == trial.id)
            .order_by(TrialEvent.t, TrialEvent.id)
        )
    )


def trial_signals(db: Db, trial: Trial) -> dict[str, NDArray[np.float64]]:
    """The trial's chunks in sequence order, joined column by column."""
    chunks = db.scalars(
        select(SignalChunk).where(SignalChunk.trial_id == trial.id).order_by(SignalChunk.seq)
    ).all()
    parts = [decode(c.data) for c in chunks]
    if not parts:
        return {}
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
