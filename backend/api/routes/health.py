"""Liveness of the service."""

from fastapi import APIRouter
from pydantic import BaseModel

from backend import __version__

router = APIRouter(tags=["health"])


class HealthPublic(BaseModel):
    status: str
    version: str


@router.get("/health", response_model=HealthPublic)
def read_health() -> HealthPublic:
    """The service answers and reports its version."""
    return HealthPublic(status="ok", version=__version__)
