"""Clinical assessments (ARAT, WMFT): listed with their state, entered, corrected, voided.

A correction or a void never changes what was entered: the original is kept and marked, and
the audit trail holds who did it, when, why, and the values before and after."""

from __future__ import annotations

from fastapi import HTTPException, Request, status

from backend.api.deps import CurrentUser, SessionDep, record
from backend.api.params import AssessmentId, PatientId
from backend.api.routing import api_router
from backend.schemas.assessment import (
    AssessmentCorrection,
    AssessmentCreate,
    AssessmentPublic,
    AssessmentVoid,
)
from backend.services import assessments as svc

router = api_router(tags=["assessments"])


@router.get("/patients/{patient_id}/assessments", response_model=list[AssessmentPublic])
def read_assessments(
    request: Request, db: SessionDep, user: CurrentUser, patient_id: PatientId
) -> list[AssessmentPublic]:
    """Every entry of the patient, oldest first, each with its state (current, corrected,
    voided): the history stays readable."""
    rows = svc.list_assessments(db, user, patient_id)
    record(
        request,
        db,
        user,
        action="read",
        resource_type="clinical_assessment",
        resource_id=str(patient_id),
    )
    return [svc.public(a) for a in rows]


@router.post(
    "/patients/{patient_id}/assessments",
    response_model=AssessmentPublic,
    status_code=status.HTTP_201_CREATED,
)
def create_assessment(
    request: Request,
    db: SessionDep,
    user: CurrentUser,
    patient_id: PatientId,
    body: AssessmentCreate,
) -> AssessmentPublic:
    a = svc.create_assessment(db, user, patient_id, body)
    record(
        request,
        db,
        user,
        action="create",
        resource_type="clinical_assessment",
        resource_id=str(a.id),
        detail={"patient_ids": [a.patient_id], "instrument": a.instrument, "score": a.score},
    )
    return svc.public(a)


@router.post(
    "/assessments/{assessment_id}/corrections",
    response_model=AssessmentPublic,
    status_code=status.HTTP_201_CREATED,
)
def correct_assessment(
    request: Request,
    db: SessionDep,
    user: CurrentUser,
    assessment_id: AssessmentId,
    body: AssessmentCorrection,
) -> AssessmentPublic:
    """Correct an entry: a new entry replaces it; the original is kept, marked corrected."""
    try:
        new, old = svc.correct_assessment(db, user, assessment_id, body)
    except svc.InvalidAssessmentError as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, detail=str(exc)) from None
    record(
        request,
        db,
        user,
        action="correct",
        resource_type="clinical_assessment",
        resource_id=str(old.id),
        detail={
            "patient_ids": [old.patient_id],
            "corrected_by": new.id,
            "score": [old.score, new.score],
            "assessed_at": [old.assessed_at.isoformat(), new.assessed_at.isoformat()],
            "reason": body.reason,
        },
    )
    return svc.public(new)


@router.post("/assessments/{assessment_id}/void", response_model=AssessmentPublic)
def void_assessment(
    request: Request,
    db: SessionDep,
    user: CurrentUser,
    assessment_id: AssessmentId,
    body: AssessmentVoid,
) -> AssessmentPublic:
    """Void an entry entered in error: it is kept, marked voided, and no longer counts."""
    a = svc.void_assessment(db, user, assessment_id, body.reason)
    record(
        request,
        db,
        user,
        action="void",
        resource_type="clinical_assessment",
        resource_id=str(a.id),
        detail={"patient_ids": [a.patient_id], "score": a.score, "reason": body.reason},
    )
    return svc.public(a)
