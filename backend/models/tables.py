"""SQLAlchemy 2 ORM models (singular snake_case tables, ``_at`` timestamps, named constraints).

Tables: ``user``, ``patient``, ``sim_profile``, ``clinical_assessment``, ``session``, ``trial``,
``trial_event``, ``signal_chunk``, ``audit_event`` (docs/architecture.md, "Persistence") and
``auth_token`` (the issued bearer tokens, for revocation). Stored results carry provenance:
controller name and version, a hash of its parameters, the simulator model version and the
random seed.
"""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import fields as dataclass_fields
from datetime import UTC, datetime
from typing import Any, ClassVar

from sqlalchemy import (
    JSON,
    Boolean,
    CheckConstraint,
    ColumnElement,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Text,
    UniqueConstraint,
    and_,
    false,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship
from sqlalchemy.types import TypeDecorator

from backend.vocabulary.kinds import ChangeStatus, Controller, Device, SessionStatus, Task, values

NAMING_CONVENTION = {
    "ix": "%(column_0_label)s_idx",
    "uq": "%(table_name)s_%(column_0_name)s_key",
    "ck": "%(table_name)s_%(constraint_name)s_check",
    "fk": "%(table_name)s_%(column_0_name)s_fkey",
    "pk": "%(table_name)s_pkey",
}

ROLES = ("therapist", "admin")
SEXES = ("female", "male", "other", "unknown")
SIDES = ("left", "right", "both")
ASSESSMENTS = ("ARAT", "WMFT")
DEVICES = values(Device)
SESSION_STATUSES = values(SessionStatus)
#: a setting change during a session: asked for; taken by the loop between trials; refused by
#: the loop (its reason); never taken (the session ended before a trial ended); or replaced by
#: a later change at the same rest
CHANGE_STATUSES = values(ChangeStatus)


def utcnow() -> datetime:
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator[datetime]):
    """A timestamp stored in UTC and read back aware (SQLite keeps no zone: a naive value read
    from it is UTC, as every value written is converted to UTC first)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is None:
            return None
        return (value if value.tzinfo else value.replace(tzinfo=UTC)).astimezone(UTC)

    def process_result_value(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


def _in(column: str, values: tuple[str, ...]) -> str:
    return f"{column} IN ({', '.join(repr(v) for v in values)})"


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)
    type_annotation_map: ClassVar[dict[Any, Any]] = {
        dict[str, Any]: JSON,
        datetime: UTCDateTime(),
    }


class User(Base):
    __tablename__ = "user"
    __table_args__ = (CheckConstraint(_in("role", ROLES), name="role"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    email: Mapped[str] = mapped_column(String(254), unique=True)
    full_name: Mapped[str] = mapped_column(String(200))
    role: Mapped[str] = mapped_column(String(20))
    hashed_password: Mapped[str] = mapped_column(String(255))
    is_active: Mapped[bool] = mapped_column(Boolean, default=True)
    #: the password was set by an admin (a new account, a reset): the user must choose their own
    must_change_password: Mapped[bool] = mapped_column(
        Boolean, default=False, server_default=false()
    )
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


@dataclass(frozen=True, slots=True)
class Actor:
    """Who is asking: the caller's user as their request's token look-up read it (a row's
    values, not an ORM object: no unit of work to build for each request, and nothing a route
    could change by mistake). What the routes and the services read of the
    caller; one that changes the caller's own record (a password) loads the :class:`User`."""

    id: int
    email: str
    full_name: str
    role: str
    is_active: bool
    must_change_password: bool

    @classmethod
    def of(cls, user: User) -> Actor:
        """A user's record as the caller (the command line's and the demo's own)."""
        return cls(*(getattr(user, c.name) for c in ACTOR_COLUMNS))


#: the ``user`` columns an :class:`Actor` is read from, in its fields' order
ACTOR_COLUMNS = tuple(User.__table__.c[f.name] for f in dataclass_fields(Actor))


