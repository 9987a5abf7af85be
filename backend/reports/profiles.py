"""What a report singles out of each device's results: the one judgement the declarations
(``backend.sim.results``) do not make. Everything else (columns, labels, units, formats, the
legend) is derived from the result class.

A profile is keyed by the device's result class: its headline measure (what the summary trends
and the progress plot follows), whether higher is better, the thresholds of a trend and of a
clear change, the assistance measures plotted per trial, the measure that is a share of the
device's maximum, the level measure and the plot of one representative trial. A device without
a profile gets a report of its declared measures with no headline.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

from backend.devices.registry import device
from backend.reports import plots
from backend.reports.data import Column, TrialSignals, column
from backend.sim.results import CircleLapResult, ExoTrialResult
from backend.sim.tasks import CIRCLE_CENTER, CIRCLE_RADIUS


@dataclass(frozen=True)
class Profile:
    headline: str | None = None
    higher_is_better: bool = True
    trend_per_trial: float = 0.0  # a slope beyond this (per trial) is "rising" / "falling"
    clear_change: float = 0.0  # a change between sessions below this is "no clear change"
    assistance: tuple[str, ...] = ()
    share_of_max: str | None = None  # mean assistance as % of the device's maximum
    level: str | None = None  # the ARAT-adapted level the controller assists from
    limit_param: str | None = None  # the session parameter "% of max" refers to
    trial_plot: Callable[[TrialSignals], bytes] | None = None
    signals: tuple[str, ...] = ()  # the signals the trial plot needs


PROFILES: dict[type, Profile] = {
    ExoTrialResult: Profile(
        headline="fa",
        trend_per_trial=0.02,
        clear_change=0.1,  # on the 0-4 scale
        assistance=("tau_aan_nm", "mean_torque_nm"),
        share_of_max="torque_pct",
        level="ranked_level",
        limit_param="tau0",
        trial_plot=plots.trial_over_time,
        signals=("t", "q", "tau_ref", "tau_applied", "tau_patient"),
    ),
    CircleLapResult: Profile(
        headline="mae_mm",
        higher_is_better=False,
        trend_per_trial=0.5,  # mm per lap
        clear_change=1.0,  # mm
        assistance=("anaf_n", "ataf_n"),
        limit_param="force_limit_n",
        trial_plot=functools.partial(
            plots.lap_over_time, center=CIRCLE_CENTER[:2], radius=CIRCLE_RADIUS
        ),
        signals=("t", "x", "y", "f_an", "f_at"),
    ),
}


@dataclass(frozen=True)
class DeviceReport:
    """A device's profile with its columns resolved."""

    kind: str
    noun: str
    profile: Profile
    headline: Column | None
    assistance: tuple[Column, ...]
    share_of_max: Column | None
    level: Column | None


@functools.cache
def report_of(device_kind: str) -> DeviceReport:
    spec = device(device_kind)
    p = PROFILES.get(spec.result, Profile())

    def col(name: str | None) -> Column | None:
        return None if name is None else column(device_kind, name)

    return DeviceReport(
        kind=device_kind,
        noun=spec.result_noun,
        profile=p,
        headline=col(p.headline),
        assistance=tuple(c for c in (col(n) for n in p.assistance) if c is not None),
        share_of_max=col(p.share_of_max),
        level=col(p.level),
    )
