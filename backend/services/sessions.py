"""Sessions: validated creation (device, task, controller, parameters), listing, access."""

from __future__ import annotations

from sqlalchemy import bindparam, func, select
from sqlalchemy.orm import Session as Db

from backend.core.db import insert_unless_present
from backend.devices.registry import DeviceSpec
from backend.models import Actor, Patient, Session, SessionChange, SimProfile, User
from backend.schemas.session import (
    SessionChangePublic,
    SessionCreate,
    SessionPublic,
    SettingChangeCreate,
)
from backend.services.errors import NotFoundError, Refusal
from backend.services.patients import get_patient, get_writable_patient
from backend.vocabulary.declare import ParamInfo
from backend.vocabulary.kinds import ChangeStatus, Controller, Device, SessionStatus, Task

#: a session in one of these can still move the arm: what an emergency stop is for
ACTIVE_STATUSES = tuple(s.value for s in SessionStatus if s.active)


class InvalidSessionError(ValueError):
    """The configuration cannot be played (its message names the setting)."""


def _profile(db: Db, cohort_id: str, spec: DeviceSpec) -> SimProfile:
    """The virtual patient's profile row; the patient must be one the device offers (its
    registry entry's cohort, as GET /protocols lists them)."""
    from backend.sim.cohort import by_id

    try:
        vp = by_id(cohort_id)
    except KeyError as exc:
        raise InvalidSessionError(str(exc.args[0])) from None
    offered = [p.id for p in spec.cohort()]
    if vp.id not in offered:
        raise InvalidSessionError(
            f"virtual patient {vp.id} is not one of the {spec.label.lower()}'s: "
            f"{', '.join(offered)}"
        )
    stmt = select(SimProfile).where(SimProfile.cohort_id == vp.id)
    prof = db.scalar(stmt)
    if prof is None:
        # the first sessions of a virtual patient, created at the same moment (the soak's
        # slots starting together): one inserts its row, the others find it (two plain INSERTs
        # broke the unique cohort id: a 500)
        insert = insert_unless_present(db.connection(), SimProfile, "cohort_id")
        db.execute(
            insert.values(cohort_id=vp.id, parameters=vp.to_dict(), description=vp.description)
        )
        prof = db.scalar(stmt)
        assert prof is not None  # inserted, or present: the unique key holds
    return prof


def create_session(db: Db, user: Actor, data: SessionCreate) -> Session:
    from backend.devices.play import params_hash
    from backend.devices.registry import device_of_task
    from backend.services.protocols import validate_protocol
    from backend.vocabulary.declare import ProtocolError

    patient = get_writable_patient(db, user, data.patient_id)
    try:
        spec = device_of_task(data.task)
        if spec.kind != data.device:
            raise InvalidSessionError(f"{data.task} runs on the {spec.kind}, not the {data.device}")
        proto = validate_protocol(data.task, data.controller, data.trials, data.params)
    except ProtocolError as exc:
        raise InvalidSessionError(str(exc)) from None
    trials, params = proto.trials, proto.params_dict()
    cohort_id = data.sim_profile or patient.sim_profile
    if cohort_id is None:
        raise InvalidSessionError(
            f"patient {patient.mrn} has no simulated profile: choose a virtual patient "
            "(sim_profile)"
        )
    prof = _profile(db, cohort_id, spec)
    row = Session(
        patient_id=patient.id,
        therapist_id=user.id,
        device=data.device,
        task=data.task,
        controller=data.controller,
        params=params,
        trials=trials,
        speed=str(data.speed),
        sim_profile_id=prof.id,
        seed=data.seed,
        controller_version=spec.controller(data.controller).version,
        params_hash=params_hash(params),
        sim_model_version=spec.model_version,
    )
    db.add(row)
    db.flush()
    return row


#: a session by id, for an admin, and for a therapist if the patient is theirs (statements
#: built once, run with their values bound: building one costs more than running it)
_SESSION_FOR_ADMIN = select(Session).where(Session.id == bindparam("session_id"))
_SESSION_FOR_THERAPIST = _SESSION_FOR_ADMIN.join(Patient, Patient.id == Session.patient_id).where(
    Patient.therapist_id == bindparam("user_id")
)