class Patient(Base):
    __tablename__ = "patient"
    __table_args__ = (
        CheckConstraint(_in("sex", SEXES), name="sex"),
        CheckConstraint(_in("affected_side", SIDES), name="affected_side"),
        CheckConstraint("birth_year BETWEEN 1900 AND 2100", name="birth_year"),
        CheckConstraint("weight_kg > 0 AND weight_kg < 400", name="weight_kg"),
        CheckConstraint("height_cm > 0 AND height_cm < 260", name="height_cm"),
        CheckConstraint("onset_months >= 0", name="onset_months"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    mrn: Mapped[str] = mapped_column(String(64), unique=True)
    display_name: Mapped[str] = mapped_column(String(200))
    birth_year: Mapped[int] = mapped_column(Integer)
    sex: Mapped[str] = mapped_column(String(10))
    weight_kg: Mapped[float] = mapped_column(Float)
    height_cm: Mapped[float] = mapped_column(Float)
    affected_side: Mapped[str] = mapped_column(String(10))
    diagnosis: Mapped[str] = mapped_column(Text, default="")
    onset_months: Mapped[int] = mapped_column(Integer, default=0)
    #: the virtual patient (cohort id) the simulation plays for this patient
    sim_profile: Mapped[str | None] = mapped_column(String(16), default=None)
    therapist_id: Mapped[int] = mapped_column(ForeignKey("user.id"), index=True)
    archived_at: Mapped[datetime | None] = mapped_column(default=None)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)

    therapist: Mapped[User] = relationship()
    assessments: Mapped[list[ClinicalAssessment]] = relationship(back_populates="patient")
    sessions: Mapped[list[Session]] = relationship(back_populates="patient")


class SimProfile(Base):
    """A virtual patient's impairment parameters (a cohort entry such as ``P07``)."""

    __tablename__ = "sim_profile"

    id: Mapped[int] = mapped_column(primary_key=True)
    cohort_id: Mapped[str] = mapped_column(String(16), unique=True)
    parameters: Mapped[dict[str, Any]] = mapped_column(JSON)
    description: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class ClinicalAssessment(Base):
    __tablename__ = "clinical_assessment"
    __table_args__ = (
        CheckConstraint(_in("instrument", ASSESSMENTS), name="instrument"),
        CheckConstraint("score >= 0", name="score"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patient.id"), index=True)
    instrument: Mapped[str] = mapped_column(String(10))
    score: Mapped[float] = mapped_column(Float)
    assessed_at: Mapped[datetime]
    assessor_id: Mapped[int] = mapped_column(ForeignKey("user.id"))
    notes: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    #: a correction names the entry it replaces; that entry keeps its values, marked superseded
    replaces_id: Mapped[int | None] = mapped_column(
        ForeignKey("clinical_assessment.id"), default=None
    )
    superseded_at: Mapped[datetime | None] = mapped_column(default=None)
    superseded_by_id: Mapped[int | None] = mapped_column(ForeignKey("user.id"), default=None)
    #: a voided entry keeps its values: who voided it, when and why
    voided_at: Mapped[datetime | None] = mapped_column(default=None)
    voided_by_id: Mapped[int | None] = mapped_column(ForeignKey("user.id"), default=None)
    void_reason: Mapped[str | None] = mapped_column(Text, default=None)

    patient: Mapped[Patient] = relationship(back_populates="assessments")

    @classmethod
    def in_force(cls) -> ColumnElement[bool]:
        """The entries in force: neither replaced by a correction nor voided."""
        return and_(cls.superseded_at.is_(None), cls.voided_at.is_(None))


class Session(Base):
    """A configured or played therapy session, with the provenance of what produced it."""

    __tablename__ = "session"
    __table_args__ = (
        CheckConstraint(_in("status", SESSION_STATUSES), name="status"),
        CheckConstraint(_in("device", DEVICES), name="device"),
        CheckConstraint(_in("task", values(Task)), name="task"),
        CheckConstraint(_in("controller", values(Controller)), name="controller"),
        CheckConstraint("trials >= 1", name="trials"),
        Index("session_patient_created_idx", "patient_id", "created_at"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patient.id"))
    therapist_id: Mapped[int] = mapped_column(ForeignKey("user.id"))
    device: Mapped[str] = mapped_column(String(20))
    task: Mapped[str] = mapped_column(String(30))
    controller: Mapped[str] = mapped_column(String(20))
    params: Mapped[dict[str, Any]] = mapped_column(JSON)
    trials: Mapped[int] = mapped_column(Integer)
    speed: Mapped[str] = mapped_column(String(30))
    sim_profile_id: Mapped[int | None] = mapped_column(ForeignKey("sim_profile.id"))
    status: Mapped[str] = mapped_column(String(20), default="configured")
    status_reason: Mapped[str | None] = mapped_column(Text, default=None)
    seed: Mapped[int] = mapped_column(Integer, default=0)
    controller_version: Mapped[str] = mapped_column(String(20))
    params_hash: Mapped[str] = mapped_column(String(64))
    sim_model_version: Mapped[str] = mapped_column(String(20))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(default=None)
    ended_at: Mapped[datetime | None] = mapped_column(default=None)

    patient: Mapped[Patient] = relationship(back_populates="sessions")
    trial_rows: Mapped[list[Trial]] = relationship(back_populates="session", order_by="Trial.index")


class Trial(Base):
    """One trial (or lap) and its device's result, with provenance.

    ``measures`` holds the fields of the device's result class (``backend.sim.results``: the
    registry's ``DeviceSpec.result``), under the same names; it stays empty while the trial is in
    progress (its signals are stored as they come, so a crash keeps them)."""

    __tablename__ = "trial"
    __table_args__ = (
        UniqueConstraint("session_id", "index", name="trial_session_index_key"),
        CheckConstraint(_in("device", DEVICES), name="device"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("session.id", ondelete="CASCADE"))
    index: Mapped[int] = mapped_column(Integer)
    device: Mapped[str] = mapped_column(String(20))
    kind: Mapped[str] = mapped_column(String(20))
    completed: Mapped[bool | None] = mapped_column(Boolean)
    measures: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    t_start_s: Mapped[float] = mapped_column(Float)
    controller: Mapped[str] = mapped_column(String(20))
    controller_version: Mapped[str] = mapped_column(String(20))
    params_hash: Mapped[str] = mapped_column(String(64))
    sim_model_version: Mapped[str] = mapped_column(String(20))
    seed: Mapped[int] = mapped_column(Integer)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)

    session: Mapped[Session] = relationship(back_populates="trial_rows")
    events: Mapped[list[TrialEvent]] = relationship(back_populates="trial", order_by="TrialEvent.t")


class TrialEvent(Base):
    """An automaton transition (time in session seconds, the Table 5 guard label)."""

    __tablename__ = "trial_event"

    id: Mapped[int] = mapped_column(primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trial.id", ondelete="CASCADE"), index=True)
    t: Mapped[float] = mapped_column(Float)
    from_state: Mapped[str] = mapped_column(String(4))
    to_state: Mapped[str] = mapped_column(String(4))
    eps: Mapped[str] = mapped_column(String(10))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)

    trial: Mapped[Trial] = relationship(back_populates="events")


class SessionChange(Base):
    """A setting the therapist changed during a session for the trials to come (the maximum
    assistance): who asked and when, the value before and after, and from which trial it held
    once the loop took it between trials (``t_s``: the session's time then)."""

    __tablename__ = "session_change"
    __table_args__ = (CheckConstraint(_in("status", CHANGE_STATUSES), name="status"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(
        ForeignKey("session.id", ondelete="CASCADE"), index=True
    )
    name: Mapped[str] = mapped_column(String(40))
    old_value: Mapped[float | None] = mapped_column(Float, default=None)
    new_value: Mapped[float] = mapped_column(Float)
    status: Mapped[str] = mapped_column(String(20), default=ChangeStatus.ASKED.value)
    reason: Mapped[str | None] = mapped_column(Text, default=None)
    from_trial: Mapped[int | None] = mapped_column(Integer, default=None)
    t_s: Mapped[float | None] = mapped_column(Float, default=None)
    requested_by_id: Mapped[int] = mapped_column(ForeignKey("user.id"))
    requested_at: Mapped[datetime] = mapped_column(default=utcnow)
    applied_at: Mapped[datetime | None] = mapped_column(default=None)


class SignalChunk(Base):
    """~100 ms of full-rate signals of one trial, columnar and compressed
    (``backend.sim.signal_codec``)."""

    __tablename__ = "signal_chunk"
    __table_args__ = (UniqueConstraint("trial_id", "seq", name="signal_chunk_trial_seq_key"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trial.id", ondelete="CASCADE"))
    seq: Mapped[int] = mapped_column(Integer)
    t_start: Mapped[float] = mapped_column(Float)
    t_end: Mapped[float] = mapped_column(Float)
    n_samples: Mapped[int] = mapped_column(Integer)
    columns: Mapped[str] = mapped_column(Text)
    data: Mapped[bytes] = mapped_column(LargeBinary)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class AuditEvent(Base):
    """Who did what, when, with which outcome and from where. Append-only (database triggers)
    and hash-chained: ids, times and hashes are given when the row is flushed."""

    __tablename__ = "audit_event"

    id: Mapped[int] = mapped_column(primary_key=True)
    at: Mapped[datetime] = mapped_column(default=utcnow, index=True)
    user_id: Mapped[int | None] = mapped_column(ForeignKey("user.id"))
    action: Mapped[str] = mapped_column(String(50))
    resource_type: Mapped[str] = mapped_column(String(30))
    resource_id: Mapped[str | None] = mapped_column(String(64))
    outcome: Mapped[str] = mapped_column(String(20))
    client_addr: Mapped[str | None] = mapped_column(String(64))
    detail: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    #: the hash chain (backend.models.audit_chain): the previous row's row_hash (64 zeros for
    #: the first row) and the SHA-256 of this row's fields and prev_hash
    prev_hash: Mapped[str] = mapped_column(String(64))
    row_hash: Mapped[str] = mapped_column(String(64))


class AuthToken(Base):
    """A bearer token issued at log-in, by its ``jti``: the API accepts a token only while its
    row exists, is not revoked and has not expired (one lookup on the unique ``jti``). Logging
    out revokes one; deactivating a user or changing their role or password revokes all theirs.
    Expired rows are purged at log-in."""

    __tablename__ = "auth_token"

    id: Mapped[int] = mapped_column(primary_key=True)
    jti: Mapped[str] = mapped_column(String(64), unique=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("user.id", ondelete="CASCADE"), index=True)
    issued_at: Mapped[datetime] = mapped_column(default=utcnow)
    expires_at: Mapped[datetime] = mapped_column(index=True)
    revoked_at: Mapped[datetime | None] = mapped_column(default=None)
    revoked_reason: Mapped[str | None] = mapped_column(String(30), default=None)
