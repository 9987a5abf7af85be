"""Path and query parameters shared by the routes, each bounded (a database integer is 64-bit:
an id beyond it is refused with 422 before any query, never a 500)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Path, Query

from backend.schemas.common import MAX_ID  # 2^53 - 1, far below what a table holds

#: the furthest a list may be paged (far beyond any clinic's records)
MAX_OFFSET = 10**9

PatientId = Annotated[int, Path(ge=1, le=MAX_ID, description="a patient's id")]
SessionId = Annotated[int, Path(ge=1, le=MAX_ID, description="a session's id")]
TrialId = Annotated[int, Path(ge=1, le=MAX_ID, description="a trial's id")]
AssessmentId = Annotated[int, Path(ge=1, le=MAX_ID, description="an assessment's id")]
UserId = Annotated[int, Path(ge=1, le=MAX_ID, description="a user's id")]
Offset = Annotated[int, Query(ge=0, le=MAX_OFFSET, description="items to skip")]
PatientFilter = Annotated[
    int | None, Query(ge=1, le=MAX_ID, description="only this patient's sessions")
]
ActiveFilter = Annotated[
    bool,
    Query(
        description="true: only the sessions running or paused now (the dashboard's emergency-stop "
        "banner polls this); false or absent: every session"
    ),
]
