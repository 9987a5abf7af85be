"""The report's figures (matplotlib, object API: no pyplot state, safe in worker threads)."""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from datetime import datetime

from matplotlib.figure import Figure

from backend.reports.data import AssessmentRow, SessionData, TrialRow, TrialSignals

DPI = 200
BLUE, RED, ORANGE, PURPLE, GREEN, GREY = (
    "#1565c0",
    "#c62828",
    "#ef6c00",
    "#6a1b9a",
    "#2e7d32",
    "#777777",
)


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, bbox_inches="tight")
    return buf.getvalue()


def _nan(v: float | None) -> float:
    return math.nan if v is None else float(v)


def across_trials(trials: Sequence[TrialRow], unit: str) -> bytes:
    """FA per trial (cf. seed 1 Fig. 8) above the assistance per trial (Fig. 9)."""
    fig = Figure(figsize=(7.0, 4.4))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    x = [t.index for t in trials]
    ax1.plot(x, [_nan(t.fa) for t in trials], "o-", color=BLUE, label="FA")
    ax1.set_ylabel("FA (0-4)")
    ax1.set_ylim(0, 4.1)
    ax1.grid(alpha=0.3)
    ax1.set_title("Functional ability and assistance per trial", fontsize=10)
    if unit == "N.m":
        ax2.plot(x, [_nan(t.tau_aan_nm) for t in trials], "o-", color=RED, label="tau_AAN")
    ax2.plot(x, [_nan(t.mean_torque_nm) for t in trials], "s--", color=ORANGE, label="mean")
    ax2.set_ylabel(f"assistance ({unit})")
    ax2.set_xlabel("trial")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8, loc="upper right")
    ax2.set_xticks(x)
    fig.tight_layout()
    return _png(fig)


def trial_over_time(sig: TrialSignals) -> bytes:
    """One trial's joint angle (above) and reference / applied / patient torque (below)."""
    fig = Figure(figsize=(7.0, 4.4))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(sig.t, [math.degrees(a) for a in sig.angle_rad], color=BLUE)
    ax1.set_ylabel("joint angle (deg)")
    ax1.grid(alpha=0.3)
    ax1.set_title(f"Trial {sig.trial_index} over time", fontsize=10)
    ax2.plot(sig.t, sig.tau_ref, "--", color=PURPLE, label="reference")
    ax2.plot(sig.t, sig.tau_applied, color=RED, label="applied")
    ax2.plot(sig.t, sig.tau_patient, color=GREEN, label="patient")
    ax2.set_ylabel("torque (N.m)")
    ax2.set_xlabel("time (s)")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8, loc="upper right", ncols=3)
    fig.tight_layout()
    return _png(fig)


def _mean(values: Sequence[float | None]) -> float:
    xs = [v for v in values if v is not None]
    return sum(xs) / len(xs) if xs else math.nan


def progress(sessions: Sequence[SessionData], assessments: Sequence[AssessmentRow]) -> bytes:
    """Per session over time: mean FA, mean assistance (% of max); beside them the therapist's
    ARAT / WMFT scores as % of each scale's maximum."""
    fig = Figure(figsize=(7.0, 5.0))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    when: list[datetime] = [s.session.started_at or s.session.created_at for s in sessions]
    ax1.plot(when, [_mean([t.fa for t in s.trials]) for s in sessions], "o-", color=BLUE)
    ax1.set_ylabel("mean FA (0-4)")
    ax1.set_ylim(0, 4.1)
    ax1.grid(alpha=0.3)
    ax1.set_title("Progress across sessions", fontsize=10)
    pct = [_mean([t.torque_pct for t in s.trials if t.kind == "assisted"]) for s in sessions]
    ax2.plot(when, pct, "s-", color=RED, label="assistance (% of max)")
    for instrument, color in (("ARAT", PURPLE), ("WMFT", GREEN)):
        rows = [a for a in assessments if a.instrument == instrument]
        if rows:
            ax2.plot(
                [a.assessed_at for a in rows],
                [100.0 * a.score / a.max_score for a in rows],
                "D:",
                color=color,
                label=f"{instrument} (% of {rows[0].max_score:g})",
            )
    ax2.set_ylabel("% of maximum")
    ax2.set_ylim(0, 105)
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8, loc="best")
    fig.autofmt_xdate()
    fig.tight_layout()
    return _png(fig)
