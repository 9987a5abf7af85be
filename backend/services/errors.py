"""Domain errors raised by services; one handler in ``backend.main`` maps them to HTTP."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class Refusal:
    """Who was refused which record (audited as ``denied`` by the 404 handler). ``detail``
    carries ``exists`` (another's record, or none at all) and the record's ``patient_id``
    when known, so that attempts at a patient's data are found by the patient's id."""

    user_id: int
    resource_type: str
    resource_id: str
    detail: dict[str, Any] = field(default_factory=dict)


class NotFoundError(LookupError):
    """No such record, or not one the user may see (both answer 404). ``refusal`` is set by
    the access checks (``services.patients.get_patient`` and those built on it)."""

    def __init__(self, message: str, refusal: Refusal | None = None) -> None:
        super().__init__(message)
        self.refusal = refusal


class ConflictError(ValueError):
    """The request conflicts with the stored state (duplicate MRN, a running session...)."""


class ForbiddenError(PermissionError):
    """The user may see the record but not do this to it (403)."""
