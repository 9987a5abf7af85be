"""Sessions: configure, list, read, and start / pause / resume / stop / e-stop."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, HTTPException, Request, status

from backend.api.deps import CurrentUser, SessionDep, record
from backend.schemas.session import SessionCreate, SessionPublic
from backend.services import sessions as svc

router = APIRouter(prefix="/sessions", tags=["sessions"])

Action = Literal["start", "pause", "resume", "stop", "estop"]


@router.post("", response_model=SessionPublic, status_code=status.HTTP_201_CREATED)
def create_session(
    request: Request, db: SessionDep, user: CurrentUser, body: SessionCreate
) -> SessionPublic:
    try:
        row = svc.create_session(db, user, body)
    except svc.InvalidSessionError as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, detail=str(exc)) from None
    record(
        request,
        db,
        user,
        action="create",
        resource_type="session",
        resource_id=str(row.id),
    )
    return svc.public(db, row)


@router.get("", response_model=list[SessionPublic])
def read_sessions(
    request: Request, db: SessionDep, user: CurrentUser, patient_id: int | None = None
) -> list[SessionPublic]:
    rows = svc.list_sessions(db, user, patient_id)
    record(
        request,
        db,
        user,
        action="list",
        resource_type="session",
        detail={
            "patient_id": patient_id,
            "count": len(rows),
            "patient_ids": sorted({r.patient_id for r in rows}),
        },
    )
    return [svc.public(db, r) for r in rows]


@router.get("/{session_id}", response_model=SessionPublic)
def read_session(
    request: Request, db: SessionDep, user: CurrentUser, session_id: int
) -> SessionPublic:
    row = svc.get_session(db, user, session_id)
    record(
        request,
        db,
        user,
        action="read",
        resource_type="session",
        resource_id=str(row.id),
    )
    return svc.public(db, row)


@router.post(
    "/{session_id}/{action}", response_model=SessionPublic, status_code=status.HTTP_202_ACCEPTED
)
def command_session(
    request: Request, db: SessionDep, user: CurrentUser, session_id: int, action: Action
) -> SessionPublic:
    """Start, pause, resume, stop or e-stop (zero assistance at the next control tick)."""
    from backend.runtime.manager import SessionStateError

    row = svc.get_session(db, user, session_id)
    manager = request.app.state.sessions
    try:
        if action == "start":
            manager.start(row.id)
        elif action == "estop":
            manager.estop(row.id, who=user.email)
        else:
            getattr(manager, action)(row.id)
    except SessionStateError as exc:
        record(
            request,
            db,
            user,
            action=action,
            resource_type="session",
            resource_id=str(row.id),
            outcome="refused",
        )
        raise HTTPException(status.HTTP_409_CONFLICT, detail=str(exc)) from None
    record(
        request,
        db,
        user,
        action=action,
        resource_type="session",
        resource_id=str(row.id),
    )
    db.refresh(row)
    return svc.public(db, row)
