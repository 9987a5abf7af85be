"""Patients: list and search, create, read, change, archive. Every access is audited."""

from __future__ import annotations

from typing import Annotated

from fastapi import Query, Request, status

from backend.api.deps import CurrentUser, SessionDep, record
from backend.api.params import Offset, PatientId
from backend.api.routing import api_router
from backend.schemas.patient import (
    PatientCreate,
    PatientGlancePublic,
    PatientList,
    PatientProgressPublic,
    PatientPublic,
    PatientUpdate,
    SessionPointPublic,
)
from backend.services import glance as glance_svc
from backend.services import patients as svc

router = api_router(prefix="/patients", tags=["patients"])


@router.get("", response_model=PatientList)
def read_patients(
    request: Request,
    db: SessionDep,
    user: CurrentUser,
    q: Annotated[
        str | None,
        Query(max_length=100, pattern=r"^[^\x00-\x1f]*$", description="MRN or name contains"),
    ] = None,
    limit: Annotated[int, Query(ge=1, le=200)] = 50,
    offset: Offset = 0,
    include_archived: bool = False,
) -> PatientList:
    page = svc.list_patients(db, user, q, limit, offset, include_archived)
    rows, total = page.rows, page.total
    ids = [p["id"] for p in rows]
    detail: dict[str, object] = {"count": len(rows), "patient_ids": ids}
    if q:  # a name or an MRN: its hash only (of the search as run: trimmed, lower case)
        detail["q_sha256"] = svc.search_hash(q)
    latest = {
        p["id"]: glance_svc.LatestArat(p["latest_arat"], p["latest_arat_at"])
        for p in rows
        if p["latest_arat"] is not None
    }
    seen = glance_svc.glances(db, ids, glance_svc.Page(latest, page.ids, page.values))
    # the audit row last: its commit ends the request's transaction
    record(request, db, user, action="list", resource_type="patient", detail=detail)
    items = [{**svc.public_fields(p), "glance": seen[p["id"]]} for p in rows]
    # the page in one validation (one call into pydantic's core, not one an item)
    return PatientList.model_validate(
        {"items": items, "total": total, "limit": limit, "offset": offset}
    )


@router.get("/{patient_id}/progress", response_model=PatientProgressPublic)
def read_patient_progress(
    request: Request, db: SessionDep, user: CurrentUser, patient_id: PatientId
) -> PatientProgressPublic:
    """Progress by session date: one point per session (mean score, mean assistance %, trials
    completed of those done; stopped and e-stopped sessions as such), with the glance."""
    p = svc.get_patient(db, user, patient_id)
    points = glance_svc.progress_by_date(db, p)
    glance = glance_svc.glances(db, [p.id])[p.id]
    record(request, db, user, action="read", resource_type="patient", resource_id=str(p.id))
    return PatientProgressPublic(
        patient_id=p.id,
        sessions=[SessionPointPublic.model_validate(x) for x in points],
        glance=PatientGlancePublic.model_validate(glance),
    )


@router.post("", response_model=PatientPublic, status_code=status.HTTP_201_CREATED)
def create_patient(
    request: Request, db: SessionDep, user: CurrentUser, body: PatientCreate
) -> PatientPublic:
    p = svc.create_patient(db, user, body)
    record(
        request,
        db,
        user,
        action="create",
        resource_type="patient",
        resource_id=str(p.id),
    )
    return svc.public(p)


@router.get("/{patient_id}", response_model=PatientPublic)
def read_patient(
    request: Request, db: SessionDep, user: CurrentUser, patient_id: PatientId
) -> PatientPublic:
    p = svc.get_patient(db, user, patient_id)
    record(
        request,
        db,
        user,
        action="read",
        resource_type="patient",
        resource_id=str(p.id),
    )
    return svc.public(p)


@router.patch("/{patient_id}", response_model=PatientPublic)
def update_patient(
    request: Request, db: SessionDep, user: CurrentUser, patient_id: PatientId, body: PatientUpdate
) -> PatientPublic:
    p = svc.update_patient(db, user, patient_id, body)
    record(
        request,
        db,
        user,
        action="update",
        resource_type="patient",
        resource_id=str(p.id),
        detail={"fields": sorted(body.model_dump(exclude_unset=True))},
    )
    return svc.public(p)


@router.delete("/{patient_id}", response_model=PatientPublic)
def archive_patient(
    request: Request, db: SessionDep, user: CurrentUser, patient_id: PatientId
) -> PatientPublic:
    """Archive (patients are never deleted: their records stay for the clinic's files)."""
    p = svc.archive_patient(db, user, patient_id)
    record(
        request,
        db,
        user,
        action="archive",
        resource_type="patient",
        resource_id=str(p.id),
    )
    return svc.public(p)


@router.post("/{patient_id}/restore", response_model=PatientPublic)
def restore_patient(
    request: Request, db: SessionDep, user: CurrentUser, patient_id: PatientId
) -> PatientPublic:
    """Make an archived patient's record active again (admins only; 403 for a therapist)."""
    p = svc.restore_patient(db, user, patient_id)
    record(
        request,
        db,
        user,
        action="restore",
        resource_type="patient",
        resource_id=str(p.id),
    )
    return svc.public(p)
