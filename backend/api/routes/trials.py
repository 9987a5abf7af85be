"""Trial results, automaton events and signals (JSON, CSV with units, Parquet)."""

from __future__ import annotations

import json
from typing import Annotated, Literal

from fastapi import APIRouter, Query, Request
from fastapi.responses import Response
from pydantic import BaseModel

from backend.api.deps import CurrentUser, SessionDep, export, record
from backend.api.params import PatientId, SessionId, TrialId
from backend.models import Trial
from backend.reports import tables
from backend.services import trials as svc
from backend.services.sessions import get_session

router = APIRouter(tags=["trials"])


class TrialPublic(BaseModel):
    id: int
    session_id: int
    index: int
    kind: str
    completed: bool | None
    completion_time_s: float | None
    q_rms: float | None
    theta_t: float | None
    theta_p: float | None
    fa: float | None
    time_level: int | None
    qom_level: int | None
    ranked_level: int | None
    tau_aan_nm: float | None
    mean_torque_nm: float | None
    peak_torque_nm: float | None
    torque_pct: float | None
    mean_torque_trial_nm: float | None
    assisted_time_s: float | None
    t_start_s: float
    controller: str
    controller_version: str
    params_hash: str
    sim_model_version: str
    seed: int


class EventPublic(BaseModel):
    t: float
    from_state: str
    to_state: str
    eps: str


def _public(t: Trial) -> TrialPublic:
    return TrialPublic.model_validate({f: getattr(t, f) for f in TrialPublic.model_fields})


def _listed(
    request: Request,
    db: SessionDep,
    user: CurrentUser,
    rows: list[Trial],
    resource_id: str,
    patient_id: int,
) -> list[TrialPublic]:
    """A list of trials (all of one patient) for the client, its reading audited."""
    detail = {"count": len(rows), "patient_ids": [patient_id]}
    record(
        request,
        db,
        user,
        action="list",
        resource_type="trial",
        resource_id=resource_id,
        detail=detail,
    )
    return [_public(t) for t in rows]


@router.get("/sessions/{session_id}/trials", response_model=list[TrialPublic])
def read_session_trials(
    request: Request, db: SessionDep, user: CurrentUser, session_id: SessionId
) -> list[TrialPublic]:
    session = get_session(db, user, session_id)
    rows = svc.trials_of(db, session)
    return _listed(request, db, user, rows, str(session_id), session.patient_id)


@router.get("/patients/{patient_id}/trials", response_model=list[TrialPublic])
def read_patient_trials(
    request: Request, db: SessionDep, user: CurrentUser, patient_id: PatientId
) -> list[TrialPublic]:
    """Every trial of the patient's sessions, oldest session first (the progress across
    sessions, in one request)."""
    rows = svc.patient_trials(db, user, patient_id)
    return _listed(request, db, user, rows, f"patient:{patient_id}", patient_id)


@router.get("/trials/{trial_id}", response_model=TrialPublic)
def read_trial(
    request: Request, db: SessionDep, user: CurrentUser, trial_id: TrialId
) -> TrialPublic:
    t = svc.get_trial(db, user, trial_id)
    record(
        request,
        db,
        user,
        action="read",
        resource_type="trial",
        resource_id=str(t.id),
    )
    return _public(t)


@router.get("/trials/{trial_id}/events", response_model=list[EventPublic])
def read_trial_events(
    request: Request, db: SessionDep, user: CurrentUser, trial_id: TrialId
) -> list[EventPublic]:
    t = svc.get_trial(db, user, trial_id)
    rows = svc.trial_events(db, t)
    record(
        request,
        db,
        user,
        action="read",
        resource_type="trial_event",
        resource_id=str(t.id),
    )
    return [
        EventPublic(t=e.t, from_state=e.from_state, to_state=e.to_state, eps=e.eps) for e in rows
    ]


@router.get(
    "/trials/{trial_id}/signals",
    response_model=None,
    responses={
        200: {
            "content": {
                "application/json": {},
                "text/csv": {},
                "application/vnd.apache.parquet": {},
            }
        }
    },
)
def read_trial_signals(
    request: Request,
    db: SessionDep,
    user: CurrentUser,
    trial_id: TrialId,
    format: Literal["json", "csv", "parquet"] = "json",
    every: Annotated[
        int, Query(ge=1, le=1000, description="keep every n-th sample (1 = full rate)")
    ] = 1,
) -> Response:
    """Full-rate signals of a trial (or every n-th sample, for plots). JSON: ``{trial_id,
    units, columns}``; CSV headers carry units (``q [rad]``); Parquet keeps each unit in the
    schema metadata (``unit:q``). Audited with the SHA-256 of what was sent."""
    t = svc.get_trial(db, user, trial_id)
    cols = svc.trial_signals(db, t)
    if every > 1:
        cols = {n: c[::every] for n, c in cols.items()}
    if format == "json":
        body = json.dumps(
            {
                "trial_id": t.id,
                "units": {n: svc.UNITS.get(n, "") for n in cols},
                "columns": {n: cols[n].tolist() for n in cols},
            }
        ).encode()
        media, name = "application/json", None
    elif format == "csv":
        body, media = tables.signals_csv(cols, svc.UNITS), "text/csv"
        name = f"trial-{t.id}-signals.csv"
    else:
        body, media = tables.signals_parquet(cols, svc.UNITS), "application/vnd.apache.parquet"
        name = f"trial-{t.id}-signals.parquet"
    return export(
        request,
        db,
        user,
        body=body,
        media_type=media,
        filename=name,
        resource_type="signals",
        resource_id=str(t.id),
        fmt=format,
        detail={"every": every},
    )
