"""Gather a report's rows from the database (access-checked) for the pure builders of
backend.reports."""

from __future__ import annotations

import statistics
from datetime import UTC, datetime

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session as Db

from backend.models import ClinicalAssessment, Patient, Session, Trial, User
from backend.reports.data import (
    AssessmentRow,
    PatientInfo,
    PatientProgress,
    SessionData,
    SessionInfo,
    TrialRow,
    TrialSignals,
)
from backend.schemas.assessment import MAX_SCORE
from backend.services.patients import get_patient
from backend.services.sessions import get_session, virtual_patient_of
from backend.services.trials import trial_signals, trials_of, trials_of_patient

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
    )


def _trial(t: Trial) -> TrialRow:
    return TrialRow(
        t.id, t.index, t.device, t.kind, t.completed, t.t_start_s, dict(t.measures or {})
    )


def _info(db: Db, s: Session) -> SessionInfo:
    exo = s.device == "exoskeleton"
    limit = float(s.params.get("tau0" if exo else "force_limit_n", 0.0))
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
        torque_unit="N.m" if exo else "N",
    )


def _representative(db: Db, s: Session, trials: list[Trial]) -> TrialSignals | None:
    """The assisted trial whose FA is nearest the session's median FA (the unassisted
    evaluation when nothing was assisted): a typical trial, not the best or the worst."""
    if s.device != "exoskeleton":
        return None
    scored = [t for t in trials if t.fa is not None]
    pool = [t for t in scored if t.kind == "assisted"] or scored
    if not pool:
        return None
    median = statistics.median(t.fa for t in pool if t.fa is not None)
    chosen = min(pool, key=lambda t: (abs((t.fa or 0.0) - median), t.index))
    cols = trial_signals(db, chosen)
    if not cols or "q" not in cols:
        return None
    step = max(1, len(cols["t"]) // PLOT_POINTS)

    def col(name: str) -> list[float]:
        c = cols.get(name)
        return [] if c is None else np.asarray(c[::step], dtype=float).tolist()

    return TrialSignals(
        trial_index=chosen.index,
        t=col("t"),
        angle_rad=col("q"),
        tau_ref=col("tau_ref"),
        tau_applied=col("tau_applied"),
        tau_patient=col("tau_patient"),
        why=(
            f"The {chosen.kind} trial whose FA ({chosen.fa:.2f}) is nearest the median FA "
            f"({median:.2f}) of the {'assisted' if pool is not scored else 'scored'} trials."
        ),
    )


def _mean_fa(trials: list[Trial]) -> float | None:
    fa = [t.fa for t in trials if t.fa is not None]
    return float(np.mean(fa)) if fa else None


def session_data(db: Db, user: User, session_id: int, *, signals: bool = True) -> SessionData:
    s = get_session(db, user, session_id)
    p = get_patient(db, user, s.patient_id)
    trials = trials_of(db, s)
    previous = db.scalars(
        select(Session)
        .where(
            Session.patient_id == p.id,
            Session.task == s.task,
            Session.created_at < s.created_at,
            Session.id != s.id,
        )
        .order_by(Session.created_at.desc(), Session.id.desc())
    ).all()
    prev_fa, prev_id = None, None
    for prev in previous:
        prev_fa = _mean_fa(trials_of(db, prev))
        if prev_fa is not None:
            prev_id = prev.id
            break
    return SessionData(
        patient=_patient(db, p),
        session=_info(db, s),
        trials=[_trial(t) for t in trials],
        representative=_representative(db, s, trials) if signals else None,
        previous_mean_fa=prev_fa,
        previous_session_id=prev_id,
        generated_at=datetime.now(UTC),
    )


def patient_progress(db: Db, user: User, patient_id: int) -> PatientProgress:
    p = get_patient(db, user, patient_id)
    sessions = db.scalars(
        select(Session).where(Session.patient_id == p.id).order_by(Session.created_at, Session.id)
    ).all()
    assessments = db.scalars(
        select(ClinicalAssessment)
        .where(ClinicalAssessment.patient_id == p.id)
        .order_by(ClinicalAssessment.assessed_at)
    ).all()
    info = _patient(db, p)
    by_session: dict[int, list[Trial]] = {}
    for t in trials_of_patient(db, p):
        by_session.setdefault(t.session_id, []).append(t)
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
            )
            for a in assessments
        ],
        generated_at=datetime.now(UTC),
    )
