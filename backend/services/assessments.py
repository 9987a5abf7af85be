"""Therapist-entered clinical assessments (ARAT, WMFT): entered, corrected, voided.

Nothing entered is changed or deleted. A correction is a new entry that names the one it
replaces (``replaces_id``); the replaced entry keeps its values and is marked superseded, with
who and when. A voided entry keeps its values and says who voided it, when and why. The current
entries (neither superseded nor voided) are what the progress, the severity and the reports
use; the patient page shows every entry with its state. The routes audit each change with the
old and new values."""

from __future__ import annotations

from datetime import UTC, datetime, time

from sqlalchemy import select
from sqlalchemy.orm import Session as Db

from backend.core.db import AnySelect
from backend.models import Actor, ClinicalAssessment, utcnow
from backend.schemas.assessment import (
    MAX_SCORE,
    AssessmentCorrection,
    AssessmentCreate,
    AssessmentPublic,
    AssessmentStatus,
)
from backend.services.errors import ConflictError, NotFoundError, Refusal
from backend.services.patients import get_patient, get_writable_patient


class InvalidAssessmentError(ValueError):
    """The entry cannot be stored as asked (its message says why)."""


def in_force(stmt: AnySelect) -> AnySelect:
    """Only the entries in force: neither replaced by a correction nor voided."""
    return stmt.where(ClinicalAssessment.in_force())


def public(a: ClinicalAssessment) -> AssessmentPublic:
    when = a.assessed_at if a.assessed_at.tzinfo else a.assessed_at.replace(tzinfo=UTC)
    status: AssessmentStatus = (
        "voided" if a.voided_at else "corrected" if a.superseded_at else "current"
    )
    return AssessmentPublic(
        id=a.id,
        patient_id=a.patient_id,
        instrument=a.instrument,
        score=a.score,
        max_score=MAX_SCORE[a.instrument],
        assessed_at=a.assessed_at,
        assessed_on=when.astimezone(UTC).date(),
        assessor_id=a.assessor_id,
        notes=a.notes,
        status=status,
        replaces_id=a.replaces_id,
        superseded_at=a.superseded_at,
        superseded_by_id=a.superseded_by_id,
        voided_at=a.voided_at,
        voided_by_id=a.voided_by_id,
        void_reason=a.void_reason,
    )


def list_assessments(db: Db, user: Actor, patient_id: int) -> list[ClinicalAssessment]:
    p = get_patient(db, user, patient_id)
    return list(
        db.scalars(
            select(ClinicalAssessment)
            .where(ClinicalAssessment.patient_id == p.id)
            .order_by(ClinicalAssessment.assessed_at, ClinicalAssessment.id)
        )
    )


def create_assessment(
    db: Db, user: Actor, patient_id: int, body: AssessmentCreate
) -> ClinicalAssessment:
    p = get_writable_patient(db, user, patient_id)
    a = ClinicalAssessment(
        patient_id=p.id,
        instrument=body.instrument,
        score=body.score,
        assessed_at=body.when,
        assessor_id=user.id,
        notes=body.notes,
    )
    db.add(a)
    db.flush()
    return a


def get_assessment(db: Db, user: Actor, assessment_id: int, *, write: bool) -> ClinicalAssessment:
    """The entry, if the user may see (and with ``write``, change) its patient's record; an
    entry of another therapist's patient answers like a missing one."""
    a = db.get(ClinicalAssessment, assessment_id)
    refusal = Refusal(user.id, "clinical_assessment", str(assessment_id), {"exists": a is not None})
    if a is None:
        raise NotFoundError(f"assessment {assessment_id} not found, or not one of yours", refusal)
    try:
        (get_writable_patient if write else get_patient)(db, user, a.patient_id)
    except NotFoundError:
        raise NotFoundError(
            f"assessment {assessment_id} not found, or not one of yours", refusal
        ) from None
    return a


def _in_force(a: ClinicalAssessment) -> None:
    if a.voided_at is not None:
        raise ConflictError(f"assessment {a.id} was voided: it cannot be changed")
    if a.superseded_at is not None:
        raise ConflictError(
            f"assessment {a.id} was corrected already: correct its current entry instead"
        )


def correct_assessment(
    db: Db, user: Actor, assessment_id: int, body: AssessmentCorrection
) -> tuple[ClinicalAssessment, ClinicalAssessment]:
    """The new entry and the one it replaces (kept, marked superseded)."""
    old = get_assessment(db, user, assessment_id, write=True)
    _in_force(old)
    top = MAX_SCORE[old.instrument]
    if body.score > top:
        raise InvalidAssessmentError(f"an {old.instrument} score is from 0 to {top:g} points")
    when = (
        datetime.combine(body.assessed_on, time(0, 0), tzinfo=UTC)
        if body.assessed_on is not None
        else old.assessed_at
    )
    new = ClinicalAssessment(
        patient_id=old.patient_id,
        instrument=old.instrument,
        score=body.score,
        assessed_at=when,
        assessor_id=user.id,
        notes=old.notes if body.notes is None else body.notes,
        replaces_id=old.id,
    )
    old.superseded_at = utcnow()
    old.superseded_by_id = user.id
    db.add(new)
    db.flush()
    return new, old


def void_assessment(db: Db, user: Actor, assessment_id: int, reason: str) -> ClinicalAssessment:
    a = get_assessment(db, user, assessment_id, write=True)
    _in_force(a)
    a.voided_at = utcnow()
    a.voided_by_id = user.id
    a.void_reason = reason
    db.flush()
    return a
