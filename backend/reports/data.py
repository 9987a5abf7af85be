"""The rows a report is built from (filled by backend.services.reports from the database), and
each device's columns, derived from its result class
(``backend.vocabulary.declare.measures_of``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

from backend.devices.registry import device
from backend.vocabulary.declare import MeasureField, in_words
from backend.vocabulary.kinds import IN_PROGRESS


@dataclass(frozen=True)
class Column:
    """One column of a device's per-trial table: a measure of its result class."""

    name: str  # the measure's field name (the API's and the CSV's)
    label: str
    unit: str
    fmt: str  # ".2f", "d", "s", "b" (yes/no)
    help: str
    level: str  # "clinical" or "advanced"
    numeric: bool
    words: tuple[tuple[str, str], ...] = ()  # a text column's values in words

    def text(self, v: object) -> str:
        """A cell as a person reads it: a text value in words."""
        shown = cell(v, self.fmt)
        if self.fmt != "s" or v is None:
            return shown
        return in_words(self.words, shown)

    @property
    def header(self) -> str:
        """What a person reads: ``Lap time (s)``; a column without a unit keeps its label."""
        return f"{self.label} ({self.unit})" if self.unit else self.label

    @classmethod
    def of(cls, m: MeasureField) -> Column:
        i = m.info
        numeric = m.type in ("float", "int")
        return cls(m.name, i.label, i.unit, i.fmt, i.help, i.level, numeric, i.words)


def is_scale(unit: str) -> bool:
    """A score declared on a 0-N scale: its "unit" is the range (``0-4``)."""
    lo, _, hi = unit.partition("-")
    return lo.isdigit() and hi.isdigit()


def scale_top(unit: str) -> float | None:
    """The top of a score's 0-N scale (``0-4``: 4.0); None for a unit that is not one."""
    lo, _, hi = unit.partition("-")
    return float(hi) if lo == "0" and hi.isdigit() else None


def columns(device_kind: str) -> tuple[Column, ...]:
    """The device's per-trial columns, in its result class's order."""
    return tuple(Column.of(m) for m in device(device_kind).measures)


def column(device_kind: str, name: str) -> Column | None:
    return next((c for c in columns(device_kind) if c.name == name), None)


def cell(v: object, fmt: str) -> str:
    """A value as a person reads it (``-`` when missing)."""
    if v is None:
        return "-"
    if fmt == "b":
        return "yes" if v else "no"
    if fmt == "s":
        return str(v)
    if fmt == "d":
        return str(int(v))  # type: ignore[call-overload]
    return format(float(v), fmt)  # type: ignore[arg-type]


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
    #: when the record was last written: the latest its weight and height are known to be
    #: true (they have no history of their own)
    recorded_at: datetime | None = None


#: the fields every stored trial has besides its device's measures
COMMON = ("id", "index", "device", "kind", "completed", "t_start_s")


@dataclass(frozen=True)
class TrialRow:
    """One stored trial (or lap): the common columns and the device's measures by name."""

    id: int
    index: int
    device: str
    kind: str
    completed: bool | None
    t_start_s: float  # in the session's simulated time
    measures: dict[str, Any] = field(default_factory=dict)
    #: when it was stored: the clock's time its first samples came (None: not known)
    stored_at: datetime | None = None

    @property
    def cut_short(self) -> bool:
        """Not finished: the session stopped while this trial was under way (never scored)."""
        return self.kind == IN_PROGRESS

    def value(self, name: str) -> Any:
        if name in COMMON:
            return getattr(self, name)
        return self.measures.get(name)

    def number(self, name: str) -> float | None:
        v = self.value(name)
        return None if v is None or isinstance(v, bool) else float(v)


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
    torque_unit: str  # the limit's unit: "N·m" (exoskeleton) or "N" (end effector)

    @property
    def noun(self) -> str:
        """What one result of this session is called: "trial", "lap"."""
        return device(self.device).result_noun


@dataclass(frozen=True)
class TrialSignals:
    """One trial's signals over time (decimated for plotting), by the device's signal names."""

    trial_index: int
    kind: str
    columns: dict[str, list[float]]
    units: dict[str, str]
    why: str  # why this trial represents the session


@dataclass(frozen=True)
class ChangeRow:
    """A setting the therapist changed during the session (for the trials to come), in words."""

    label: str
    words: str  # "3.5 N·m → 2 N·m from trial 4"
    who: str
    at: datetime
    from_trial: int | None
    status: str  # asked | applied | refused | not_applied


@dataclass(frozen=True)
class SessionData:
    patient: PatientInfo
    session: SessionInfo
    trials: list[TrialRow]
    representative: TrialSignals | None = None
    previous_mean: float | None = None  # the headline measure of the previous session (task)
    previous_session_id: int | None = None
    generated_at: datetime | None = None
    changes: list[ChangeRow] = field(default_factory=list)

    @property
    def finished(self) -> int:
        """How many trials ended (completed or not), the one a stop cut short left out."""
        return sum(1 for t in self.trials if not t.cut_short)

    @property
    def cut_short(self) -> int | None:
        """The trial a stop cut short (the one the session ended in), if any."""
        return next((t.index for t in reversed(self.trials) if t.cut_short), None)


@dataclass(frozen=True)
class AssessmentRow:
    instrument: str
    score: float
    max_score: float
    assessed_at: datetime
    notes: str
    id: int = 0
    corrects: bool = False  # it replaces an earlier entry (FHIR status "corrected")


@dataclass(frozen=True)
class PatientProgress:
    patient: PatientInfo
    sessions: list[SessionData] = field(default_factory=list)
    assessments: list[AssessmentRow] = field(default_factory=list)
    generated_at: datetime | None = None
