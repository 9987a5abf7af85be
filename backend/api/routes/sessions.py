"""Sessions: configure, list, read, start / pause / resume / stop / e-stop, and change a
setting for the trials to come (the maximum assistance between trials)."""

from __future__ import annotations

from typing import Literal, get_args

from fastapi import BackgroundTasks, HTTPException, Request, status
from sqlalchemy.orm import Session as Db

from backend.api.deps import CurrentUser, SessionDep, record
from backend.api.params import ActiveFilter, PatientFilter, SessionId
from backend.api.routing import api_router
from backend.models import Actor, User
from backend.safety import estop_reason
from backend.schemas.session import (
    SessionChangePublic,
    SessionCreate,
    SessionPublic,
    SettingChangeCreate,
)
from backend.services import sessions as svc
from backend.vocabulary.kinds import SessionStatus

router = api_router(prefix="/sessions", tags=["sessions"])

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
    request: Request,
    db: SessionDep,
    user: CurrentUser,
    patient_id: PatientFilter = None,
    active: ActiveFilter = False,
) -> list[SessionPublic]:
    """The sessions of your patients (an admin: everyone's), newest first; ``active=true``: only
    those running or paused, each naming its patient (``patient_mrn``,
    ``patient_display_name``) so that an emergency-stop banner needs no further request."""
    rows = svc.list_sessions(db, user, patient_id, active=active)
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
            **({"active": True} if active else {}),  # the plain list's detail as before
        },
    )
    return [svc.public(db, r) for r in rows]


