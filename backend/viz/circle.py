"""The end effector's Rerun recording: the circle and the hand's path, the guiding and pushing
forces with the limit and the free band, the distance from the path (:class:`CircleView`)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import NDArray

from backend.viz.recording import (
    CIRCLE_STYLES,
    DEVICE_BLUE,
    LIMIT_GREY,
    TrialTrace,
    every,
    file_recording,
    last,
    legend,
    log_event,
    log_limits,
    log_styles,
    panels,
    phase_view,
    send_blueprint,
    window,
)


@dataclass(frozen=True)
class CircleGeometry:
    """The circle to track: centre (m) and radius (m)."""

    center: tuple[float, float, float]
    radius: float


def circle_eye(geom: CircleGeometry) -> rrb.EyeControls3D:
    """From above the circle, slightly in front, so the whole circle and its band are in frame."""
    cx, cy, cz = geom.center
    h = 4.2 * geom.radius
    return rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital,
        position=(cx, cy - 0.35 * h, cz + h),
        look_target=(cx, cy, cz),
        eye_up=(0.0, 0.0, 1.0),
    )


def circle_blueprint(
    geom: CircleGeometry | None = None,
    force_limit_n: float | None = None,
    r_s_m: float | None = None,
    *,
    live: bool = False,
) -> rrb.Blueprint:
    """The hand on the circle (its last 2 s as a trail) beside the assistance forces (N, the limit
    drawn), the distance from the path (mm, the free band ``r_s`` drawn) and the lap; ``live``:
    the time series show the live window (:data:`LIVE_WINDOW_S`)."""
    g = geom or CircleGeometry((0.0, 0.5, 0.0), 0.13)
    d_top = max(50.0, 4.0 * r_s_m * 1e3) if r_s_m else None
    trail = last(2.0)
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(
                origin="world",
                name="Hand on the circle",
                eye_controls=circle_eye(g),
                time_ranges=[trail],
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(
                    origin="forces",
                    name="Assistance: forces (N)",
                    axis_y=rrb.ScalarAxis(range=(0.0, 1.1 * force_limit_n))
                    if force_limit_n
                    else None,
                    plot_legend=legend(),
                    time_ranges=window(live),
                ),
                rrb.TimeSeriesView(
                    origin="distance",
                    name="Distance from the path (mm)",
                    axis_y=rrb.ScalarAxis(range=(0.0, d_top)) if d_top else None,
                    plot_legend=legend(),
                    time_ranges=window(live),
                ),
                phase_view("Lap", live),
                row_shares=[4, 4, 2],
            ),
            column_shares=[2, 3],
        ),
        *panels(),
    )


def _ring(center: tuple[float, float, float], radius: float, n: int = 181) -> NDArray[np.float64]:
    cx, cy, cz = center
    a = np.linspace(0.0, 2 * math.pi, n)
    return np.stack([cx + radius * np.cos(a), cy + radius * np.sin(a), np.full_like(a, cz)], axis=1)


def start_circle_recording(
    rec: rr.RecordingStream,
    geom: CircleGeometry,
    force_limit_n: float | None = None,
    r_s_m: float | None = None,
    *,
    live: bool = False,
) -> None:
    """Blueprint, series styles and the target path of a circle-tracking recording;
    ``force_limit_n`` (N) and ``r_s_m`` (m, the free band) fix the plots' axes and draw the band
    around the path; ``live``: the live blueprint."""
    send_blueprint(rec, circle_blueprint(geom, force_limit_n, r_s_m, live=live))
    log_styles(rec, CIRCLE_STYLES)
    rec.log(
        "world/target",
        rr.LineStrips3D([_ring(geom.center, geom.radius)], colors=[[220, 40, 40]], radii=[0.002]),
        static=True,
    )
    if r_s_m:
        rings = [_ring(geom.center, geom.radius + r_s_m), _ring(geom.center, geom.radius - r_s_m)]
        rec.log(
            "world/free_band",
            rr.LineStrips3D(rings, colors=[LIMIT_GREY], radii=[0.001]),
            static=True,
        )
    rec.log(
        "world/hand",
        rr.Points3D.from_fields(radii=[0.005], colors=[DEVICE_BLUE]),
        static=True,
    )


def log_circle_block(
    rec: rr.RecordingStream,
    s: Mapping[str, NDArray[np.float64]],
    offset: int = 0,
    decimate: int = 4,
    force_limit_n: float | None = None,
    r_s_m: float | None = None,
) -> None:
    """Send a block of one lap's signals: the hand, its distance to the path (mm), the normal and
    tangential assistance forces (N); the force limit and the free band when given."""
    t = np.asarray(s["t"], dtype=np.float64)
    k = every(t.size, offset, decimate)
    if t[k].size == 0:
        return
    times = rr.TimeColumn("time", duration=t[k])
    pts = np.stack([s["x"][k], s["y"][k], s["z"][k]], axis=1)
    rec.send_columns("world/hand", indexes=[times], columns=rr.Points3D.columns(positions=pts))
    series = {
        "distance/d": s["d"][k] * 1e3,
        "forces/normal": s["f_an"][k],
        "forces/tangential": s["f_at"][k],
        "signals/k_ani": s["k_ani"][k],
        "signals/k_ati": s["k_ati"][k],
    }
    for path, values in series.items():
        rec.send_columns(path, indexes=[times], columns=rr.Scalars.columns(scalars=values))
    limits = {}
    if force_limit_n:
        limits["forces/limit"] = float(force_limit_n)
    if r_s_m:
        limits["distance/free_band"] = float(r_s_m) * 1e3
    log_limits(rec, t, limits)


def write_circle_rrd(
    path: str | Path,
    recording_id: str,
    geom: CircleGeometry,
    laps: Iterable[TrialTrace],
    decimate: int = 4,
    force_limit_n: float | None = None,
    r_s_m: float | None = None,
) -> Path:
    """Write an .rrd file of a circle-tracking protocol: the path, the hand, the forces, each
    lap's start (``force_limit_n``, N, and ``r_s_m``, m: see :func:`log_circle_block`)."""
    with file_recording(path, recording_id) as rec:
        start_circle_recording(rec, geom, force_limit_n, r_s_m)
        for lap in laps:
            log_circle_block(rec, lap.signals, 0, decimate, force_limit_n, r_s_m)
            for ev in lap.events:
                log_event(rec, ev)
    return Path(path)