def get_session(db: Db, user: Actor, session_id: int) -> Session:
    """The session, if its patient is one the user may see (one query; another therapist's
    session answers exactly like a missing one, and the refusal is audited)."""
    stmt = _SESSION_FOR_ADMIN if user.role == "admin" else _SESSION_FOR_THERAPIST
    row = db.scalar(stmt, {"session_id": session_id, "user_id": user.id})
    if row is None:
        raise session_not_found(db, user, session_id)
    return row


def session_not_found(db: Db, user: Actor, session_id: int) -> NotFoundError:
    """The answer to a session the user may not see: missing or another therapist's, alike
    (the refusal, audited, says which)."""
    hidden = db.get(Session, session_id)
    detail: dict[str, object] = (
        {"exists": False} if hidden is None else {"patient_id": hidden.patient_id, "exists": True}
    )
    refusal = Refusal(user.id, "session", str(session_id), detail)
    return NotFoundError(f"session {session_id} not found, or not one of yours", refusal)


def list_sessions(
    db: Db, user: Actor, patient_id: int | None, *, active: bool = False
) -> list[Session]:
    """The sessions the user may see (of their patients; an admin: all), newest first; with
    ``active`` only those running or paused."""
    stmt = select(Session).order_by(Session.created_at.desc(), Session.id.desc())
    if active:
        stmt = stmt.where(Session.status.in_(ACTIVE_STATUSES))
    if patient_id is not None:
        get_patient(db, user, patient_id)
        stmt = stmt.where(Session.patient_id == patient_id)
    elif user.role != "admin":
        stmt = stmt.join(Patient, Patient.id == Session.patient_id).where(
            Patient.therapist_id == user.id
        )
    return list(db.scalars(stmt).all())


def virtual_patient_of(db: Db, row: Session) -> str | None:
    """The cohort id (e.g. ``P07``) of the session's virtual patient, if it has one."""
    prof = db.get(SimProfile, row.sim_profile_id) if row.sim_profile_id else None
    return prof.cohort_id if prof else None


def assistance_limit(s: Session) -> tuple[float, str]:
    """The session's assistance maximum and its unit (the parameter its device's report profile
    names: tau0, the force limit): what "% of max" refers to. (0, "") for a device without one."""
    from backend.devices.registry import device

    spec = device(s.device)
    name = spec.report.limit_param
    if name is None:
        return 0.0, ""
    fields = {f.name: f for f in spec.params.describe(s.task)}
    f = fields.get(name)
    value = s.params.get(name, f.default if f is not None else 0.0)
    return float(value or 0.0), f.info.unit if f is not None else ""


def highest_limit(db: Db, s: Session) -> tuple[float, str]:
    """The most assistance the device could give at any time of the session: its maximum, or
    a higher one the therapist set between trials (what an honest assistance axis runs to)."""
    from backend.devices.registry import device

    limit, unit = assistance_limit(s)
    name = device(s.device).report.limit_param
    if name is not None and limit:
        raised = db.scalar(
            select(func.max(SessionChange.new_value)).where(
                SessionChange.session_id == s.id,
                SessionChange.name == name,
                SessionChange.status == ChangeStatus.APPLIED,
            )
        )
        if raised is not None and raised > limit:
            limit = float(raised)
    return limit, unit


def public(db: Db, row: Session) -> SessionPublic:
    patient = db.get(Patient, row.patient_id)  # from the identity map after the first
    limit, unit = highest_limit(db, row)
    return SessionPublic(
        id=row.id,
        patient_id=row.patient_id,
        patient_mrn=patient.mrn if patient else "",
        patient_display_name=patient.display_name if patient else "",
        therapist_id=row.therapist_id,
        device=Device(row.device),
        task=Task(row.task),
        controller=Controller(row.controller),
        params=row.params,
        trials=row.trials,
        speed=row.speed,
        sim_profile=virtual_patient_of(db, row),
        patient_sim_profile=patient.sim_profile if patient else None,
        assistance_max=limit or None,
        assistance_unit=unit,
        seed=row.seed,
        status=SessionStatus(row.status),
        status_reason=row.status_reason,
        controller_version=row.controller_version,
        params_hash=row.params_hash,
        sim_model_version=row.sim_model_version,
        created_at=row.created_at,
        started_at=row.started_at,
        ended_at=row.ended_at,
    )


