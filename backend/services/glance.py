"""A patient at a glance (the patients list) and progress by session date (the patient page).

Severity is derived, in this order, from:

1. the latest ARAT (0-57), the clinical instrument: 0-21 severe, 22-42 moderate, 43-57 mild
   (the ARAT's "no or poor", "limited" and "notable or full" capacity bands of Hoonhorst et al.
   2015, joined into three);
2. else the latest session's mean headline score when it is a score on a 0-N scale with higher
   better (the exoskeleton's functional ability, 0-4, on the ARAT's levels): below 1.5 of 4
   severe, below 3 of 4 moderate, else mild (the same fractions of any other scale);
3. else none (a measure such as a distance from the path does not say a severity).
"""

from __future__ import annotations

import functools
import statistics
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import date, datetime
from typing import Any, Literal, Protocol

from sqlalchemy import BindParameter, Select, bindparam, func, select
from sqlalchemy.orm import Session as Db

from backend.devices.registry import device
from backend.models import ClinicalAssessment, Patient, Session, Trial
from backend.reports.data import scale_top
from backend.reports.summary import alternation
from backend.services.assessments import in_force
from backend.vocabulary.kinds import IN_PROGRESS, SessionStatus, Severity

#: the ARAT's bands, (highest score of the band, label)
ARAT_BANDS: tuple[tuple[float, Severity], ...] = (
    (21, Severity.SEVERE),
    (42, Severity.MODERATE),
    (57, Severity.MILD),
)
#: a 0-N score's bands as fractions of N (FA: 1.5 and 3 of 4)
SCORE_BANDS: tuple[tuple[float, Severity], ...] = (
    (0.375, Severity.SEVERE),
    (0.75, Severity.MODERATE),
)


@dataclass(frozen=True)
class SessionPoint:
    """One session as the progress by date shows it."""

    session_id: int
    when: datetime  # started, or created if it never started
    device: str
    task: str
    status: SessionStatus
    headline: str | None  # the measure followed (its label)
    headline_unit: str
    headline_mean: float | None
    assistance_pct: float | None  # mean assistance of the assisted trials, % of the maximum
    trials_done: int
    trials_completed: int
    trials_cut_short: int
    trials_planned: int
    #: the assisted trials swung between good and poor: the assistance did not settle (the
    #: results page's amber line, :func:`backend.reports.summary.alternation`)
    swinging: bool = False


@dataclass(frozen=True)
class Glance:
    latest_arat: float | None
    latest_arat_date: date | None
    latest_session: SessionPoint | None  # the latest with a score, else with a stored trial
    latest_session_date: datetime | None  # the latest session of any kind
    severity: Severity | None
    severity_basis: str | None  # what it was derived from, in words
    #: which: the latest ARAT, or the latest session's score (none entered)
    severity_source: Literal["ARAT", "sessions"] | None = None


class TrialScores(Protocol):
    """What a session's point reads of each of its trials (a stored trial, or a row of
    :data:`_SESSIONS_AND_SCORES`)."""

    @property
    def kind(self) -> str: ...
    @property
    def completed(self) -> bool | None: ...
    @property
    def measures(self) -> dict[str, Any] | None: ...


class SessionHead(Protocol):
    """What a session's point reads of the session (a stored session, or a row of
    :data:`_SESSIONS_AND_SCORES`)."""

    @property
    def id(self) -> int: ...
    @property
    def patient_id(self) -> int: ...
    @property
    def device(self) -> str: ...
    @property
    def task(self) -> str: ...
    @property
    def status(self) -> str: ...
    @property
    def trials(self) -> int: ...
    @property
    def started_at(self) -> datetime | None: ...
    @property
    def created_at(self) -> datetime: ...


def session_point(s: SessionHead, trials: Sequence[TrialScores]) -> SessionPoint:
    spec = device(s.device)
    report = spec.report
    measures = {m.name: m for m in spec.measures}
    head = measures.get(report.headline) if report.headline else None
    values = [
        float(v)
        for t in trials
        if head is not None and isinstance(v := (t.measures or {}).get(head.name), int | float)
    ]
    assisted = [t for t in trials if t.kind == "assisted" and t.completed is not None]
    scores = [
        float(v)
        for t in assisted
        if head is not None and isinstance(v := (t.measures or {}).get(head.name), int | float)
    ]
    unsettled = alternation(
        [bool(t.completed) for t in assisted], scores, scale_top(head.info.unit) if head else None
    )
    share = report.share_of_max
    pct = [
        float(v)
        for t in trials
        if share
        and t.kind == "assisted"
        and isinstance(v := (t.measures or {}).get(share), int | float)
    ]
    return SessionPoint(
        session_id=s.id,
        when=s.started_at or s.created_at,
        device=s.device,
        task=s.task,
        status=SessionStatus(s.status),
        headline=head.info.label if head else None,
        headline_unit=head.info.unit if head else "",
        headline_mean=statistics.fmean(values) if values else None,
        assistance_pct=statistics.fmean(pct) if pct else None,
        trials_done=sum(1 for t in trials if t.completed is not None and t.kind != IN_PROGRESS),
        trials_completed=sum(1 for t in trials if t.completed and t.kind != IN_PROGRESS),
        trials_cut_short=sum(1 for t in trials if t.kind == IN_PROGRESS),
        trials_planned=s.trials,
        swinging=unsettled is not None,
    )


