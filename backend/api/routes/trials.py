"""Trial results, automaton events and signals (JSON, CSV with units, Parquet)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Annotated, Any, Literal, Union

from fastapi import Query, Request
from fastapi.responses import Response
from pydantic import BaseModel, Field, TypeAdapter, create_model

from backend.api.deps import CurrentUser, SessionDep, export, record
from backend.api.params import PatientId, SessionId, TrialId
from backend.api.routing import api_router
from backend.devices.registry import DeviceSpec, devices
from backend.reports import tables
from backend.services import trials as svc
from backend.vocabulary.declare import python_type

router = api_router(tags=["trials"])


class TrialBase(BaseModel):
    """What every trial (or lap) has, whatever its device."""

    id: int
    session_id: int
    index: int
    device: str
    kind: str = Field(description="in_progress until the trial ends; then the device's kind")
    completed: bool | None
    t_start_s: float
    controller: str
    controller_version: str
    params_hash: str
    sim_model_version: str
    seed: int


_COMMON = set(TrialBase.model_fields)


def _trial_model(spec: DeviceSpec) -> type[TrialBase]:
    """The device's trial schema: the common fields and its result's measures (empty while the
    trial is in progress), each described with its words and unit."""
    extra: dict[str, Any] = {}
    for m in spec.measures:
        if m.name in _COMMON:
            continue
        unit = f" [{m.info.unit}]" if m.info.unit else ""
        extra[m.name] = (
            python_type(m) | None,
            Field(default=None, description=f"{m.info.label}{unit}: {m.info.help}"),
        )
    name = "".join(w.capitalize() for w in spec.kind.split("_")) + "TrialPublic"
    extra["device"] = (Literal[spec.kind], ...)
    model = create_model(name, __base__=TrialBase, **extra)
    model.__doc__ = f"A {spec.result_noun} on the {spec.label.lower()}: {spec.result.__doc__}"
    return model


TRIAL_MODELS: dict[str, type[TrialBase]] = {spec.kind: _trial_model(spec) for spec in devices()}
#: the response schema: one of the devices' trial schemas, told apart by ``device``
TrialPublic: Any = Annotated[
    Union[tuple(TRIAL_MODELS.values())],  # noqa: UP007
    Field(discriminator="device"),
]


class EventPublic(BaseModel):
    t: float
    from_state: str
    to_state: str
    eps: str


#: each device's measures beyond the common fields (its schema's own fields)
_MEASURES = {
    kind: tuple(k for k in model.model_fields if k not in _COMMON)
    for kind, model in TRIAL_MODELS.items()
}
#: a list of trials, whatever their devices, validated in one call into pydantic's core
_TRIAL_LIST: TypeAdapter[list[TrialBase]] = TypeAdapter(list[TrialPublic])


def _fields(t: svc.TrialColumns) -> dict[str, Any]:
    values = {f: t[f] for f in _COMMON}
    measures = t["measures"] or {}
    values.update({k: measures.get(k) for k in _MEASURES[t["device"]]})
    return values


def _public(t: svc.TrialColumns) -> TrialBase:
    return TRIAL_MODELS[t["device"]].model_validate(_fields(t))


def _listed(
    request: Request,
    db: SessionDep,
    user: CurrentUser,
    rows: Sequence[svc.TrialColumns],
    resource_id: str,
    patient_id: int,
) -> list[TrialBase]:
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
    return _TRIAL_LIST.validate_python([_fields(t) for t in rows])


@router.get("/sessions/{session_id}/trials", response_model=list[TrialPublic])
def read_session_trials(
    request: Request, db: SessionDep, user: CurrentUser, session_id: SessionId
) -> list[TrialBase]:
    patient_id, rows = svc.visible_session_trials(db, user, session_id)
    return _listed(request, db, user, rows, str(session_id), patient_id)


@router.get("/patients/{patient_id}/trials", response_model=list[TrialPublic])
def read_patient_trials(
    request: Request, db: SessionDep, user: CurrentUser, patient_id: PatientId
) -> list[TrialBase]:
    """Every trial of the patient's sessions, oldest session first (the progress across
    sessions, in one request)."""
    rows = svc.patient_trials(db, user, patient_id)
    return _listed(request, db, user, rows, f"patient:{patient_id}", patient_id)


@router.get("/trials/{trial_id}", response_model=TrialPublic)
def read_trial(request: Request, db: SessionDep, user: CurrentUser, trial_id: TrialId) -> TrialBase:
    t = svc.get_trial(db, user, trial_id)
    record(
        request,
        db,
        user,
        action="read",
        resource_type="trial",
        resource_id=str(t.id),
    )
    return _public(svc.columns_of(t))


class TrialSignalsPublic(BaseModel):
    """A trial's signals as JSON: one list per signal, all the same length, each with its unit."""

    trial_id: int
    units: dict[str, str] = Field(description='each signal\'s unit ("rad", "N·m", "s")')
    columns: dict[str, list[float]] = Field(description="each signal's samples, in time order")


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
            "model": TrialSignalsPublic,
            "content": {
                "text/csv": {},
                "application/vnd.apache.parquet": {},
            },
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
    units = svc.signal_units(t.device)
    if every > 1:
        cols = {n: c[::every] for n, c in cols.items()}
    if format == "json":
        body = json.dumps(
            {
                "trial_id": t.id,
                "units": {n: units.get(n, "") for n in cols},
                "columns": {n: cols[n].tolist() for n in cols},
            }
        ).encode()
        media, name = "application/json", None
    elif format == "csv":
        body, media = tables.signals_csv(cols, units), "text/csv"
        name = f"trial-{t.id}-signals.csv"
    else:
        body, media = tables.signals_parquet(cols, units), "application/vnd.apache.parquet"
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