@dataclass(frozen=True)
class CircleView:
    """The end effector's recording: the circle, the hand's path, the force field."""

    geom: CircleGeometry
    force_limit_n: float | None = None
    r_s_m: float | None = None
    #: the plot a therapist watches (the session's end is marked on it)
    plot: ClassVar[str] = "forces"

    def start(self, rec: rr.RecordingStream, *, live: bool = False) -> None:
        start_circle_recording(rec, self.geom, self.force_limit_n, self.r_s_m, live=live)

    def finish(self, rec: rr.RecordingStream) -> None:
        """A live recording at its end: the recorded view's blueprint (the whole session)."""
        send_blueprint(rec, circle_blueprint(self.geom, self.force_limit_n, self.r_s_m))

    def changed(self, name: str, value: float) -> CircleView:
        """No setting of the circle task changes during a session."""
        return self

    def block(
        self, rec: rr.RecordingStream, s: Mapping[str, NDArray[np.float64]], offset: int
    ) -> None:
        log_circle_block(rec, s, offset, force_limit_n=self.force_limit_n, r_s_m=self.r_s_m)

    def result(
        self, rec: rr.RecordingStream, index: int, t_start: float, t_end: float, result: object
    ) -> None:
        """A finished lap: "Lap i (behaviour)" on the phase timeline from its start."""
        mode = getattr(result, "subject_mode", None)
        log_event(rec, {"t": t_start, "lap": index, "mode": mode})

    def write(self, path: str | Path, recording_id: str, trials: Iterable[TrialTrace]) -> Path:
        return write_circle_rrd(
            path,
            recording_id,
            self.geom,
            trials,
            force_limit_n=self.force_limit_n,
            r_s_m=self.r_s_m,
        )
