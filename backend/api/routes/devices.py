"""The simulated devices, what each one's results and signals are (from its declarations), and
whether a session is using them."""

from __future__ import annotations

import dataclasses

from fastapi import Request
from pydantic import BaseModel, Field
from sqlalchemy import select
from sqlalchemy.orm import Session as Db

from backend.api.deps import CurrentUser, SessionDep
from backend.api.routing import api_router
from backend.devices.registry import devices
from backend.models import Actor, Patient, Session
from backend.reports.profiles import report_of
from backend.vocabulary.declare import MeasureField, SignalSpec

router = api_router(prefix="/devices", tags=["devices"])


class MeasurePublic(BaseModel):
    """One measure of a device's result (a trial's FA, a lap's mean distance from the path)."""

    name: str = Field(description="the field of the device's trial schema")
    label: str
    unit: str
    help: str
    fmt: str = Field(
        description='a format: ".2f" (2 decimals), "d" (integer), "s" (text), "b" (yes/no)'
    )
    level: str = Field(description="clinical: for the therapist; advanced: research detail")
    source: str = Field(description="where it comes from in the papers (for the help text)")
    type: str = Field(description="float, int, bool or str")
    words: dict[str, str] = Field(
        description='a text measure\'s values in words ("in_progress": "not finished")'
    )

    @classmethod
    def of(cls, m: MeasureField) -> MeasurePublic:
        info = dataclasses.asdict(m.info)
        info["words"] = dict(m.info.words)
        return cls(name=m.name, type=m.type, **info)


class SignalPublic(BaseModel):
    """One recorded signal of the device (a column of ``GET /trials/{id}/signals``)."""

    name: str
    unit: str
    description: str

    @classmethod
    def of(cls, s: SignalSpec) -> SignalPublic:
        return cls(name=s.name, unit=s.unit, description=s.description)


class DevicePublic(BaseModel):
    id: str
    name: str
    label: str
    result_noun: str = Field(description='what one result is called: "trial", "lap"')
    view_words: str = Field(description="what the live view shows, in a therapist's words")
    measures: list[MeasurePublic] = Field(description="the device's result measures, in order")
    signals: list[SignalPublic]
    summary_measure: str | None = Field(
        description="the measure a session is summed up by (the reports' headline: FA, a lap's "
        "mean distance from the path)"
    )
    higher_is_better: bool = Field(description="of the summary measure")
    assistance_measures: list[str] = Field(description="the measures of the assistance given")
    share_measure: str | None = Field(description="the assistance as % of the device's maximum")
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


def _own(db: Db, user: Actor, ids: list[int]) -> list[int]:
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
            label=spec.label,
            result_noun=spec.result_noun,
            view_words=spec.view_words,
            measures=[MeasurePublic.of(m) for m in spec.measures],
            signals=[SignalPublic.of(sig) for sig in spec.signals],
            summary_measure=report_of(spec.kind).profile.headline,
            higher_is_better=report_of(spec.kind).profile.higher_is_better,
            assistance_measures=list(report_of(spec.kind).profile.assistance),
            share_measure=report_of(spec.kind).profile.share_of_max,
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