class SessionNotActiveError(ValueError):
    """The session is not running or paused: nothing of it can change now."""


def ask_setting_change(
    db: Db, user: Actor, row: Session, data: SettingChangeCreate
) -> SessionChange:
    """Store a setting change for the trials to come (checked as a new session's setting would
    be: the device must declare it changeable between trials, the value within its bounds);
    the caller hands it to the session's loop. Raises :class:`InvalidSessionError` (the
    setting) or :class:`SessionNotActiveError`."""
    from backend.devices.registry import device
    from backend.vocabulary.declare import ProtocolError

    if row.status == SessionStatus.CONFIGURED:
        raise SessionNotActiveError(
            f"session {row.id} has not started: its settings change between trials once it runs"
        )
    if row.status not in ACTIVE_STATUSES:
        raise SessionNotActiveError(
            f"session {row.id} is {SessionStatus(row.status).words}: its settings no longer change"
        )
    spec = device(row.device)
    try:
        params = spec.params.parse(row.task, row.params, trials=row.trials)
        new = params.changed(row.task, data.name, data.value, trials=row.trials)
    except ProtocolError as exc:
        raise InvalidSessionError(str(exc)) from None
    change = SessionChange(
        session_id=row.id,
        name=data.name,
        new_value=float(getattr(new, data.name)),
        requested_by_id=user.id,
    )
    db.add(change)
    db.flush()
    return change


def refuse_change(change: SessionChange, reason: str) -> None:
    change.status = ChangeStatus.REFUSED
    change.reason = reason[:500]


def _change_words(c: SessionChange, unit: str, session_active: bool) -> tuple[str, str]:
    """(status, words): a change still waiting when its session has ended was never taken."""
    status = c.status
    if status == ChangeStatus.ASKED and not session_active:
        status = ChangeStatus.NOT_APPLIED
    value = f"{c.new_value:g} {unit}".strip()
    match status:
        case ChangeStatus.APPLIED:
            before = f"{c.old_value:g} {unit}".strip() if c.old_value is not None else "?"
            return status, f"{before} → {value} from trial {c.from_trial}"
        case ChangeStatus.REFUSED:
            return status, f"{value} refused: {c.reason or 'no reason given'}"
        case ChangeStatus.NOT_APPLIED:
            return status, f"{value} not applied: the session ended before the trial did"
        case ChangeStatus.REPLACED:
            return status, (
                f"{value} replaced by a later change before trial {c.from_trial} began "
                "(it never held)"
            )
    return status, f"{value} from the next trial (once the trial under way has ended)"


def change_public(
    db: Db, row: Session, c: SessionChange, infos: dict[str, ParamInfo] | None = None
) -> SessionChangePublic:
    """One setting change of a session, in words."""
    from backend.devices.registry import device

    if infos is None:
        infos = device(row.device).params.infos(row.task)
    info = infos.get(c.name)
    unit = info.unit if info is not None else ""
    status, words = _change_words(c, unit, row.status in ACTIVE_STATUSES)
    who = db.get(User, c.requested_by_id)
    return SessionChangePublic(
        id=c.id,
        session_id=row.id,
        name=c.name,
        label=info.label if info is not None else c.name,
        unit=unit,
        old_value=c.old_value,
        new_value=c.new_value,
        status=status,  # type: ignore[arg-type]
        words=words,
        reason=c.reason,
        from_trial=c.from_trial,
        t_s=c.t_s,
        requested_by=(who.full_name or who.email) if who is not None else "",
        requested_at=c.requested_at,
        applied_at=c.applied_at,
    )


def list_changes(db: Db, row: Session) -> list[SessionChangePublic]:
    """The setting changes of a session, oldest first, in words."""
    from backend.devices.registry import device

    infos = device(row.device).params.infos(row.task)
    rows = db.scalars(
        select(SessionChange)
        .where(SessionChange.session_id == row.id)
        .order_by(SessionChange.requested_at, SessionChange.id)
    ).all()
    return [change_public(db, row, c, infos) for c in rows]
