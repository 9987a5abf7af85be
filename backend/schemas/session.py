"""Session schemas: the validated configuration a therapist submits, and what the API returns."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, Field

from backend.schemas.common import MAX_ID, InputModel
from backend.vocabulary.kinds import (
    SPEED_FACTOR_MAX,
    SPEED_FACTOR_MIN,
    ChangeStatus,
    CohortId,
    Controller,
    Device,
    SessionStatus,
    Task,
)


class SessionCreate(InputModel):
    patient_id: int = Field(ge=1, le=MAX_ID)
    device: Device
    task: Task
    controller: Controller
    params: dict[str, Any] = Field(
        default_factory=dict,
        description="controller and protocol settings; defaults "
        "fill what is absent, unknown keys are refused",
    )
    trials: int | None = Field(
        default=None, ge=1, le=100, description="default 10 (T1 + 9); six laps for circle_tracking"
    )
    speed: (
        Literal["realtime", "as_fast_as_possible"]
        | Annotated[float, Field(ge=SPEED_FACTOR_MIN, le=SPEED_FACTOR_MAX, strict=True)]
    ) = Field(
        default="realtime",
        description="realtime, as_fast_as_possible, or a factor of real time (a JSON number "
        f"from {SPEED_FACTOR_MIN:g} to {SPEED_FACTOR_MAX:g}; 2 runs twice as fast)",
    )
    sim_profile: CohortId | None = Field(
        default=None,
        description="the virtual patient, a cohort id (P07, S01); default: the patient's own "
        "simulated profile",
    )
    seed: int = Field(default=0, ge=0, le=2**31 - 1)


class SessionPublic(BaseModel):
    id: int
    patient_id: int
    patient_mrn: str = Field(description="the patient's medical record number")
    patient_display_name: str = Field(description="the patient's name or initials")
    therapist_id: int
    device: Device
    task: Task
    controller: Controller
    params: dict[str, Any]
    trials: int
    speed: str
    sim_profile: str | None
    patient_sim_profile: str | None = Field(
        description="the patient's own simulated profile now (another than sim_profile: the "
        "session was run with a different virtual patient)"
    )
    assistance_max: float | None = Field(
        description="the most assistance the session could give (tau0, the force limit), or "
        'the highest maximum the therapist set between trials; a trial\'s "% of max" is of '
        "the maximum in force for it"
    )
    assistance_unit: str = Field(description="the unit of assistance_max: N·m, N")
    seed: int
    status: SessionStatus
    status_reason: str | None
    controller_version: str
    params_hash: str
    sim_model_version: str
    created_at: datetime
    started_at: datetime | None
    ended_at: datetime | None


class SettingChangeCreate(InputModel):
    """A setting changed for the trials still to come (the maximum assistance): the loop takes
    it once the trial under way, if any, has ended."""

    name: str = Field(
        min_length=1,
        max_length=40,
        description="a parameter the device declares as changeable between trials (tau0)",
    )
    value: float = Field(
        strict=True, allow_inf_nan=False, description="the new value, in the API's unit"
    )


class SessionChangePublic(BaseModel):
    """A setting the therapist changed during the session, and what became of it."""

    id: int
    session_id: int
    name: str
    label: str = Field(description="the setting in a therapist's words")
    unit: str
    old_value: float | None = Field(description="its value before (once applied)")
    new_value: float
    status: ChangeStatus = Field(
        description="asked: waits for the trial under way to end; applied: holds from "
        "from_trial on; refused: see reason; not_applied: the session ended first; replaced: "
        "a later change at the same rest took its place (it never held)"
    )
    words: str = Field(description="what became of it, in words")
    reason: str | None
    from_trial: int | None = Field(description="the first trial it holds for")
    t_s: float | None = Field(description="the session's time when it was taken (s)")
    requested_by: str = Field(description="who changed it (name, else e-mail)")
    requested_at: datetime
    applied_at: datetime | None
