"""Therapist-entered clinical assessments: ARAT (0-57) and WMFT functional ability (0-75)."""

from __future__ import annotations

from datetime import UTC, date, datetime, time
from typing import Annotated, Literal

from pydantic import BaseModel, BeforeValidator, Field, model_validator

from backend.schemas.common import InputModel

MAX_SCORE = {"ARAT": 57.0, "WMFT": 75.0}


def _iso_text(v: object) -> object:
    """A timestamp is ISO 8601 text (pydantic would also read a number as Unix seconds)."""
    if not isinstance(v, str | datetime):
        raise ValueError("assessed_at must be an ISO 8601 date and time, e.g. 2026-01-05T10:00Z")
    return v


#: the earliest date an assessment may carry (a date before it is a typing slip, such as
#: 0001-01-01, that no report can place on an axis)
EARLIEST = datetime(1900, 1, 1, tzinfo=UTC)


def _aware(when: datetime) -> datetime:
    return when if when.tzinfo else when.replace(tzinfo=UTC)


def accepted_date(when: datetime) -> bool:
    """Whether ``when`` is a date the API accepts for an assessment (1900 to now). A stored one
    that is not (entered before the check, or behind the app's back) is shown as it is and left
    off the charts: no axis can place it."""
    return EARLIEST <= _aware(when) <= datetime.now(UTC)


def _not_future(when: datetime) -> None:
    """An assessment's date lies between 1900 and now."""
    aware = _aware(when)
    if aware > datetime.now(UTC):
        raise ValueError("the assessment date is in the future")
    if aware < EARLIEST:
        raise ValueError("the assessment date is before 1900: check the year")


class _AssessmentIn(InputModel):
    assessed_on: date | None = Field(
        default=None, description="the day it was assessed (not in the future)"
    )
    assessed_at: Annotated[datetime, BeforeValidator(_iso_text)] | None = Field(
        default=None,
        description="when it was assessed, if a time is known (else give assessed_on)",
    )
    notes: str = Field(default="", max_length=2000)

    @model_validator(mode="after")
    def _one_date_not_in_future(self) -> _AssessmentIn:
        if self.assessed_on is None and self.assessed_at is None:
            raise ValueError("give the date of the assessment (assessed_on)")
        if self.assessed_on is not None and self.assessed_at is not None:
            raise ValueError("give assessed_on or assessed_at, not both")
        _not_future(self.when)
        return self

    @property
    def when(self) -> datetime:
        """The stored time: a day entered as a date is that day's start, UTC."""
        if self.assessed_at is not None:
            return self.assessed_at
        assert self.assessed_on is not None
        return datetime.combine(self.assessed_on, time(0, 0), tzinfo=UTC)


class AratCreate(_AssessmentIn):
    instrument: Literal["ARAT"]
    score: int = Field(ge=0, le=57, description="ARAT: a whole number of points, 0-57")


class WmftCreate(_AssessmentIn):
    instrument: Literal["WMFT"]
    score: int = Field(
        ge=0, le=75, description="WMFT functional ability: a whole number of points, 0-75"
    )


#: an assessment as entered: its score's range is the instrument's (in the schema too)
AssessmentCreate = Annotated[AratCreate | WmftCreate, Field(discriminator="instrument")]


class AssessmentCorrection(InputModel):
    """A corrected entry: it replaces the one named in the path, which is kept, marked
    superseded. The score is checked against the original's instrument."""

    score: int = Field(ge=0, le=75, description="the corrected score (the instrument's range)")
    assessed_on: date | None = Field(default=None, description="default: the original's day")
    notes: str | None = Field(default=None, max_length=2000, description="default: unchanged")
    reason: str = Field(min_length=3, max_length=500, description="why it is corrected")

    @model_validator(mode="after")
    def _day_not_in_future(self) -> AssessmentCorrection:
        if self.assessed_on is not None:
            _not_future(datetime.combine(self.assessed_on, time(0, 0), tzinfo=UTC))
        return self


class AssessmentVoid(InputModel):
    reason: str = Field(min_length=3, max_length=500, description="why the entry is void")


AssessmentStatus = Literal["current", "corrected", "voided"]


class AssessmentPublic(BaseModel):
    id: int
    patient_id: int
    instrument: str
    score: float
    max_score: float
    assessed_at: datetime
    assessed_on: date = Field(description="the day it was assessed")
    assessor_id: int
    notes: str
    status: AssessmentStatus = Field(
        description="current; corrected (replaced by a later entry, kept); voided (kept)"
    )
    replaces_id: int | None = Field(description="the entry this one corrects")
    superseded_at: datetime | None
    superseded_by_id: int | None
    voided_at: datetime | None
    voided_by_id: int | None
    void_reason: str | None
