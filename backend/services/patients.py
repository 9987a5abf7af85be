"""Patients: visibility per therapist (admins see all), search, create, update, archive."""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Select, String, bindparam, func, or_, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session as Db

from backend.core.db import AnySelect
from backend.models import Actor, ClinicalAssessment, Patient, Session, User, utcnow
from backend.schemas.patient import PatientCreate, PatientPublic, PatientUpdate
from backend.services.errors import ConflictError, ForbiddenError, NotFoundError, Refusal
from backend.vocabulary.kinds import SessionStatus

_FIELDS = (
    "id",
    "mrn",
    "display_name",
    "birth_year",
    "sex",
    "weight_kg",
    "height_cm",
    "affected_side",
    "diagnosis",
    "onset_months",
    "sim_profile",
    "therapist_id",
)


#: what an update may clear with null
NULLABLE = frozenset({"sim_profile"})


#: a patient as the list reads it: the public columns (a row each, no ORM object to build),
#: and how many match in all (a window over the whole result: one query for the page and its
#: count)
def _latest_arat(column: Any) -> Any:
    """The patient's latest ARAT in force (its ``column``), a column of the patient's own row."""
    return (
        select(column)
        .where(
            ClinicalAssessment.patient_id == Patient.id,
            ClinicalAssessment.instrument == "ARAT",
            ClinicalAssessment.in_force(),
        )
        .order_by(ClinicalAssessment.assessed_at.desc(), ClinicalAssessment.id.desc())
        .limit(1)
        .correlate(Patient)
        .scalar_subquery()
    )


#: a page's rows: the patient's fields, the latest ARAT (for the glance: in the page's own query,
#: by the database, not a second query with an IN of the page's ids) and the count of matches
_LISTED = select(
    *(getattr(Patient, f) for f in _FIELDS),
    Patient.archived_at,
    _latest_arat(ClinicalAssessment.score).label("latest_arat"),
    _latest_arat(ClinicalAssessment.assessed_at).label("latest_arat_at"),
    func.count().over().label("total"),
)
PatientColumns = Mapping[Any, Any]


def public_fields(p: PatientColumns) -> dict[str, object]:
    """The stored patient's public fields (:class:`PatientPublic`'s), as a dict."""
    data: dict[str, object] = {f: p[f] for f in _FIELDS}
    data["archived"] = p["archived_at"] is not None
    return data


def public(p: Patient) -> PatientPublic:
    columns = {f: getattr(p, f) for f in (*_FIELDS, "archived_at")}
    return PatientPublic.model_validate(public_fields(columns))


def _visible(user: Actor, stmt: AnySelect) -> AnySelect:
    """``stmt`` narrowed to the patients ``user`` may see."""
    if user.role != "admin":
        stmt = stmt.where(Patient.therapist_id == user.id)
    return stmt


def get_patient(db: Db, user: Actor, patient_id: int) -> Patient:
    p = db.scalar(_visible(user, select(Patient)).where(Patient.id == patient_id))
    if p is None:  # another therapist's patient answers exactly like a missing one
        exists = db.get(Patient, patient_id) is not None
        refusal = Refusal(
            user.id, "patient", str(patient_id), {"patient_id": patient_id, "exists": exists}
        )
        raise NotFoundError(f"patient {patient_id} not found, or not one of yours", refusal)
    return p


def get_writable_patient(db: Db, user: Actor, patient_id: int) -> Patient:
    """The patient, for a change: an archived record is read-only until an admin restores it."""
    p = get_patient(db, user, patient_id)
    if p.archived_at is not None:
        raise ConflictError(
            f"patient {p.mrn} is archived: its record is read-only until an admin restores it"
        )
    return p


def search_term(q: str) -> str:
    """What a search for ``q`` looks for (in MRNs and names, case-insensitively)."""
    return q.strip().lower()


def search_hash(q: str) -> str:
    """The SHA-256 (hex) of :func:`search_term`: what the audit trail keeps of a search."""
    return hashlib.sha256(search_term(q).encode()).hexdigest()


@functools.cache
def _listing(
    admin: bool, include_archived: bool, search: bool
) -> tuple[Select[Any], Select[Any], Select[Any]]:
    """The page's statements of one kind, built once: what matches, its page in order, and
    the ids of that page (their values bound at each call: the therapist's ``user_id``, the
    search's ``pattern``, ``limit`` and ``offset``). Building a statement costs more than
    running one (bench/README.md, "Where a read's CPU goes")."""
    stmt = _LISTED
    if not admin:
        stmt = stmt.where(Patient.therapist_id == bindparam("user_id"))
    if not include_archived:
        stmt = stmt.where(Patient.archived_at.is_(None))
    if search:
        pattern = bindparam("pattern", type_=String())
        stmt = stmt.where(
            or_(
                func.lower(Patient.mrn).like(pattern, escape=_ESCAPE),
                func.lower(Patient.display_name).like(pattern, escape=_ESCAPE),
            )
        )
    page = (
        stmt.order_by(Patient.display_name, Patient.id)
        .limit(bindparam("limit"))
        .offset(bindparam("offset"))
    )
    return stmt, page, page.with_only_columns(Patient.id)


