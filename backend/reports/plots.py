"""The report's figures (matplotlib, object API: no pyplot state, safe in worker threads).

Axes are labelled from the devices' declarations (a measure's label and unit, a signal's unit)."""

from __future__ import annotations

import io
import math
import re
import textwrap
from collections.abc import Sequence
from datetime import datetime, timedelta, tzinfo

from matplotlib.axes import Axes
from matplotlib.dates import AutoDateLocator, DateFormatter, DayLocator
from matplotlib.figure import Figure

from backend.reports.data import AssessmentRow, Column, SessionData, TrialRow, TrialSignals

DPI = 200
BLUE, RED, ORANGE, PURPLE, GREEN, GREY = (
    "#1565c0",
    "#c62828",
    "#ef6c00",
    "#6a1b9a",
    "#2e7d32",
    "#777777",
)
COLORS = (RED, ORANGE, GREEN, PURPLE, GREY)


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, bbox_inches="tight")
    return buf.getvalue()


def _nan(v: float | None) -> float:
    return math.nan if v is None else float(v)


def _scale(unit: str) -> tuple[float, float] | None:
    """The bounds of a score declared as a range (``0-4``), for an honest axis."""
    m = re.fullmatch(r"(\d+(?:\.\d+)?)-(\d+(?:\.\d+)?)", unit)
    return (float(m.group(1)), float(m.group(2))) if m else None


def axis_label(c: Column, width: int = 26) -> str:
    """``Mean distance from the path (mm)``, wrapped to fit beside an axis."""
    return textwrap.fill(f"{c.label} ({c.unit})" if c.unit else c.label, width)


def _top_margin(ax: Axes) -> None:
    """Room above the largest value (bottom at 0: a force, a distance)."""
    hi = ax.get_ylim()[1]
    ax.set_ylim(0, hi * 1.15 if hi > 0 else 1.0)


def _mark_kinds(ax: Axes, trials: Sequence[TrialRow]) -> None:
    """Grey behind the trials that were not assisted, labelled with their kind."""
    seen: set[str] = set()
    for t in trials:
        if t.kind != "assisted":
            words = "not finished" if t.cut_short else t.kind.replace("_", " ")
            label = None if words in seen else words
            seen.add(words)
            ax.axvspan(t.index - 0.4, t.index + 0.4, color="#e0e0e0", zorder=0, label=label)


def _set_scale(ax: Axes, c: Column) -> None:
    bounds = _scale(c.unit)
    if bounds is not None:
        lo, hi = bounds
        ax.set_ylim(lo, hi + 0.025 * (hi - lo))
    else:
        _top_margin(ax)  # a distance, a force, a time: from 0


def across_trials(
    trials: Sequence[TrialRow], headline: Column, assistance: Sequence[Column], noun: str
) -> bytes:
    """The headline measure per trial (seed 1 Fig. 8: FA; a lap: its distance from the path)
    above the assistance per trial (Fig. 9; a lap: its mean forces)."""
    fig = Figure(figsize=(7.0, 4.4))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    x = [t.index for t in trials]
    ax1.plot(x, [_nan(t.number(headline.name)) for t in trials], "o-", color=BLUE)
    ax1.set_ylabel(axis_label(headline))
    _set_scale(ax1, headline)
    ax1.grid(alpha=0.3)
    ax1.set_title(f"{headline.label} and assistance per {noun}", fontsize=10)
    units = sorted({c.unit for c in assistance})
    for c, color, style in zip(assistance, COLORS, ("o-", "s--", "^-.", "v:"), strict=False):
        ax2.plot(x, [_nan(t.number(c.name)) for t in trials], style, color=color, label=c.label)
    ax2.set_ylabel(f"assistance ({', '.join(units)})" if units else "assistance")
    _top_margin(ax2)
    _mark_kinds(ax1, trials)
    _mark_kinds(ax2, trials)
    ax2.set_xlabel(noun)
    ax2.grid(alpha=0.3)
    if ax2.get_legend_handles_labels()[0]:
        ax2.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.32), ncols=4)
    ax2.set_xticks(x)
    fig.tight_layout()
    return _png(fig)


def _col(sig: TrialSignals, name: str) -> list[float]:
    return sig.columns.get(name, [])


