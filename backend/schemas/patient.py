"""Patient schemas (pydantic v2): create, update, public."""

from __future__ import annotations

from datetime import UTC, date, datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from backend.schemas.common import MAX_ID, InputModel
from backend.vocabulary.kinds import CohortId, SessionStatus, Severity

Sex = Literal["female", "male", "other", "unknown"]
Side = Literal["left", "right", "both"]


#: the schema's bound (a service running across New Year still refuses a future year below)
_THIS_YEAR = datetime.now(UTC).year


def _past_year(v: int) -> int:
    if v > datetime.now(UTC).year:
        raise ValueError("birth_year is in the future")
    return v


#: the simulated profile's field (the virtual patient that stands in for this patient)
_PROFILE = Field(
    default=None,
    description="the virtual patient the simulation plays for this patient (a cohort id: P07, "
    "S01); a new session preselects it",
)


class PatientFields(BaseModel):
    """A patient's fields, declared once for what is sent (:class:`PatientCreate`, checked as
    every request body is) and what is answered (:class:`PatientPublic`, read from stored rows
    without a request body's checks)."""

    mrn: str = Field(
        min_length=3,
        max_length=64,
        pattern=r"^[A-Za-z0-9][A-Za-z0-9\-_/.]*$",
        description="medical record number",
    )
    display_name: str = Field(min_length=1, max_length=200, description="name or initials")
    birth_year: int = Field(ge=1900, le=_THIS_YEAR, description="year of birth")
    sex: Sex
    weight_kg: float = Field(ge=20, le=300, description="kg")
    height_cm: float = Field(ge=100, le=230, description="cm")
    affected_side: Side
    diagnosis: str = Field(default="", max_length=2000)
    onset_months: int = Field(default=0, ge=0, le=600, description="months since onset")
    sim_profile: CohortId | None = _PROFILE


class PatientBase(InputModel, PatientFields):
    """A patient's fields as a request sends them."""

    @field_validator("birth_year")
    @classmethod
    def _not_in_future(cls, v: int) -> int:
        return _past_year(v)


class PatientCreate(PatientBase):
    therapist_id: int | None = Field(
        default=None, ge=1, le=MAX_ID, description="default: the creating therapist"
    )


class PatientUpdate(InputModel):
    display_name: str | None = Field(default=None, min_length=1, max_length=200)
    birth_year: int | None = Field(default=None, ge=1900, le=_THIS_YEAR)
    sex: Sex | None = None
    weight_kg: float | None = Field(default=None, ge=20, le=300)
    height_cm: float | None = Field(default=None, ge=100, le=230)
    affected_side: Side | None = None
    diagnosis: str | None = Field(default=None, max_length=2000)
    onset_months: int | None = Field(default=None, ge=0, le=600)
    therapist_id: int | None = Field(default=None, ge=1, le=MAX_ID)
    sim_profile: CohortId | None = _PROFILE

    @field_validator("birth_year")
    @classmethod
    def _not_in_future(cls, v: int | None) -> int | None:
        return None if v is None else _past_year(v)


class PatientPublic(PatientFields):
    model_config = ConfigDict(from_attributes=True, extra="forbid")

    id: int
    therapist_id: int
    archived: bool


class SessionPointPublic(BaseModel):
    """One session on the patient's progress by date."""

    model_config = ConfigDict(from_attributes=True)

    session_id: int
    when: datetime = Field(description="when it started (or was created, if it never started)")
    device: str
    task: str
    status: SessionStatus
    headline: str | None = Field(description="the measure followed: functional ability, ...")
    headline_unit: str = Field(description='its unit or scale: "0-4", "mm"')
    headline_mean: float | None = Field(description="its mean over the session's scored trials")
    assistance_pct: float | None = Field(
        description="mean assistance of the assisted trials, % of the session's maximum"
    )
    trials_done: int = Field(description="trials (laps) finished, whether completed or not")
    trials_completed: int = Field(description="of those finished, the ones that completed the task")
    trials_cut_short: int = Field(description="trials a stop ended before they finished")
    trials_planned: int
    swinging: bool = Field(
        default=False,
        description="its assisted trials swung between good and poor from one to the next: "
        "the assistance did not settle (the results page says so in amber)",
    )


class PatientGlancePublic(BaseModel):
    """A patient at a glance: the latest ARAT, the latest session, a severity (derived: the
    latest ARAT, else the latest session's mean score; the page's help says how)."""

    model_config = ConfigDict(from_attributes=True)

    latest_arat: float | None
    latest_arat_date: date | None
    latest_session: SessionPointPublic | None = Field(description="the latest session with trials")
    latest_session_date: datetime | None = Field(description="the latest session of any kind")
    severity: Severity | None
    severity_basis: str | None = Field(description="what the severity was derived from")
    severity_source: Literal["ARAT", "sessions"] | None = Field(
        description="the latest ARAT, or (none entered) the latest session's functional ability"
    )


class PatientListItem(PatientPublic):
    glance: PatientGlancePublic


class PatientProgressPublic(BaseModel):
    """Progress by session date: one point per session, and the glance."""

    patient_id: int
    sessions: list[SessionPointPublic]
    glance: PatientGlancePublic


class PatientList(BaseModel):
    items: list[PatientListItem]
    total: int
    limit: int
    offset: int
