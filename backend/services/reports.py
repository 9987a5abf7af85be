"""Gather a report's rows from the database (access-checked) for the pure builders of
backend.reports."""

from __future__ import annotations

import statistics
from datetime import UTC, datetime

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session as Db

from backend.models import Actor, ClinicalAssessment, Patient, Session, Trial, User
from backend.reports.data import (
    AssessmentRow,
    ChangeRow,
    PatientInfo,
    PatientProgress,
    SessionData,
    SessionInfo,
    TrialRow,
    TrialSignals,
    cell,
    is_scale,
)
from backend.reports.profiles import report_of
from backend.reports.summary import headline_mean
from backend.schemas.assessment import MAX_SCORE
from backend.services.assessments import in_force
from backend.services.patients import get_patient
from backend.services.sessions import get_session, highest_limit, list_changes, virtual_patient_of
from backend.services.trials import (
    TrialColumns,
    signal_units,
    trial_signals,
    trials_of,
    trials_of_patient,
)
from backend.vocabulary.kinds import SessionStatus

PLOT_POINTS = 3000  # the representative trial's signals are decimated to about this many


def _name(db: Db, user_id: int) -> str:
    u = db.get(User, user_id)
    return (u.full_name or u.email) if u else f"user {user_id}"


def _patient(db: Db, p: Patient) -> PatientInfo:
    return PatientInfo(
        id=p.id,
        mrn=p.mrn,
        display_name=p.display_name,
        birth_year=p.birth_year,
        sex=p.sex,
        weight_kg=p.weight_kg,
        height_cm=p.height_cm,
        affected_side=p.affected_side,
        diagnosis=p.diagnosis or "",
        onset_months=p.onset_months or 0,
        therapist=_name(db, p.therapist_id),
        recorded_at=p.updated_at or p.created_at,
    )


def _trial(t: TrialColumns) -> TrialRow:
    return TrialRow(
        t["id"],
        t["index"],
        t["device"],
        t["kind"],
        t["completed"],
        t["t_start_s"],
        dict(t["measures"] or {}),
        t.get("created_at"),
    )


def _info(db: Db, s: Session) -> SessionInfo:
    limit, unit = highest_limit(db, s)
    return SessionInfo(
        id=s.id,
        device=s.device,
        device_model_version=s.sim_model_version,
        task=s.task,
        controller=s.controller,
        controller_version=s.controller_version,
        params=dict(s.params),
        params_hash=s.params_hash,
        trials_planned=s.trials,
        status=s.status,
        status_reason=s.status_reason,
        sim_profile=virtual_patient_of(db, s),
        seed=s.seed,
        therapist=_name(db, s.therapist_id),
        created_at=s.created_at,
        started_at=s.started_at,
        ended_at=s.ended_at,
        torque_limit=limit,
        torque_unit=unit,
    )


def _representative(db: Db, s: Session, trials: list[TrialRow]) -> TrialSignals | None:
    """The assisted trial (or lap) whose headline measure (FA, the distance from the path) is
    nearest the session's median (any scored one when nothing was assisted): a typical trial,
    not the best or the worst. None when the device's report has no trial plot."""
    r = report_of(s.device)
    c = r.headline
    if c is None or r.trial_plot is None:
        return None
    scored = [(t, v) for t in trials if (v := t.number(c.name)) is not None]
    pool = [(t, v) for t, v in scored if t.kind == "assisted"] or scored
    if not pool:
        return None
    median = statistics.median(v for _, v in pool)
    chosen, value = min(pool, key=lambda tv: (abs(tv[1] - median), tv[0].index))
    row = db.get(Trial, chosen.id)
    cols = trial_signals(db, row) if row is not None else {}
    if not cols or any(n not in cols for n in r.profile.signals):
        return None
    step = max(1, len(cols["t"]) // PLOT_POINTS)
    units = signal_units(s.device)
    which = "assisted" if pool is not scored else "scored"
    return TrialSignals(
        trial_index=chosen.index,
        kind=chosen.kind,
        columns={n: np.asarray(cols[n][::step], dtype=float).tolist() for n in r.profile.signals},
        units={n: units.get(n, "") for n in r.profile.signals},
        why=(
            f"The {chosen.kind} {r.noun} whose {c.label.lower()} ({cell(value, c.fmt)}"
            f"{'' if is_scale(c.unit) or not c.unit else ' ' + c.unit}) is nearest the median "
            f"({cell(median, c.fmt)}) of the {which} {r.noun}s."
        ),
    )


def session_data(db: Db, user: Actor, session_id: int, *, signals: bool = True) -> SessionData:
    s = get_session(db, user, session_id)
    p = get_patient(db, user, s.patient_id)
    trials = [_trial(t) for t in trials_of(db, s)]
    headline = report_of(s.device).headline
    previous = db.scalars(
        select(Session)
        .where(
            Session.patient_id == p.id,
            Session.task == s.task,
            # a session that ended early has a different mix of trials: not a fair baseline
            Session.status == SessionStatus.COMPLETED,
            Session.created_at < s.created_at,
            Session.id != s.id,
        )
        .order_by(Session.created_at.desc(), Session.id.desc())
    ).all()
    prev_mean, prev_id = None, None
    for prev in previous:
        prev_mean = headline_mean([_trial(t) for t in trials_of(db, prev)], headline)
        if prev_mean is not None:
            prev_id = prev.id
            break
    return SessionData(
        patient=_patient(db, p),
        session=_info(db, s),
        trials=trials,
        representative=_representative(db, s, trials) if signals else None,
        previous_mean=prev_mean,
        previous_session_id=prev_id,
        generated_at=datetime.now(UTC),
        changes=[
            ChangeRow(c.label, c.words, c.requested_by, c.requested_at, c.from_trial, c.status)
            for c in list_changes(db, s)
        ],
    )


def patient_progress(db: Db, user: Actor, patient_id: int) -> PatientProgress:
    p = get_patient(db, user, patient_id)
    sessions = db.scalars(
        select(Session).where(Session.patient_id == p.id).order_by(Session.created_at, Session.id)
    ).all()
    assessments = db.scalars(
        in_force(select(ClinicalAssessment))
        .where(ClinicalAssessment.patient_id == p.id)
        .order_by(ClinicalAssessment.assessed_at)
    ).all()
    info = _patient(db, p)
    by_session: dict[int, list[TrialColumns]] = {}
    for t in trials_of_patient(db, p):
        by_session.setdefault(t["session_id"], []).append(t)
    data = [
        SessionData(
            patient=info,
            session=_info(db, s),
            trials=[_trial(t) for t in by_session.get(s.id, [])],
            generated_at=None,
        )
        for s in sessions
    ]
    return PatientProgress(
        patient=info,
        sessions=data,
        assessments=[
            AssessmentRow(
                instrument=a.instrument,
                score=a.score,
                max_score=MAX_SCORE[a.instrument],
                assessed_at=a.assessed_at,
                notes=a.notes or "",
                id=a.id,
                corrects=a.replaces_id is not None,
            )
            for a in assessments
        ],
        generated_at=datetime.now(UTC),
    )
