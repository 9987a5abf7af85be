"""The settings a new session offers per task, with the papers' defaults and allowed ranges."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field

from backend.api.deps import CurrentUser
from backend.api.routing import api_router
from backend.services.protocols import protocol_options
from backend.vocabulary.kinds import CohortId, Controller, Device, Severity, Task

router = api_router(prefix="/protocols", tags=["sessions"])


class ParamField(BaseModel):
    name: str
    label: str
    kind: Literal["number", "integer", "boolean", "choice", "numbers", "choices"]
    group: Literal["assistance", "scoring", "protocol", "simulation"]
    help: str
    unit: str
    minimum: float | None
    maximum: float | None
    exclusive_minimum: bool
    exclusive_maximum: bool
    choices: list[str]
    choice_words: dict[str, str] = Field(description="each choice as a therapist reads it")
    nullable: bool
    length: int | None
    level: Literal["clinical", "advanced"] = Field(
        description="clinical: a therapist's setting; advanced: research detail"
    )
    default: Any
    display_unit: str = Field(description='the unit a person reads it in ("°" for "rad")')
    display_factor: float = Field(
        description="shown value = value x display_factor (1: shown as stored)"
    )
    between_trials: bool = Field(
        False, description="the therapist may change it during a session, for the trials to come"
    )
    source: str = Field("", description="where it comes from in the papers (research detail)")
    extension: bool = Field(
        False,
        description="this project's own addition beyond the papers (off by default), not a "
        "published method",
    )


class PresetOption(BaseModel):
    """The papers' settings for one severity: the form fills them in when it is picked."""

    severity: Severity
    label: str
    summary: str = Field(description="what it sets, in a therapist's words")
    values: dict[str, Any] = Field(description="parameter name -> value, in the API's units")
    source: str = Field(description="where the values come from in the papers")


class ControllerOption(BaseModel):
    name: Controller
    label: str


class ProfileOption(BaseModel):
    id: CohortId = Field(description="the cohort id")
    description: str
    clinical_rating: int | None
    age: int
    sex: str
    weight_kg: float
    height_m: float


class ProtocolOption(BaseModel):
    task: Task
    label: str
    description: str
    trials_help: str = Field(description="what the number of trials (or laps) means")
    device: Device
    device_label: str
    result_noun: str = Field(description="what one result of this task is called: trial, lap")
    controllers: list[ControllerOption]
    trials_default: int
    trials_min: int
    trials_max: int
    fields: list[ParamField]
    presets: list[PresetOption] = Field(
        description="by severity, where the task's paper gives settings for it (else none)"
    )
    profiles: list[ProfileOption]
    max_simulated_s: float = Field(
        description="a session's worst-case simulated time must stay within this (s)"
    )
    max_stored_bytes: int = Field(
        description="a session's worst-case signal data (uncompressed) must stay within this"
    )


@router.get("", response_model=list[ProtocolOption])
def read_protocols(user: CurrentUser) -> list[dict[str, Any]]:
    """Per task: its device, controllers, trials, each parameter (default, unit, range exactly
    as ``POST /sessions`` enforces it, a sentence in plain words) and the virtual patients."""
    del user
    return protocol_options()
