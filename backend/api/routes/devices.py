"""The simulated devices and whether a session is using them."""

from __future__ import annotations

from fastapi import APIRouter, Request
from pydantic import BaseModel

from backend.api.deps import CurrentUser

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
    in_use_by_sessions: list[int]
    in_use_by_session: int | None


DEVICES = (
    (
        "exoskeleton",
        "5-DOF upper-limb exoskeleton (seed 1)",
        ["pick_and_place", "table_to_mouth"],
        ["fasf_aan", "ranked", "passive", "none"],
        10.0,
        "Nm per joint",
        "exo-1",
    ),
    (
        "end_effector",
        "UR5-based end-effector robot (seed 2)",
        ["circle_tracking"],
        ["motion_trend", "passive", "none"],
        40.0,
        "N",
        "ee-1",
    ),
)


@router.get("", response_model=list[DevicePublic])
def read_devices(request: Request, user: CurrentUser) -> list[DevicePublic]:
    """Each kind of simulated device: ``units`` of it (``SIM_DEVICE_UNITS``), one session at a
    time on each; ``in_use_by_sessions`` lists the sessions running on them and
    ``in_use_by_session`` is the first of those (None when every unit is free)."""
    del user
    manager = request.app.state.sessions
    busy = manager.busy_devices()
    return [
        DevicePublic(
            id=d,
            name=n,
            tasks=t,
            controllers=c,
            hard_limit=lim,
            hard_limit_unit=u,
            model_version=v,
            units=manager.units,
            in_use_by_sessions=busy.get(d, []),
            in_use_by_session=(busy.get(d) or [None])[0],
        )
        for d, n, t, c, lim, u, v in DEVICES
    ]
