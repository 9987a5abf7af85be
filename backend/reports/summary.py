"""The report's summary in words: mean FA and its trend, assistance as % of the maximum, the
ARAT-adapted level, and the change since the previous session."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from backend.reports.data import SessionData

#: what an ARAT-adapted level means (seed 1 Table 4: 0 cannot perform ... 3 normal)
LEVEL_WORDS = {
    0: "cannot perform the task",
    1: "performs it partially",
    2: "completes it, abnormally slow or with poor quality",
    3: "performs it normally",
}
#: a change of FA below this is reported as "no clear change" (0.1 on the 0-4 scale)
CHANGE_THRESHOLD = 0.1


@dataclass(frozen=True)
class Summary:
    mean_fa: float | None
    fa_trend_per_trial: float | None  # least-squares slope of FA over the trials
    mean_torque_pct: float | None  # mean |assistance| as % of the maximum, assisted trials
    level: int | None  # the most frequent ranked level of the assisted trials (ties: the later)
    change_since_previous: float | None
    sentences: list[str]


def _fmt(x: float, digits: int = 2) -> str:
    return f"{x:.{digits}f}"


def summarise(data: SessionData) -> Summary:
    fa = [(t.index, t.fa) for t in data.trials if t.fa is not None]
    assisted = [t for t in data.trials if t.kind == "assisted"]
    out: list[str] = []
    mean_fa = float(np.mean([v for _, v in fa])) if fa else None
    slope = None
    if len(fa) >= 2:
        x = np.array([i for i, _ in fa], dtype=float)
        y = np.array([v for _, v in fa], dtype=float)
        slope = float(np.polyfit(x, y, 1)[0])
    if mean_fa is None:
        out.append("No trial was scored, so no functional ability can be reported.")
    else:
        trend = (
            "rising"
            if slope is not None and slope > 0.02
            else "falling"
            if slope is not None and slope < -0.02
            else "stable"
        )
        first = fa[0][1]
        last = fa[-1][1]
        out.append(
            f"Mean functional ability (FA) over {len(fa)} scored trials was {_fmt(mean_fa)} "
            f"of 4, {trend} across the session (from {_fmt(first)} in trial {fa[0][0]} to "
            f"{_fmt(last)} in trial {fa[-1][0]}"
            + (f"; {slope:+.3f} per trial" if slope is not None else "")
            + ")."
        )
    pct = [t.torque_pct for t in assisted if t.torque_pct is not None]
    mean_pct = float(np.mean(pct)) if pct else None
    unit = data.session.torque_unit
    if mean_pct is not None:
        out.append(
            f"The device assisted with on average {_fmt(mean_pct, 1)} % of its maximum "
            f"({_fmt(data.session.torque_limit, 1)} {unit}) over the {len(pct)} assisted trials."
        )
    levels = [t.ranked_level for t in assisted if t.ranked_level is not None]
    level = None
    if levels:
        counts = Counter(levels)
        top = max(counts.values())
        level = next(v for v in reversed(levels) if counts[v] == top)
        out.append(f"The ARAT-adapted level was most often {level} ({LEVEL_WORDS.get(level, '')}).")
    change = None
    if data.previous_mean_fa is not None and mean_fa is not None:
        change = mean_fa - data.previous_mean_fa
        if abs(change) < CHANGE_THRESHOLD:
            words = "no clear change"
        else:
            words = "an improvement" if change > 0 else "a decline"
        out.append(
            f"Since the previous session of this task (session {data.previous_session_id}, mean "
            f"FA {_fmt(data.previous_mean_fa)}) the mean FA changed by {change:+.2f}: {words}."
        )
    elif mean_fa is not None:
        out.append("This is the patient's first scored session of this task.")
    if data.session.status != "completed":
        reason = f" ({data.session.status_reason})" if data.session.status_reason else ""
        out.append(
            f"The session ended {data.session.status.replace('_', '-')}{reason} after "
            f"{len(data.trials)} of {data.session.trials_planned} trials."
        )
    return Summary(mean_fa, slope, mean_pct, level, change, out)