def trial_over_time(sig: TrialSignals) -> bytes:
    """One exoskeleton trial's joint angle (above) and reference / applied / patient torque."""
    fig = Figure(figsize=(7.0, 4.4))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    t = _col(sig, "t")
    ax1.plot(t, [math.degrees(a) for a in _col(sig, "q")], color=BLUE)
    ax1.set_ylabel("joint angle (deg)")
    ax1.grid(alpha=0.3)
    ax1.set_title(f"Trial {sig.trial_index} over time", fontsize=10)
    unit = sig.units.get("tau_applied", "N·m")
    ax2.plot(t, _col(sig, "tau_ref"), "--", color=PURPLE, label="reference")
    ax2.plot(t, _col(sig, "tau_applied"), color=RED, label="applied")
    ax2.plot(t, _col(sig, "tau_patient"), color=GREEN, label="patient")
    ax2.set_ylabel(f"torque ({unit})")
    ax2.set_xlabel("time (s)")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8, loc="upper right", ncols=3)
    fig.tight_layout()
    return _png(fig)


def lap_over_time(sig: TrialSignals, center: tuple[float, float, float], radius: float) -> bytes:
    """One lap of circle tracking. Above, left: the hand's path seen from above beside the
    target circle (mm, equal axes); right: its distance from the path over the lap, and how
    much of it is height above or below the circle's plane (the top view cannot show it: a
    hand on the circle seen from above may be centimetres under it). Below: the guiding
    (normal) and pushing (tangential) assistance forces over the lap."""
    fig = Figure(figsize=(7.0, 5.6))
    grid = fig.add_gridspec(2, 2, width_ratios=[1, 1.5], height_ratios=[1.25, 1])
    ax1, ax3 = fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[0, 1])
    ax2 = fig.add_subplot(grid[1, :])
    cx, cy, cz = center
    k = [2 * math.pi * i / 360 for i in range(361)]
    ax1.plot(
        [1000 * (cx + radius * math.cos(a)) for a in k],
        [1000 * (cy + radius * math.sin(a)) for a in k],
        "--",
        color=GREY,
        label="target circle",
    )
    ax1.plot(
        [1000 * v for v in _col(sig, "x")],
        [1000 * v for v in _col(sig, "y")],
        color=BLUE,
        linewidth=1.2,
        label="hand",
    )
    ax1.set_aspect("equal", adjustable="datalim")
    ax1.set_xlabel("x (mm)")
    ax1.set_ylabel("y (mm)")
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=7, loc="upper right")
    ax1.set_title(f"Lap {sig.trial_index} ({sig.kind}), from above", fontsize=9)
    t = _col(sig, "t")
    t0 = t[0] if t else 0.0
    ts = [v - t0 for v in t]
    # the distance from the path, and its two parts: out from (or in towards) the circle's
    # centre, seen from above; and up from (or down to) the circle's level, which the top view
    # cannot show
    out = [
        1000 * (math.hypot(x - cx, y - cy) - radius)
        for x, y in zip(_col(sig, "x"), _col(sig, "y"), strict=False)
    ]
    ax3.plot(ts, [1000 * v for v in _col(sig, "d")], color=BLUE, label="distance from the path")
    ax3.plot(ts[: len(out)], out, color=ORANGE, linestyle="-.", label="outside (+) / inside (-)")
    ax3.plot(
        ts,
        [1000 * (v - cz) for v in _col(sig, "z")],
        color=PURPLE,
        linestyle="--",
        label="above (+) / below (-)",
    )
    ax3.axhline(0.0, color=GREY, linewidth=0.8)
    ax3.set_xlabel("time in the lap (s)")
    ax3.set_ylabel("mm off the path")
    ax3.grid(alpha=0.3)
    ax3.legend(fontsize=7, loc="best")
    ax3.set_title("Off the path, and which way", fontsize=9)
    fig.text(
        0.5,
        0.005,
        f"The path is a level (horizontal) circle of {1000 * radius:.0f} mm radius. Seen from "
        "above, a hand above or below it looks as if it were on it: the right-hand plot says.",
        ha="center",
        va="bottom",
        fontsize=7,
        color=GREY,
    )
    unit = sig.units.get("f_an", "N")
    ax2.plot(ts, _col(sig, "f_an"), color=RED, label="guiding (normal)")
    ax2.plot(ts, _col(sig, "f_at"), color=GREEN, label="pushing (tangential)")
    ax2.set_xlabel("time in the lap (s)")
    ax2.set_ylabel(f"assistance force ({unit})")
    _top_margin(ax2)
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=7, loc="upper right")
    ax2.set_title("Assistance forces", fontsize=9)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    return _png(fig)


def _mean(values: Sequence[float | None]) -> float:
    xs = [v for v in values if v is not None]
    return sum(xs) / len(xs) if xs else math.nan


def _when(s: SessionData) -> datetime:
    return s.session.started_at or s.session.created_at


