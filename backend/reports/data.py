"""The rows a report is built from (filled by backend.services.reports from the database)."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

#: the per-trial table's columns: (field, header, unit, format); units in every header
TRIAL_COLUMNS: tuple[tuple[str, str, str, str], ...] = (
    ("index", "trial", "", "d"),
    ("kind", "kind", "", "s"),
    ("completed", "completed", "", "b"),
    ("completion_time_s", "time", "s", ".1f"),
    ("q_rms", "q_rms", "1", ".3f"),
    ("theta_t", "theta_t", "1", ".2f"),
    ("theta_p", "theta_p", "1", ".2f"),
    ("fa", "FA", "0-4", ".2f"),
    ("time_level", "time level", "0-3", "d"),
    ("qom_level", "QoM level", "0-3", "d"),
    ("ranked_level", "ranked level", "0-3", "d"),
    ("tau_aan_nm", "tau_AAN", "N.m", ".2f"),
    ("mean_torque_nm", "mean torque", "N.m", ".2f"),
    ("peak_torque_nm", "peak torque", "N.m", ".2f"),
    ("torque_pct", "torque", "% of max", ".1f"),
)


@dataclass(frozen=True)
class PatientInfo:
    id: int
    mrn: str
    display_name: str
    birth_year: int
    sex: str
    weight_kg: float
    height_cm: float
    affected_side: str
    diagnosis: str
    onset_months: int
    therapist: str


@dataclass(frozen=True)
class TrialRow:
    """One stored trial (or lap): the common columns and the device's measures by name."""

    id: int
    index: int
    device: str
    kind: str
    completed: bool | None
    t_start_s: float
    measures: dict[str, Any] = field(default_factory=dict)

    def value(self, name: str) -> Any:
        if name in ("id", "index", "device", "kind", "completed", "t_start_s"):
            return getattr(self, name)
        return self.measures.get(name)

    def __getattr__(self, name: str) -> Any:  # TEMPORARY: the reports read measures by name
        if name.startswith("__"):
            raise AttributeError(name)
        return self.__dict__.get("measures", {}).get(name)


@dataclass(frozen=True)
class SessionInfo:
    id: int
    device: str
    device_model_version: str
    task: str
    controller: str
    controller_version: str
    params: dict[str, Any]
    params_hash: str
    trials_planned: int
    status: str
    status_reason: str | None
    sim_profile: str | None
    seed: int
    therapist: str
    created_at: datetime
    started_at: datetime | None
    ended_at: datetime | None
    torque_limit: float  # the device's limit, what "% of max" refers to (tau0 or force limit)
    torque_unit: str  # "N.m" (exoskeleton) or "N" (end effector)


@dataclass(frozen=True)
class TrialSignals:
    """One trial's signals over time (decimated for plotting)."""

    trial_index: int
    t: list[float]
    angle_rad: list[float]
    tau_ref: list[float]
    tau_applied: list[float]
    tau_patient: list[float]
    why: str  # why this trial represents the session


@dataclass(frozen=True)
class SessionData:
    patient: PatientInfo
    session: SessionInfo
    trials: list[TrialRow]
    representative: TrialSignals | None = None
    previous_mean_fa: float | None = None  # the patient's previous session of the same task
    previous_session_id: int | None = None
    generated_at: datetime | None = None


@dataclass(frozen=True)
class AssessmentRow:
    instrument: str
    score: float
    max_score: float
    assessed_at: datetime
    notes: str


@dataclass(frozen=True)
class PatientProgress:
    patient: PatientInfo
    sessions: list[SessionData] = field(default_factory=list)
    assessments: list[AssessmentRow] = field(default_factory=list)
    generated_at: datetime | None = None