@functools.lru_cache(maxsize=4096)
def _arat_severity(arat: float, arat_on: date | None) -> tuple[Severity, str] | None:
    """An ARAT's band and its words (a page of patients asks the same few scores and days
    again and again: the words are built once each, bench/README.md, "Fourth pass")."""
    low = 0.0
    for band_top, lab in ARAT_BANDS:
        if arat <= band_top:
            when = f" on {arat_on.day} {arat_on:%b %Y}" if arat_on else ""
            return lab, f"ARAT {arat:g} of 57{when} ({lab.value}: {low:g}-{band_top:g})"
        low = band_top + 1
    return None


def severity_of(
    arat: float | None, latest: SessionPoint | None, arat_on: date | None = None
) -> tuple[Severity | None, str | None]:
    """The severity and what it was derived from, in words: the ARAT's band named (its range,
    with the day of the score), else the latest session's mean score."""
    if arat is not None:
        found = _arat_severity(arat, arat_on)
        if found is not None:
            return found
    if latest is not None and latest.headline_mean is not None:
        top = scale_top(latest.headline_unit)
        if top and device(latest.device).report.higher_is_better:
            frac = latest.headline_mean / top
            label = next((lab for edge, lab in SCORE_BANDS if frac < edge), Severity.MILD)
            return label, (
                f"mean {latest.headline.lower() if latest.headline else 'score'} "
                f"{latest.headline_mean:.2f} of {top:g} in the latest session"
            )
    return None, None


#: what a glance reads of the ARATs of some patients (``patient_ids``): rows, no ORM object to
#: build for each (statements built once, run with their values bound: building a statement
#: costs more than running one, bench/README.md)
_ARAT = (
    in_force(
        select(
            ClinicalAssessment.patient_id, ClinicalAssessment.score, ClinicalAssessment.assessed_at
        )
    )
    .where(
        ClinicalAssessment.instrument == "ARAT",
        ClinicalAssessment.patient_id.in_(bindparam("patient_ids", expanding=True)),
    )
    .order_by(ClinicalAssessment.assessed_at.desc(), ClinicalAssessment.id.desc())
)
#: what the glance and the progress read of sessions and their trials, in one query: a row a
#: trial (its scores, not the whole record), and one for a session with none (trial_id null)
_SESSIONS_AND_SCORES = select(
    Session.id,
    Session.patient_id,
    Session.device,
    Session.task,
    Session.status,
    Session.trials,
    Session.started_at,
    Session.created_at,
    Trial.id.label("trial_id"),
    Trial.kind,
    Trial.completed,
    Trial.measures,
).outerjoin(Trial, Trial.session_id == Session.id)
#: how many of a patient's newest sessions the list reads (with their trials) for the glance:
#: the latest session, and the latest with a score among them (a session stopped before its
#: first score is followed by one that has one); a patient with none scored among them, and
#: older sessions, has those read as well (rarely). The list's cost then follows the page,
#: not the patients' history (a patient of 30 sessions of 10 trials: 20 rows, not 300).
GLANCE_SESSIONS = 2


def _newest(patients: Any) -> Select[*tuple[Any, ...]]:
    """:data:`_SESSIONS_AND_SCORES` of the :data:`GLANCE_SESSIONS` newest sessions of each
    patient of ``patients`` (an ``IN`` operand), newest first."""
    ranked = (
        select(
            Session.id.label("session_id"),
            func.row_number()
            .over(
                partition_by=Session.patient_id,
                order_by=(Session.created_at.desc(), Session.id.desc()),
            )
            .label("newness"),
        )
        .where(Session.patient_id.in_(patients))
        .subquery()
    )
    return (
        _SESSIONS_AND_SCORES.join(ranked, ranked.c.session_id == Session.id)
        .where(ranked.c.newness <= GLANCE_SESSIONS)
        .order_by(Session.created_at.desc(), Session.id.desc(), Trial.index)
    )


_IDS: BindParameter[list[int]] = bindparam("patient_ids", expanding=True)
#: every session of some patients (by id), newest first: for those whose newest say nothing
_OF_PATIENTS = _SESSIONS_AND_SCORES.where(Session.patient_id.in_(_IDS)).order_by(
    Session.created_at.desc(), Session.id.desc(), Trial.index
)
_NEWEST_OF_PATIENTS = _newest(_IDS)
_PROGRESS = _SESSIONS_AND_SCORES.where(Session.patient_id == bindparam("patient_id")).order_by(
    Session.created_at, Session.id, Trial.index
)


