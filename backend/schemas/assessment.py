"""Therapist-entered clinical assessments: ARAT (0-57) and WMFT functional ability (0-75)."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Literal

from pydantic import BaseModel, Field, model_validator

from backend.schemas.common import InputModel

MAX_SCORE = {"ARAT": 57.0, "WMFT": 75.0}


class AssessmentCreate(InputModel):
    instrument: Literal["ARAT", "WMFT"]
    score: float = Field(ge=0, le=75, description="ARAT 0-57; WMFT functional ability scale 0-75")
    assessed_at: datetime
    notes: str = Field(default="", max_length=2000)

    @model_validator(mode="after")
    def _in_range(self) -> AssessmentCreate:
        top = MAX_SCORE[self.instrument]
        if self.score > top:
            raise ValueError(f"{self.instrument} scores run from 0 to {top:g}")
        when = self.assessed_at if self.assessed_at.tzinfo else self.assessed_at.replace(tzinfo=UTC)
        if when > datetime.now(UTC):
            raise ValueError("assessed_at is in the future")
        return self


class AssessmentPublic(BaseModel):
    id: int
    patient_id: int
    instrument: str
    score: float
    max_score: float
    assessed_at: datetime
    assessor_id: int
    notes: str
