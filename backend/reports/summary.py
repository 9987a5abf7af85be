"""The report's summary in words, per device: the mean of its headline measure and its trend
(FA for the exoskeleton, the distance from the path for a lap), the assistance, the ARAT-adapted
level where the device has one, and the change since the previous session of the task."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from backend.reports.data import Column, SessionData, TrialRow, columns, is_scale, scale_top
from backend.reports.profiles import DeviceReport, report_of
from backend.vocabulary.kinds import ChangeStatus, SessionStatus, values

#: what an ARAT-adapted level means (seed 1 Table 4: 0 cannot perform ... 3 normal)
LEVEL_WORDS = {
    0: "cannot perform the task",
    1: "performs it partially",
    2: "completes it, abnormally slow or with poor quality",
    3: "performs it normally",
}


#: a score that moves by more than this much of its scale between consecutive assisted trials,
#: in opposite directions at least twice, swings instead of settling (FA: 1.0 of 4)
SWING_OF_SCALE = 0.25


@dataclass(frozen=True)
class Summary:
    headline: Column | None  # the measure summarised (FA, the distance from the path, ...)
    mean: float | None
    trend_per_trial: float | None  # least-squares slope of the headline over the trials
    mean_share_pct: float | None  # mean assistance as % of the maximum, assisted trials
    level: int | None  # the most frequent level of the assisted trials (ties: the later)
    change_since_previous: float | None
    sentences: list[str]
    failed: tuple[int, ...] = ()  # the indexes of the trials not completed
    alternating: bool = False  # the assisted trials swing between failing and completing


def _count(n: int, what: str) -> str:
    """``1 assisted trial``, ``3 assisted trials``."""
    return f"{n} {what}{'' if n == 1 else 's'}"


def _numbers(xs: list[int]) -> str:
    """``4``, ``4 and 7``, ``2, 4 and 6``."""
    words = [str(x) for x in xs]
    return words[0] if len(words) == 1 else ", ".join(words[:-1]) + " and " + words[-1]


def swings(values: list[float], step: float) -> int:
    """How many times consecutive values turn back by more than ``step`` (up then down, or down
    then up): 1.4, 0.0, 1.4, 0.0 turns back twice."""
    turns, last = 0, 0
    for a, b in pairwise(values):
        d = b - a
        if abs(d) <= step:
            continue
        sign = 1 if d > 0 else -1
        if last and sign != last:
            turns += 1
        last = sign
    return turns


def alternation(done: Sequence[bool], scores: Sequence[float], top: float | None) -> int | None:
    """Whether a session's assisted trials show that the assistance did not settle: they
    failed and completed by turns (three changes or more, two failures or more), or their
    score (on a 0-``top`` scale) swung up and down from one trial to the next. ``done``: each
    assisted trial completed or not, in order; ``scores``: their scores. The number of changes
    between failing and completing when it did not settle, else None."""
    flips = sum(1 for a, b in pairwise(done) if a != b)
    swinging = top is not None and swings(list(scores), SWING_OF_SCALE * top) >= 2
    return flips if (flips >= 3 and list(done).count(False) >= 2) or swinging else None


def _failures(data: SessionData, r: DeviceReport, out: list[str]) -> tuple[tuple[int, ...], bool]:
    """The trials not completed, and whether the assisted ones alternate (in plain words)."""
    noun = r.noun
    failed = tuple(t.index for t in data.trials if t.completed is False)
    if failed:
        out.append(
            f"{len(failed)} of {data.finished} {noun}s {'was' if len(failed) == 1 else 'were'} "
            f"not completed "
            f"({noun}{'s' if len(failed) > 1 else ''} {_numbers(list(failed))})."
        )
    assisted = [t for t in data.trials if t.kind == "assisted" and t.completed is not None]
    done = [bool(t.completed) for t in assisted]
    c = r.headline
    scores = [v for t in assisted if c is not None and (v := t.number(c.name)) is not None]
    flips = alternation(done, scores, scale_top(c.unit) if c is not None else None)
    alternating = flips is not None
    if flips is not None and c is not None:
        shown = ", ".join(_fmt(v, c) for v in scores[:6]) + (", ..." if len(scores) > 6 else "")
        what = (
            f"failed and completed by turns ({flips} changes over {len(assisted)} assisted {noun}s)"
            if flips >= 3
            else f"swung up and down from one {noun} to the next"
        )
        out.append(
            f"The assisted {noun}s {what}: {c.label.lower()} {shown}. The assistance did not "
            f"settle: it rises after a poor {noun} and falls after a good one, and for this "
            f"patient each change overshoots."
        )
    return failed, alternating


#: a stop's reason that names who stopped it: said as "emergency-stopped by Demo Therapist"
_BY = ("emergency stop by ", "stopped by ")


def _reason(reason: str | None) -> str:
    if not reason:
        return ""
    for lead in _BY:
        if reason.startswith(lead):
            return f" by {reason[len(lead) :]}"
    return f" ({reason})"


def stop_words(status: str, reason: str | None) -> str:
    """A session's status and why, in words: "emergency-stopped by Demo Therapist"."""
    how = SessionStatus(status).words if status in values(SessionStatus) else status
    return how + _reason(reason)


