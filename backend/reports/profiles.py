"""What a report singles out of each device's results: the one judgement the declarations
(``backend.sim.results``) do not make. Everything else (columns, labels, units, formats, the
legend) is derived from the result class.

A device declares its profile in its registry entry (``DeviceSpec.report``, a ``ReportProfile``):
its headline measure (what the summary trends and the progress plot follows), whether higher is
better, the thresholds of a trend and of a clear change, the assistance measures plotted per
trial, the measure that is a share of the device's maximum, the level measure and the kind of
plot of one representative trial. A device without one gets a report of its declared measures
with no headline.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

from backend.devices.registry import device
from backend.reports import plots
from backend.reports.data import Column, TrialSignals, column
from backend.vocabulary.declare import ReportProfile

#: the kinds of plot of one representative trial a device's profile may name
TRIAL_PLOTS: dict[str, Callable[..., bytes]] = {
    "trial_over_time": plots.trial_over_time,
    "lap_over_time": plots.lap_over_time,
}


@dataclass(frozen=True)
class DeviceReport:
    """A device's profile with its columns resolved."""

    kind: str
    noun: str
    profile: ReportProfile
    trial_plot: Callable[[TrialSignals], bytes] | None
    headline: Column | None
    assistance: tuple[Column, ...]
    share_of_max: Column | None
    share_of_time: Column | None
    share_while_on: Column | None
    level: Column | None


@functools.cache
def report_of(device_kind: str) -> DeviceReport:
    spec = device(device_kind)
    p = spec.report
    plot = (
        functools.partial(TRIAL_PLOTS[p.trial_plot], **dict(p.plot_params))
        if p.trial_plot is not None
        else None
    )

    def col(name: str | None) -> Column | None:
        return None if name is None else column(device_kind, name)

    return DeviceReport(
        kind=device_kind,
        noun=spec.result_noun,
        profile=p,
        trial_plot=plot,
        headline=col(p.headline),
        assistance=tuple(c for c in (col(n) for n in p.assistance) if c is not None),
        share_of_max=col(p.share_of_max),
        share_of_time=col(p.share_of_time),
        share_while_on=col(p.share_while_on),
        level=col(p.level),
    )
