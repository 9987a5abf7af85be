"""Clinical reports and exports: session and patient PDF, the trial table as CSV, FHIR R4.

Every export is audited with the SHA-256 of the bytes sent (``X-Content-SHA256``)."""

from __future__ import annotations

import json
from typing import Any

from fastapi import Request
from fastapi.responses import Response
from pydantic import BaseModel, Field

from backend.api.deps import CurrentUser, SessionDep, export, record
from backend.api.params import PatientId, SessionId
from backend.api.routing import api_router
from backend.reports import fhir, pdf, tables
from backend.services import reports as svc

router = api_router(tags=["reports"])

PDF: dict[int | str, dict[str, Any]] = {200: {"content": {"application/pdf": {}}}}


class SessionSummaryPublic(BaseModel):
    """The session summed up in words: the same sentences as the PDF report's summary."""

    session_id: int
    sentences: list[str] = Field(description="the summary, one finding a sentence")
    headline: str | None = Field(description="the measure summed up (functional ability, ...)")
    mean: float | None = Field(description="its mean over the scored trials")
    mean_share_pct: float | None = Field(description="mean assistance, % of the maximum")
    failed_trials: list[int] = Field(description="the indexes of the trials not completed")
    alternating: bool = Field(
        description="the assisted trials swing between failing and completing (or their score "
        "up and down by more than a quarter of its scale) instead of settling"
    )


@router.get("/sessions/{session_id}/summary", response_model=SessionSummaryPublic)
def session_summary(
    request: Request, db: SessionDep, user: CurrentUser, session_id: SessionId
) -> SessionSummaryPublic:
    """What the session's report says in words, for the results page (its reading audited)."""
    from backend.reports.summary import summarise

    data = svc.session_data(db, user, session_id, signals=False)
    sm = summarise(data)
    record(request, db, user, action="read", resource_type="session", resource_id=str(session_id))
    return SessionSummaryPublic(
        session_id=session_id,
        sentences=sm.sentences,
        headline=sm.headline.label if sm.headline else None,
        mean=sm.mean,
        mean_share_pct=sm.mean_share_pct,
        failed_trials=list(sm.failed),
        alternating=sm.alternating,
    )


@router.get("/sessions/{session_id}/report.pdf", response_class=Response, responses=PDF)
def session_report(
    request: Request, db: SessionDep, user: CurrentUser, session_id: SessionId
) -> Response:
    """The session's clinical report (A4): patient, date, therapist, device, task, controller
    and parameters, the per-trial table, plots, a summary in words and a signature line."""
    data = svc.session_data(db, user, session_id)
    return export(
        request,
        db,
        user,
        body=pdf.session_report(data, request.app.state.settings.clinic_zone),
        media_type="application/pdf",
        filename=f"session-{data.session.id}-report.pdf",
        resource_type="session",
        resource_id=str(data.session.id),
        fmt="pdf",
    )


@router.get(
    "/sessions/{session_id}/trials.csv",
    response_class=Response,
    responses={200: {"content": {"text/csv": {}}}},
)
def session_trials_csv(
    request: Request, db: SessionDep, user: CurrentUser, session_id: SessionId
) -> Response:
    """The per-trial table, one row per trial (or lap) with the device's own measures, units in
    the headers (``completion_time_s [s]``, ``mae_mm [mm]``)."""
    data = svc.session_data(db, user, session_id, signals=False)
    return export(
        request,
        db,
        user,
        body=tables.trials_csv(data.trials, data.session.id, data.session.device),
        media_type="text/csv",
        filename=f"session-{data.session.id}-trials.csv",
        resource_type="session",
        resource_id=str(data.session.id),
        fmt="csv",
    )


@router.get("/patients/{patient_id}/report.pdf", response_class=Response, responses=PDF)
def patient_report(
    request: Request, db: SessionDep, user: CurrentUser, patient_id: PatientId
) -> Response:
    """Progress across all the patient's sessions beside the therapist-entered ARAT / WMFT."""
    data = svc.patient_progress(db, user, patient_id)
    return export(
        request,
        db,
        user,
        body=pdf.patient_report(data, request.app.state.settings.clinic_zone),
        media_type="application/pdf",
        filename=f"patient-{data.patient.mrn}-progress.pdf",
        resource_type="patient",
        resource_id=str(data.patient.id),
        fmt="pdf",
    )


@router.get(
    "/patients/{patient_id}/fhir",
    response_class=Response,
    responses={200: {"content": {"application/fhir+json": {}}}},
)
def patient_fhir(
    request: Request, db: SessionDep, user: CurrentUser, patient_id: PatientId
) -> Response:
    """A FHIR R4 Bundle (``collection``): Patient, Device, a Procedure per session and an
    Observation per scored trial, coded with the project's CodeSystem (docs/fhir.md)."""
    data = svc.patient_progress(db, user, patient_id)
    body = json.dumps(fhir.patient_bundle(data), indent=2).encode()
    return export(
        request,
        db,
        user,
        body=body,
        media_type="application/fhir+json; fhirVersion=4.0",
        filename=f"patient-{data.patient.mrn}-fhir.json",
        resource_type="patient",
        resource_id=str(data.patient.id),
        fmt="fhir",
    )