def _ending(data: SessionData, noun: str) -> str:
    """How a session that did not complete ended, in words: the trial a stop cut short is the
    one it ended in, and is not counted as finished."""
    info = data.session
    how = stop_words(info.status, info.status_reason)
    finished, cut = data.finished, data.cut_short
    planned = info.trials_planned
    if cut is not None:
        return (
            f"The session was {how} during {noun} {cut} of {planned}, which was cut "
            f"short and not scored: {finished} of the {planned} planned {noun}s "
            f"{'was' if finished == 1 else 'were'} finished."
        )
    return f"The session was {how} after {finished} of the {planned} planned {noun}s."


def _fmt(x: float, c: Column) -> str:
    return format(x, c.fmt if c.fmt not in ("d", "s", "b") else ".2f")


def amount(x: float, c: Column) -> str:
    """``2.75 of 4`` for a score on a 0-N scale, ``12.3 mm`` for a quantity."""
    if is_scale(c.unit):
        return f"{_fmt(x, c)} of {c.unit.partition('-')[2]}"
    return f"{_fmt(x, c)} {c.unit}".rstrip()


def _mean_of(c: Column) -> str:
    """``mean functional ability``; a measure that is a mean already keeps its label."""
    label = c.label.lower()
    return label if label.startswith("mean ") else f"mean {label}"


def _unit(c: Column) -> str:
    return "" if is_scale(c.unit) or not c.unit else f" {c.unit}"


def headline_mean(trials: list[TrialRow], c: Column | None) -> float | None:
    if c is None:
        return None
    xs = [v for v in (t.number(c.name) for t in trials) if v is not None]
    return float(np.mean(xs)) if xs else None


def _headline(
    data: SessionData, r: DeviceReport, out: list[str]
) -> tuple[float | None, float | None]:
    c, noun = r.headline, r.noun
    if c is None:
        return None, None
    scored = [(t.index, v) for t in data.trials if (v := t.number(c.name)) is not None]
    if not scored:
        out.append(f"No {noun} was scored, so no {c.label.lower()} can be reported.")
        return None, None
    mean = float(np.mean([v for _, v in scored]))
    slope = None
    if len(scored) >= 2:
        x = np.array([i for i, _ in scored], dtype=float)
        y = np.array([v for _, v in scored], dtype=float)
        slope = float(np.polyfit(x, y, 1)[0])
    eps = r.profile.trend_per_trial
    trend = (
        "rising"
        if slope is not None and slope > eps
        else "falling"
        if slope is not None and slope < -eps
        else "stable"
    )
    if trend != "stable":
        better = (trend == "rising") == r.profile.higher_is_better
        trend += " (better)" if better else " (worse)"
    (i0, v0), (i1, v1) = scored[0], scored[-1]
    spec = "+.3f" if is_scale(c.unit) else f"+{c.fmt}"
    per = f"; {format(slope, spec)}{_unit(c)} per {noun}" if slope is not None else ""
    out.append(
        f"{_mean_of(c).capitalize()} over {_count(len(scored), 'scored ' + noun)} was "
        f"{amount(mean, c)}, "
        f"{trend} across the session (from {_fmt(v0, c)} in {noun} {i0} to {_fmt(v1, c)} in "
        f"{noun} {i1}{per})."
    )
    for group in columns(data.session.device):
        if group.fmt != "s":
            continue  # the kind of trial, the subject's behaviour: the headline per value
        values = sorted({str(v) for t in data.trials if (v := t.value(group.name)) is not None})
        if len(values) < 2:
            continue
        parts = []
        for k in values:
            m = headline_mean([t for t in data.trials if str(t.value(group.name)) == k], c)
            if m is not None:
                parts.append(f"{amount(m, c)} ({group.text(k)})")  # the value in words
        out.append(f"By {group.label.lower()}: " + "; ".join(parts) + ".")
    return mean, slope


