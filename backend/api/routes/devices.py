"""The simulated devices and whether a session is using them."""

from __future__ import annotations

from fastapi import APIRouter, Request
from pydantic import BaseModel, Field
from sqlalchemy import select
from sqlalchemy.orm import Session as Db

from backend.api.deps import CurrentUser, SessionDep
from backend.devices.registry import devices
from backend.models import Patient, Session, User

router = APIRouter(prefix="/devices", tags=["devices"])


class DevicePublic(BaseModel):
    id: str
    name: str
    tasks: list[str]
    controllers: list[str]
    hard_limit: float
    hard_limit_unit: str
    model_version: str
    units: int
    units_in_use: int = Field(description="how many units run a session now (anyone's)")
    in_use_by_sessions: list[int] = Field(
        description="the caller's own sessions running on these units (an admin: every one)"
    )
    in_use_by_session: int | None = Field(description="the first of in_use_by_sessions")


def _own(db: Db, user: User, ids: list[int]) -> list[int]:
    """The sessions among ``ids`` that ``user`` may see (another therapist's are not named)."""
    if user.role == "admin" or not ids:
        return ids
    stmt = (
        select(Session.id)
        .join(Patient, Patient.id == Session.patient_id)
        .where(Session.id.in_(ids), Patient.therapist_id == user.id)
    )
    mine = set(db.scalars(stmt))
    return [i for i in ids if i in mine]


@router.get("", response_model=list[DevicePublic])
def read_devices(request: Request, db: SessionDep, user: CurrentUser) -> list[DevicePublic]:
    """Each kind of simulated device: ``units`` of it (``SIM_DEVICE_UNITS``), one session at a
    time on each; ``units_in_use`` says how many are busy; ``in_use_by_sessions`` names those
    running the caller's own sessions (an admin's: all), ``in_use_by_session`` the first."""
    manager = request.app.state.sessions
    running = manager.busy_devices()
    busy = {d: _own(db, user, ids) for d, ids in running.items()}
    return [
        DevicePublic(
            id=spec.kind,
            name=spec.description,
            tasks=[t.name for t in spec.tasks],
            controllers=[c.name for c in spec.controllers],
            hard_limit=spec.hard_limit,
            hard_limit_unit=spec.hard_limit_unit,
            model_version=spec.model_version,
            units=manager.units,
            units_in_use=len(running.get(spec.kind, [])),
            in_use_by_sessions=busy.get(spec.kind, []),
            in_use_by_session=next(iter(busy.get(spec.kind, [])), None),
        )
        for spec in devices()
    ]
