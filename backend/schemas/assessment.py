"""Therapist-entered clinical assessments: ARAT (0-57) and WMFT functional ability (0-75)."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Literal

from pydantic import BaseModel, BeforeValidator, Field, model_validator

from backend.schemas.common import InputModel

MAX_SCORE = {"ARAT": 57.0, "WMFT": 75.0}


def _iso_text(v: object) -> object:
    """A timestamp is ISO 8601 text (pydantic would also read a number as Unix seconds)."""
    if not isinstance(v, str | datetime):
        raise ValueError("assessed_at must be an ISO 8601 date and time, e.g. 2026-01-05T10:00Z")
    return v


class _AssessmentIn(InputModel):
    assessed_at: Annotated[datetime, BeforeValidator(_iso_text)] = Field(
        description="when it was assessed (not in the future)"
    )
    notes: str = Field(default="", max_length=2000)

    @model_validator(mode="after")
    def _not_in_future(self) -> _AssessmentIn:
        when = self.assessed_at if self.assessed_at.tzinfo else self.assessed_at.replace(tzinfo=UTC)
        if when > datetime.now(UTC):
            raise ValueError("assessed_at is in the future")
        return self


class AratCreate(_AssessmentIn):
    instrument: Literal["ARAT"]
    score: float = Field(ge=0, le=MAX_SCORE["ARAT"], description="ARAT: 0-57")


class WmftCreate(_AssessmentIn):
    instrument: Literal["WMFT"]
    score: float = Field(ge=0, le=MAX_SCORE["WMFT"], description="WMFT functional ability: 0-75")


#: an assessment as entered: its score's range is the instrument's (in the schema too)
AssessmentCreate = Annotated[AratCreate | WmftCreate, Field(discriminator="instrument")]


class AssessmentPublic(BaseModel):
    id: int
    patient_id: int
    instrument: str
    score: float
    max_score: float
    assessed_at: datetime
    assessor_id: int
    notes: str