@router.get("/{session_id}", response_model=SessionPublic)
def read_session(
    request: Request, db: SessionDep, user: CurrentUser, session_id: SessionId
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


def _audit_after_response(request: Request, user_id: int, session_id: int) -> None:
    """The audit row of an e-stop, in its own transaction just after the answer has gone."""
    with request.app.state.sessionmaker() as db:
        user = db.get(User, user_id)
        if user is not None:
            record(
                request,
                db,
                user,
                action="estop",
                resource_type="session",
                resource_id=str(session_id),
            )


def _refusal(exc: Exception, busy: bool) -> HTTPException:
    """The session manager's refusal as an answer: 429 (retry after a second) while the device
    service is busy, else 409 (not in a state that takes the command)."""
    if busy:
        return HTTPException(
            status.HTTP_429_TOO_MANY_REQUESTS, detail=str(exc), headers={"Retry-After": "1"}
        )
    return HTTPException(status.HTTP_409_CONFLICT, detail=str(exc))


def _command(
    request: Request,
    db: Db,
    user: Actor,
    session_id: int,
    action: Action,
    background: BackgroundTasks | None = None,
) -> SessionPublic:
    """Start, pause, resume, stop or e-stop (zero assistance at the next control tick).

    An e-stop in force is answered at once: its audit row (same fields as any command's) is
    committed right after the response, as a background task with its own transaction, since
    the audit's append lock and commit wait behind the running sessions' writes (tens to
    hundreds of milliseconds on a busy SQLite file) and must not delay the answer. Who stopped
    the session is also in its ``status_reason``."""
    from backend.runtime.manager import ManagerBusyError, SessionStateError

    row = svc.get_session(db, user, session_id)
    db.commit()  # the connection goes back to the pool while the session manager works
    manager = request.app.state.sessions
    in_force = False

    def audited(outcome: str = "ok") -> None:
        record(
            request,
            db,
            user,
            action=action,
            resource_type="session",
            resource_id=str(row.id),
            outcome=outcome,
        )

    try:
        if action == "start":
            manager.start(row.id)
        elif action == "estop":
            in_force = manager.estop(row.id, who=user.full_name or user.email)
        else:
            getattr(manager, action)(row.id)
    except (SessionStateError, ManagerBusyError) as exc:
        busy = isinstance(exc, ManagerBusyError)
        db.refresh(row)
        if busy or action != "estop" or row.status != SessionStatus.E_STOPPED:
            audited(outcome="busy" if busy else "refused")
            raise _refusal(exc, busy) from None
        # pressed again after the session ended e-stopped: nothing moves, nothing to refuse
        in_force = True
    if action == "estop" and background is not None:
        background.add_task(_audit_after_response, request, user.id, row.id)
    else:
        audited()
    db.refresh(row)
    answer = svc.public(db, row)
    if in_force and SessionStatus(row.status).active:
        # the stop is in force (the loop zeroes the assistance at its next tick); the stored
        # status follows once the run has stored its end, a fraction of a second later
        who = manager.estop_pressed(row.id) or user.full_name or user.email
        answer = answer.model_copy(
            update={"status": SessionStatus.E_STOPPED, "status_reason": estop_reason(who)}
        )
    return answer


_COMMAND_WORDS = {
    "start": "Start a configured session on a free device unit.",
    "pause": "Pause a running session (simulated time stands still).",
    "resume": "Resume a paused session.",
    "stop": "Stop a running or paused session; its data so far is kept.",
    "estop": "Emergency stop: zero assistance at the next control tick, the session ends.",
}


def _command_route(action: Action) -> None:
    def handler(
        request: Request,
        db: SessionDep,
        user: CurrentUser,
        session_id: SessionId,
        background: BackgroundTasks,
    ) -> SessionPublic:
        return _command(request, db, user, session_id, action, background)

    handler.__name__ = f"{action}_session"
    router.add_api_route(
        f"/{{session_id}}/{action}",
        handler,
        methods=["POST"],
        response_model=SessionPublic,
        status_code=status.HTTP_202_ACCEPTED,
        summary=_COMMAND_WORDS[action].split(":")[0].rstrip("."),
        description=_COMMAND_WORDS[action],
        responses={
            404: {"description": "no such session, or not one of yours"},
            409: {"description": "the session is not in a state that allows this"},
            429: {"description": "the device service is busy: retry after the given seconds"},
        },
    )


for _action in get_args(Action):
    _command_route(_action)


@router.get(
    "/{session_id}/changes",
    response_model=list[SessionChangePublic],
    responses={404: {"description": "no such session, or not one of yours"}},
)
def read_changes(
    request: Request, db: SessionDep, user: CurrentUser, session_id: SessionId
) -> list[SessionChangePublic]:
    """The settings changed during the session, oldest first: who, when, before and after, and
    from which trial each held."""
    row = svc.get_session(db, user, session_id)
    record(
        request,
        db,
        user,
        action="read_changes",
        resource_type="session",
        resource_id=str(row.id),
    )
    return svc.list_changes(db, row)


@router.post(
    "/{session_id}/changes",
    response_model=SessionChangePublic,
    status_code=status.HTTP_202_ACCEPTED,
    responses={
        404: {"description": "no such session, or not one of yours"},
        409: {"description": "the session is not running or paused"},
        422: {"description": "the setting cannot change during a session, or a bad value"},
        429: {"description": "the device service is busy: retry after the given seconds"},
    },
)
def change_setting(
    request: Request,
    db: SessionDep,
    user: CurrentUser,
    session_id: SessionId,
    body: SettingChangeCreate,
) -> SessionChangePublic:
    """Change a setting for the trials still to come (the maximum assistance, ``tau0``). It
    is checked as a new session's would be, stored at once, and taken by the control loop
    when no trial is under way: between two trials, or at once while the arm rests. The
    answer says which (``status`` ``asked`` until then; read ``GET .../changes``)."""
    from backend.runtime.manager import ManagerBusyError, SessionStateError

    row = svc.get_session(db, user, session_id)
    detail: dict[str, object] = {"name": body.name, "value": body.value}

    def audit(outcome: str = "ok") -> None:
        record(
            request,
            db,
            user,
            action="change_setting",
            resource_type="session",
            resource_id=str(row.id),
            outcome=outcome,
            detail=detail,
        )

    try:
        change = svc.ask_setting_change(db, user, row, body)
    except (svc.InvalidSessionError, svc.SessionNotActiveError) as exc:
        db.rollback()
        audit("refused")
        code = (
            status.HTTP_409_CONFLICT
            if isinstance(exc, svc.SessionNotActiveError)
            else status.HTTP_422_UNPROCESSABLE_CONTENT
        )
        raise HTTPException(code, detail=str(exc)) from None
    db.commit()  # stored before the loop can take it: its answer updates this row
    detail["change_id"] = change.id
    try:
        request.app.state.sessions.change_setting(
            row.id, change.id, change.name, change.new_value, who=user.full_name or user.email
        )
    except (SessionStateError, ManagerBusyError) as exc:
        svc.refuse_change(change, str(exc))
        busy = isinstance(exc, ManagerBusyError)
        audit("busy" if busy else "refused")
        raise _refusal(exc, busy) from None
    audit()
    db.refresh(change)
    db.refresh(row)
    return svc.change_public(db, row, change)