_ESCAPE = "/"


def _pattern(q: str) -> str:
    """A LIKE pattern that finds ``q``'s search term anywhere, its ``%`` and ``_`` as
    themselves, not as wildcards."""
    term = search_term(q)
    for c in (_ESCAPE, "%", "_"):
        term = term.replace(c, _ESCAPE + c)
    return f"%{term}%"


@dataclass(frozen=True)
class PatientPage:
    """A page of patients: its rows, how many match in all, and the statement of its ids with
    the values it runs with (for what a page shows beside each patient, in one query:
    ``Session.patient_id.in_(ids)``, no list of ids to send back)."""

    rows: Sequence[PatientColumns]
    total: int
    ids: Select[Any]
    values: Mapping[str, object]


def list_patients(
    db: Db, user: Actor, q: str | None, limit: int, offset: int, include_archived: bool = False
) -> PatientPage:
    """A page of the patients the user may see, by name, and how many match in all."""
    search = q is not None and bool(q.strip())
    matching, page, ids = _listing(user.role == "admin", include_archived, search)
    values: dict[str, object] = {"user_id": user.id, "limit": limit, "offset": offset}
    if q is not None and search:
        values["pattern"] = _pattern(q)
    rows = db.connection().execute(page, values).mappings().all()
    if rows:
        return PatientPage(rows, int(rows[0]["total"]), ids, values)
    if offset == 0:
        return PatientPage(rows, 0, ids, values)
    # a page past the end: the count on its own
    total = db.scalar(select(func.count()).select_from(matching.subquery()), values) or 0
    return PatientPage(rows, int(total), ids, values)


def _check_therapist(db: Db, user: Actor, therapist_id: int) -> None:
    if user.role != "admin" and therapist_id != user.id:
        raise ConflictError("a therapist can only assign patients to themself")
    t = db.get(User, therapist_id)
    if t is None or not t.is_active:
        raise ConflictError(f"no active user {therapist_id} to assign the patient to")


def create_patient(db: Db, user: Actor, data: PatientCreate) -> Patient:
    therapist_id = data.therapist_id or user.id
    _check_therapist(db, user, therapist_id)
    fields = data.model_dump(exclude={"therapist_id"})
    p = Patient(**fields, therapist_id=therapist_id)
    db.add(p)
    try:
        db.flush()
    except IntegrityError:
        db.rollback()
        raise ConflictError(f"a patient with MRN {data.mrn} exists already") from None
    return p


def update_patient(db: Db, user: Actor, patient_id: int, data: PatientUpdate) -> Patient:
    p = get_writable_patient(db, user, patient_id)
    changes = data.model_dump(exclude_unset=True)
    if "therapist_id" in changes:
        if changes["therapist_id"] is None:
            raise ConflictError("therapist_id cannot be empty")
        _check_therapist(db, user, changes["therapist_id"])
        sid = _active_session(db, p.id)
        if changes["therapist_id"] != p.therapist_id and sid is not None:
            # the therapist at the arm would lose the session, and its emergency stop, mid-run
            raise ConflictError(
                f"the patient's session {sid} is running: handing the patient to another "
                "therapist would take its emergency stop from the one running it; end the "
                "session first"
            )
    for k, v in changes.items():
        if v is None and k not in NULLABLE:
            raise ConflictError(f"{k} cannot be empty")
        setattr(p, k, v)
    db.flush()
    return p


def _active_session(db: Db, patient_id: int) -> int | None:
    """The id of the patient's session that is running or paused, if any."""
    active = tuple(s.value for s in SessionStatus if s.active)
    sid = db.scalar(
        select(Session.id)
        .where(Session.patient_id == patient_id, Session.status.in_(active))
        .order_by(Session.id)
        .limit(1)
    )
    return int(sid) if sid is not None else None


def archive_patient(db: Db, user: Actor, patient_id: int) -> Patient:
    p = get_patient(db, user, patient_id)
    if _active_session(db, p.id) is not None:
        raise ConflictError("the patient has a running session: stop it first")
    if p.archived_at is None:
        p.archived_at = utcnow()
    db.flush()
    return p


def restore_patient(db: Db, user: Actor, patient_id: int) -> Patient:
    """An archived record made active again (admins only)."""
    p = get_patient(db, user, patient_id)
    if user.role != "admin":
        raise ForbiddenError("only an admin can restore an archived patient")
    p.archived_at = None
    db.flush()
    return p