def _sessions(rows: Iterable[Any]) -> list[tuple[SessionHead, list[TrialScores]]]:
    """Rows of :data:`_SESSIONS_AND_SCORES` as sessions (in their order), each with its
    trials' scores (a row is both: the session's columns and a trial's)."""
    out: list[tuple[SessionHead, list[TrialScores]]] = []
    for row in rows:
        if not out or out[-1][0].id != row.id:
            out.append((row, []))
        if row.trial_id is not None:
            out[-1][1].append(row)
    return out


@dataclass(frozen=True)
class LatestArat:
    score: float
    assessed_at: datetime


def _latest(
    sessions: Sequence[tuple[SessionHead, list[TrialScores]]],
) -> tuple[dict[int, SessionHead], dict[int, SessionPoint], dict[int, SessionPoint]]:
    """Of ``sessions`` (newest first), by patient: the latest session, the latest with a score,
    and the latest with a stored trial."""
    latest_any: dict[int, SessionHead] = {}
    latest_scored: dict[int, SessionPoint] = {}
    latest_stored: dict[int, SessionPoint] = {}
    for s, trials in sessions:  # newest first
        latest_any.setdefault(s.patient_id, s)
        if s.patient_id in latest_scored or not trials:
            continue
        stored = session_point(s, trials)
        latest_stored.setdefault(s.patient_id, stored)
        # a session stopped before any trial was scored (its one trial cut short) says nothing
        # of the patient: the latest one with a score does (a therapist's walk-through found a
        # completed session hidden behind the e-stopped ones that followed it)
        if stored.headline_mean is not None:
            latest_scored[s.patient_id] = stored
    return latest_any, latest_scored, latest_stored


@functools.cache
def _newest_of_page(ids: Select[Any]) -> Select[*tuple[Any, ...]]:
    """:func:`_newest` of the patients ``ids`` selects (a page's)."""
    return _newest(ids)


@dataclass(frozen=True)
class Page:
    """A page of patients as its own query selects it: the patients' latest ARATs (those that
    have one), read with the page, and the statement of its ids with its values."""

    arat: Mapping[int, LatestArat]
    ids: Select[Any]
    values: Mapping[str, object]


def glances(db: Db, ids: Sequence[int], page: Page | None = None) -> dict[int, Glance]:
    """Each patient's glance (by id; access already checked), in two queries for the whole
    page; one for a patients ``page`` (its ARATs came with it, and its sessions are those of
    its own ids' statement: no IN of the page's ids to render at each call). Each reads the
    :data:`GLANCE_SESSIONS` newest sessions of each patient, and only for a patient whose
    newest say nothing (none scored) every older one, in one more query."""
    if not ids:
        return {}
    conn = db.connection()
    if page is None:
        arat: dict[int, LatestArat] = {}
        for row in conn.execute(_ARAT, {"patient_ids": list(ids)}):
            arat.setdefault(row.patient_id, LatestArat(row.score, row.assessed_at))
        rows = conn.execute(_NEWEST_OF_PATIENTS, {"patient_ids": list(ids)})
    else:
        arat = dict(page.arat)
        rows = conn.execute(_newest_of_page(page.ids), dict(page.values))
    sessions = _sessions(rows)
    latest_any, latest_scored, latest_stored = _latest(sessions)
    # a patient whose newest sessions all say nothing may have an older one that does
    read = Counter(s.patient_id for s, _ in sessions)
    unscored = sorted(
        pid for pid, n in read.items() if n >= GLANCE_SESSIONS and pid not in latest_scored
    )
    if unscored:
        older = _sessions(conn.execute(_OF_PATIENTS, {"patient_ids": unscored}))
        _, older_scored, older_stored = _latest(older)
        latest_scored.update(older_scored)
        for pid, older_point in older_stored.items():
            latest_stored.setdefault(pid, older_point)
    for pid, fallback in latest_stored.items():
        latest_scored.setdefault(pid, fallback)
    out = {}
    for pid in ids:
        a = arat.get(pid)
        point = latest_scored.get(pid)
        label, basis = severity_of(
            a.score if a else None, point, a.assessed_at.date() if a else None
        )
        last = latest_any.get(pid)
        out[pid] = Glance(
            latest_arat=a.score if a else None,
            latest_arat_date=a.assessed_at.date() if a else None,
            latest_session=point,
            latest_session_date=(last.started_at or last.created_at) if last else None,
            severity=label,
            severity_basis=basis,
            severity_source=None if label is None else "ARAT" if a else "sessions",
        )
    return out


def progress_by_date(db: Db, patient: Patient) -> list[SessionPoint]:
    """One point per session of the patient, oldest first (access already checked)."""
    rows = db.connection().execute(_PROGRESS, {"patient_id": patient.id})
    return [session_point(s, trials) for s, trials in _sessions(rows)]