#: one panel of the progress figure: (the sessions of one device, its headline measure)
Panel = tuple[Sequence[SessionData], Column, str]


def progress(
    panels: Sequence[Panel],
    share: Sequence[tuple[Sequence[SessionData], Column]],
    assessments: Sequence[AssessmentRow],
    zone: tzinfo,
) -> bytes:
    """Per device, its headline measure over its sessions (each trial a dot, the session's mean
    a line: FA for the exoskeleton, the distance from the path per lap for circle tracking);
    then the assistance given, % of the maximum, on an axis of its own; then the therapist's
    ARAT / WMFT scores in their points (each its own scale, named: never a share beside a %)."""
    shares = [(sessions, c) for sessions, c in share if sessions]
    rows = len(panels) + (1 if shares else 0) + (1 if assessments else 0)
    fig = Figure(figsize=(7.0, 2.2 * max(rows, 1) + 0.6))
    axes = list(fig.subplots(max(rows, 1), 1, sharex=True, squeeze=False)[:, 0])
    for ax, (sessions, c, words) in zip(axes, panels, strict=False):
        for s in sessions:
            ys = [t.number(c.name) for t in s.trials]
            pts = [y for y in ys if y is not None]
            ax.plot([_when(s)] * len(pts), pts, ".", color=BLUE, alpha=0.35)
        ax.plot(
            [_when(s) for s in sessions],
            [_mean([t.number(c.name) for t in s.trials]) for s in sessions],
            "o-",
            color=BLUE,
            label="session mean",
        )
        ax.set_ylabel(axis_label(c), fontsize=8)
        _set_scale(ax, c)
        ax.grid(alpha=0.3)
        ax.set_title(words, fontsize=9)
    rest = axes[len(panels) :]
    if shares:
        ax = rest.pop(0)
        for (sessions, c), color in zip(shares, (RED, ORANGE), strict=False):
            ax.plot(
                [_when(s) for s in sessions],
                [
                    _mean([t.number(c.name) for t in s.trials if t.kind == "assisted"])
                    for s in sessions
                ],
                "s-",
                color=color,
                label=f"{c.label} ({c.unit})",
            )
        ax.set_ylabel("% of the maximum", fontsize=8)
        ax.set_ylim(0, 105)
        ax.grid(alpha=0.3)
        ax.set_title("Assistance given over each assisted trial (session mean)", fontsize=9)
        if len(shares) > 1:
            ax.legend(fontsize=7, loc="best")
    if assessments:
        ax = rest.pop(0)
        # the ARAT hollow and larger, the WMFT filled and smaller: on one day neither hides the
        # other; each in its own points, its maximum named
        top = 0.0
        for instrument, color, style in (
            ("ARAT", PURPLE, {"markersize": 10, "markerfacecolor": "none", "markeredgewidth": 1.6}),
            ("WMFT", GREEN, {"markersize": 5}),
        ):
            rows_a = [a for a in assessments if a.instrument == instrument]
            if rows_a:
                top = max(top, rows_a[0].max_score)
                ax.plot(
                    [a.assessed_at for a in rows_a],
                    [a.score for a in rows_a],
                    "o:",
                    color=color,
                    label=f"{instrument} (of {rows_a[0].max_score:g})",
                    **style,
                )
        ax.set_ylabel("score (points)", fontsize=8)
        ax.set_ylim(0, top * 1.05 if top else 1.0)
        ax.grid(alpha=0.3)
        ax.set_title("Clinical scores", fontsize=9)
        ax.legend(fontsize=7, loc="best")
    last = axes[-1]
    # the time axis spans what is plotted, a day either side at least, in dates a person reads
    when = [_when(s) for sessions, _, _ in panels for s in sessions]
    when += [a.assessed_at for a in assessments]
    if when:
        lo, hi = min(when), max(when)
        pad = max(timedelta(days=1), (hi - lo) * 0.05)
        last.set_xlim(lo - pad, hi + pad)
        # the days as the clinic has them (a session at 23:30 UTC may be the next day there)
        # a tick a day (never hours: each labelled with its date) over a short span
        short = (hi - lo) + 2 * pad <= timedelta(days=10)
        ticks = DayLocator(tz=zone) if short else AutoDateLocator(tz=zone, minticks=3, maxticks=8)  # type: ignore[no-untyped-call]
        last.xaxis.set_major_locator(ticks)
        last.xaxis.set_major_formatter(DateFormatter("%d %b %Y", tz=zone))  # type: ignore[no-untyped-call]
    axes[0].figure.suptitle("Progress across sessions", fontsize=10)
    fig.autofmt_xdate()
    fig.tight_layout()
    return _png(fig)
