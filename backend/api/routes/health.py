"""Liveness of the service (and that its database answers, for the compose health check)."""

from fastapi import Request
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field
from sqlalchemy import text
from sqlalchemy.exc import SQLAlchemyError

from backend import __version__, native
from backend.api.routing import api_router

router = api_router(tags=["health"])
#: the database's answer to a ping
_PING = text("SELECT 1")


class HealthPublic(BaseModel):
    status: str
    version: str
    compiled_loop: bool = Field(
        description="the 1 kHz loop runs compiled (make native); false: as Python, slower"
    )
    viewer_url: str | None = Field(
        default=None,
        description="where this service serves the Rerun web viewer (None: it cannot)",
    )
    clinic_time_zone: str = Field(
        default="UTC",
        description="the clinic's time zone (IANA name): the dashboard shows every time in it, "
        "as the reports print them",
    )


@router.get(
    "/health",
    response_model=HealthPublic,
    responses={503: {"description": "the database does not answer"}},
)
def read_health(request: Request) -> HealthPublic | JSONResponse:
    """The service answers, reports its version, and its database answers (else 503)."""
    try:
        with request.app.state.engine.connect() as conn:
            conn.execute(_PING)
    except SQLAlchemyError as exc:
        return JSONResponse(
            status_code=503,
            content={
                "status": "unavailable",
                "version": __version__,
                "compiled_loop": native.status().active,
                "detail": f"the database does not answer: {type(exc).__name__}",
            },
        )
    return HealthPublic(
        status="ok",
        version=__version__,
        compiled_loop=native.status().active,
        viewer_url=getattr(request.app.state, "viewer_url", None),
        clinic_time_zone=request.app.state.settings.clinic_time_zone,
    )