def _average(rows: list[TrialRow], col: Column | None) -> float | None:
    """The mean of a measure over ``rows`` (those that have it), or None."""
    if col is None:
        return None
    got = [v for v in (t.number(col.name) for t in rows) if v is not None]
    return float(np.mean(got)) if got else None


def summarise(data: SessionData) -> Summary:
    r = report_of(data.session.device)
    noun = r.noun
    out: list[str] = []
    mean, slope = _headline(data, r, out)
    failed, alternating = _failures(data, r, out)
    assisted = [t for t in data.trials if t.kind == "assisted"]
    mean_pct = None
    share = r.share_of_max
    if share is not None:
        pct = [v for v in (t.number(share.name) for t in assisted) if v is not None]
        mean_pct = float(np.mean(pct)) if pct else None
        changed = [ch for ch in data.changes if ch.status == ChangeStatus.APPLIED]
        if mean_pct is not None:
            maximum = (
                f"the maximum in force for each {noun}"
                if changed
                else f"its maximum ({data.session.torque_limit:.1f} {data.session.torque_unit})"
            )
            out.append(
                f"Over each {noun} as a whole, the device gave on average {mean_pct:.1f} % of "
                f"{maximum}, over {_count(len(pct), 'assisted ' + noun)}."
            )
            # how long it helped and how much while it did: a severe patient's trials can be
            # helped for a second of two and a half minutes, at 70 % of the maximum
            on = _average(assisted, r.share_of_time)
            while_on = _average(assisted, r.share_while_on)
            if on is not None:
                out.append(
                    f"It assisted for {on:.0f} % of each {noun}'s time on average"
                    + (f", at {while_on:.1f} % of the maximum while it did." if while_on else ".")
                )
        for ch in changed:
            out.append(f"The {ch.label.lower()} was changed during the session: {ch.words}.")
    forces = [
        f"{c.label.lower()} {amount(m, c)}"
        for c in r.assistance
        if share is None and (m := headline_mean(assisted, c)) is not None
    ]
    if forces:
        out.append(f"Over {_count(len(assisted), 'assisted ' + noun)}: " + ", ".join(forces) + ".")
    level = None
    if r.level is not None:
        levels = [int(v) for t in assisted if (v := t.number(r.level.name)) is not None]
        if levels:
            counts = Counter(levels)
            top = max(counts.values())
            level = next(v for v in reversed(levels) if counts[v] == top)
            out.append(
                f"The ARAT-adapted level was most often {level} ({LEVEL_WORDS.get(level, '')})."
            )
    change = None
    c = r.headline
    ended_early = data.session.status != SessionStatus.COMPLETED
    if c is not None and data.previous_mean is not None and mean is not None and ended_early:
        out.append(
            f"It is not compared with the previous session of this task (session "
            f"{data.previous_session_id}): this one ended early, so its mean is of other trials."
        )
    elif c is not None and data.previous_mean is not None and mean is not None:
        change = mean - data.previous_mean
        if abs(change) < r.profile.clear_change:
            words = "no clear change"
        else:
            words = "an improvement" if (change > 0) == r.profile.higher_is_better else "a decline"
        out.append(
            f"Since the previous session of this task (session {data.previous_session_id}, "
            f"{_mean_of(c)} {amount(data.previous_mean, c)}) it changed by "
            f"{change:+.2f}{_unit(c)}: {words}."
        )
    elif mean is not None:
        out.append("This is the patient's first scored session of this task.")
    if ended_early:
        out.append(_ending(data, noun))
    return Summary(c, mean, slope, mean_pct, level, change, out, failed, alternating)
