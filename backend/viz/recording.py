"""Rerun recordings of a protocol, laid out for a therapist: the device's assistance against the
patient's own torque with the limit drawn (N·m; forces in N and the distance from the path in mm
for the circle), the phase of the task in words, the arm (or hand) in frame, the joint angle in
degrees and FA per trial (0-4); colour-blind safe colours and legends logged as static styles.
Logged in columns (``send_columns``), never per control tick (rerun-notes.md: ~0.4 µs a sample in
columns against ~40 µs a ``log`` call).

This module takes plain arrays; it imports neither mujoco nor the simulator.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import ClassVar

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import NDArray

APP_ID = "reachassist"
#: what a live view's time series show: the last this many seconds of the session (s). Each frame
#: then draws a bounded number of points, whatever the session's length (a viewer drawing the
#: whole session fell further behind as it went on, on a PC without a GPU). The recorded view of
#: an ended session shows all of it (:meth:`ExoView.finish`, :meth:`CircleView.finish`).
LIVE_WINDOW_S = 15.0
STATE_NAMES = {
    0: "Q0 rest",
    1: "Q1 partial adduction (pick)",
    2: "Q2 abduction (carry)",
    3: "Q3 adduction (return)",
    4: "Q4 elbow flexion (to mouth)",
    5: "Q5 elbow extension (to table)",
    6: "Q6 end",
}


@dataclass(frozen=True)
class ArmGeometry:
    """Segment lengths (m) and the shoulder's position (m) for drawing the arm."""

    upper_arm_m: float
    forearm_m: float
    hand_m: float
    shoulder: tuple[float, float, float] = (0.0, 0.0, 1.0)


@dataclass(frozen=True)
class TrialTrace:
    """What the recording needs of one trial (signals as recorded by the runner)."""

    index: int
    fa: float | None
    signals: Mapping[str, NDArray[np.float64]]
    events: Sequence[Mapping[str, object]] = ()


#: what a therapist reads for each automaton state (the words of frontend/src/lib/format.ts)
PHASE_WORDS = {
    "Q0": "Rest",
    "Q1": "Reaching to the bottle",
    "Q2": "Carrying the bottle",
    "Q3": "Returning",
    "Q4": "Bringing the bottle to the mouth",
    "Q5": "Back to the table",
    "Q6": "End of therapy",
}

# colour-blind safe (Okabe-Ito): blue and orange never look alike, grey is the limit
DEVICE_BLUE = (0, 114, 178)
PATIENT_ORANGE = (230, 159, 0)
LIMIT_GREY = (128, 128, 128)
FA_GREEN = (0, 158, 115)
NORMAL_VERMILION = (213, 94, 0)

#: the static series styles of each recording (entity path -> colour, legend name, width in points)
EXO_STYLES: dict[str, tuple[tuple[int, int, int], str, float]] = {
    "assistance/device": (DEVICE_BLUE, "Device assistance", 2.5),
    "assistance/patient": (PATIENT_ORANGE, "Patient's own torque", 1.5),
    "assistance/limit_upper": (LIMIT_GREY, "Limit", 0.75),
    "assistance/limit_lower": (LIMIT_GREY, "Limit", 0.75),
    "angle/task_joint": (DEVICE_BLUE, "Task joint", 2.0),
}
CIRCLE_STYLES: dict[str, tuple[tuple[int, int, int], str, float]] = {
    "forces/normal": (NORMAL_VERMILION, "Normal (back to the path)", 2.5),
    "forces/tangential": (DEVICE_BLUE, "Tangential (along the path)", 2.5),
    "forces/limit": (LIMIT_GREY, "Limit", 0.75),
    "distance/d": (DEVICE_BLUE, "Distance from the path", 2.0),
    "distance/free_band": (LIMIT_GREY, "Free band r_s", 0.75),
}


def phase_in_words(state: object) -> str:
    """The words of an automaton state (``"Q4"``), else the state as given."""
    return PHASE_WORDS.get(str(state), str(state))


def _legend() -> rrb.PlotLegend:
    return rrb.PlotLegend(corner=rrb.Corner2D.LeftBottom, visible=True)


def _panels() -> tuple[rrb.BlueprintPanel, rrb.SelectionPanel, rrb.TimePanel]:
    """Side panels collapsed and the time panel hidden, so the plots get the height their axis
    ticks need at 800x450; the viewer's toolbar opens them again."""
    return (
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="hidden"),
    )


def _last(seconds: float) -> rrb.VisibleTimeRange:
    """The last ``seconds`` of the session's time line up to the time the viewer shows."""
    return rrb.VisibleTimeRange(
        "time",
        start=rrb.TimeRangeBoundary.cursor_relative(seconds=-seconds),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )


def _window(live: bool) -> list[rrb.VisibleTimeRange] | None:
    """The time a view shows: the live window (:data:`LIVE_WINDOW_S` up to the time shown) while
    the session runs, everything (the default) in its recording."""
    return [_last(LIVE_WINDOW_S)] if live else None


def _phase_view(name: str, live: bool = False) -> rrb.StateTimelineView:
    return rrb.StateTimelineView(origin="phase", name=name, time_ranges=_window(live))


def arm_eye(geom: ArmGeometry | None = None) -> rrb.EyeControls3D:
    """A camera in front of the patient, a little to the right and above, that keeps the whole
    arm (hanging, flexed or swung) and the table in frame."""
    g = geom or ArmGeometry(0.30, 0.26, 0.08, (0.0, 0.0, 1.05))
    sx, sy, sz = g.shoulder
    reach = g.upper_arm_m + g.forearm_m + g.hand_m
    target = (sx + 0.45 * reach, sy - 0.05, sz - 0.6 * g.upper_arm_m)
    d = 2.0 * reach
    return rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital,
        position=(target[0] + 0.45 * d, target[1] - 0.85 * d, target[2] + 0.45 * d),
        look_target=target,
        eye_up=(0.0, 0.0, 1.0),
    )


def exo_blueprint(
    tau0: float | None = None, geom: ArmGeometry | None = None, *, live: bool = False
) -> rrb.Blueprint:
    """Assistance on top (device and patient torque, the limit +-``tau0`` N·m, a fixed axis
    around it), the phase in words, then the arm, the joint angle (°) and FA per trial (0-4);
    ``live``: the time series show the live window (:data:`LIVE_WINDOW_S`)."""
    span = 1.2 * tau0 if tau0 else None
    assistance = rrb.TimeSeriesView(
        origin="assistance",
        name="Assistance: torque (N·m)",
        axis_y=rrb.ScalarAxis(range=(-span, span)) if span else None,
        plot_legend=_legend(),
        time_ranges=_window(live),
    )
    angle = rrb.TimeSeriesView(
        origin="angle",
        name="Joint angle (°)",
        plot_legend=rrb.PlotLegend(visible=False),
        time_ranges=_window(live),
    )
    fa = rrb.TimeSeriesView(
        origin="trials",
        name="FA (0-4)",
        axis_y=rrb.ScalarAxis(range=(0.0, 4.0)),
        plot_legend=rrb.PlotLegend(visible=False),
    )
    return rrb.Blueprint(
        rrb.Vertical(
            assistance,
            rrb.Horizontal(
                rrb.Spatial3DView(origin="world", name="Arm", eye_controls=arm_eye(geom)),
                rrb.Vertical(
                    _phase_view("Phase of the task", live),
                    rrb.Horizontal(angle, fa, column_shares=[3, 2]),
                    row_shares=[5, 6],
                ),
                column_shares=[3, 5],
            ),
            row_shares=[9, 8],
        ),
        *_panels(),
    )


def log_styles(
    rec: rr.RecordingStream, styles: Mapping[str, tuple[tuple[int, int, int], str, float]]
) -> None:
    """Colour, legend name and width of each series (static: they hold for the whole session)."""
    for path, (color, name, width) in styles.items():
        rec.log(path, rr.SeriesLines(colors=[color], names=[name], widths=[width]), static=True)


def log_exo_styles(rec: rr.RecordingStream) -> None:
    """The exoskeleton recording's series styles and the FA markers."""
    log_styles(rec, EXO_STYLES)
    rec.log(
        "trials/fa",
        rr.SeriesPoints(colors=[FA_GREEN], names=["FA"], markers=["circle"], marker_sizes=[6.0]),
        static=True,
    )


def _axis_angle_quats(
    axis: tuple[float, float, float], angles: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Quaternions (x, y, z, w) of rotations by ``angles`` (rad) about a unit ``axis``."""
    half = 0.5 * angles
    s = np.sin(half)
    return np.stack([axis[0] * s, axis[1] * s, axis[2] * s, np.cos(half)], axis=1)


def log_static_arm(rec: rr.RecordingStream, geom: ArmGeometry) -> None:
    """The segments as capsules, each in its joint's frame (logged once)."""
    rec.log(
        "world/table",
        rr.Boxes3D(
            centers=[[0.35, -0.05, geom.shoulder[2] - geom.upper_arm_m - 0.03]],
            half_sizes=[[0.40, 0.45, 0.02]],
            colors=[[150, 110, 80]],
        ),
        static=True,
    )
    rec.log("world/shoulder", rr.Transform3D(translation=geom.shoulder), static=True)
    rec.log(
        "world/shoulder/upper_arm/geom",
        rr.Capsules3D(
            lengths=[geom.upper_arm_m],
            radii=[0.045],
            translations=[[0.0, 0.0, -geom.upper_arm_m]],
            colors=[[220, 180, 150]],
        ),
        static=True,
    )
    rec.log(
        "world/shoulder/upper_arm/elbow",
        rr.Transform3D(translation=[0.0, 0.0, -geom.upper_arm_m]),
        static=True,
    )
    # a capsule runs along +z: turn it onto +x for the forearm and hand
    to_x = rr.RotationAxisAngle(axis=[0.0, 1.0, 0.0], angle=rr.Angle(rad=math.pi / 2))
    rec.log(
        "world/shoulder/upper_arm/elbow/forearm/geom",
        rr.Capsules3D(
            lengths=[geom.forearm_m + geom.hand_m],
            radii=[0.035],
            rotation_axis_angles=[to_x],
            colors=[[220, 180, 150]],
        ),
        static=True,
    )


def _every(n: int, offset: int, step: int) -> slice:
    """The samples of a block whose index in the trial (``offset`` + i) is a multiple of ``step``,
    so that blocks sent one after another decimate like the whole trial at once."""
    return slice((-offset) % step, n, step)


def _log_limits(
    rec: rr.RecordingStream, times: NDArray[np.float64], paths: Mapping[str, float]
) -> None:
    """Constant lines (a limit) over a block: the value at the block's first and last time."""
    if times.size == 0:
        return
    ends = np.array([times[0], times[-1]], dtype=np.float64)
    col = [rr.TimeColumn("time", duration=ends)]
    for path, value in paths.items():
        rec.send_columns(path, indexes=col, columns=rr.Scalars.columns(scalars=np.full(2, value)))


def log_exo_block(
    rec: rr.RecordingStream,
    s: Mapping[str, NDArray[np.float64]],
    offset: int = 0,
    decimate_3d: int = 40,
    decimate_plots: int = 10,
    tau0: float | None = None,
) -> None:
    """Send a block of one trial's signals as columns (time line ``time``, seconds of session
    time); ``offset`` is the number of samples of the trial sent before this block; ``tau0``
    (N·m), the session's assistance limit, is drawn as +-``tau0`` over the block when given."""
    t = np.asarray(s["t"], dtype=np.float64)
    if t.size == 0:
        return
    k = _every(t.size, offset, decimate_plots)
    times = rr.TimeColumn("time", duration=t[k])
    series = {
        "assistance/device": s["tau_applied"][k],
        "assistance/patient": s["tau_patient"][k],
        "angle/task_joint": np.degrees(s["q"][k]),
        "signals/reference_torque": s["tau_ref"][k],
        "signals/state_code": s["state"][k],
        "signals/assist": s["assist"][k],
    }
    for path, values in series.items():
        rec.send_columns(path, indexes=[times], columns=rr.Scalars.columns(scalars=values))
    if tau0:
        _log_limits(
            rec, t, {"assistance/limit_upper": abs(tau0), "assistance/limit_lower": -abs(tau0)}
        )
    j = _every(t.size, offset, decimate_3d)
    if t[j].size == 0:
        return
    t3 = rr.TimeColumn("time", duration=t[j])
    qs = np.asarray(s.get("q_shoulder", np.zeros_like(t)), dtype=np.float64)[j]
    qe = np.asarray(s.get("q_elbow", np.zeros_like(t)), dtype=np.float64)[j]
    rec.send_columns(
        "world/shoulder/upper_arm",
        indexes=[t3],
        columns=rr.Transform3D.columns(quaternion=_axis_angle_quats((0.0, 0.0, 1.0), qs)),
    )
    rec.send_columns(
        "world/shoulder/upper_arm/elbow/forearm",
        indexes=[t3],
        columns=rr.Transform3D.columns(quaternion=_axis_angle_quats((0.0, -1.0, 0.0), qe)),
    )


def event_in_words(ev: Mapping[str, object]) -> str:
    """The phase an event starts, in words: an automaton transition or a lap of the circle."""
    if "to_state" in ev:
        words = phase_in_words(ev["to_state"])
        return f"{words} (trial {ev['trial']})" if ev.get("trial") else words
    if "lap" in ev:
        mode = ev.get("mode")
        return f"Lap {ev['lap']}" + (f" ({mode})" if mode else "")
    return str(dict(ev))


def log_event(rec: rr.RecordingStream, ev: Mapping[str, object]) -> None:
    """An event at its time: the phase it starts in words (the phase timeline) and a text line
    with the automaton's codes."""
    rec.set_time("time", duration=float(ev["t"]))  # type: ignore[arg-type]
    words = event_in_words(ev)
    rec.log("phase", rr.StateChange(state=[words]))
    if "to_state" in ev:
        line = (
            f"trial {ev.get('trial')}: {ev.get('from_state')} -> {ev.get('to_state')} "
            f"({ev.get('eps')}): {words}"
        )
    else:
        line = words
    rec.log("events", rr.TextLog(line))


#: the session's end on its main plot: a red cross at zero (no assistance) at its last sample
END_MARK_RGB = (200, 30, 30)


def log_session_end(
    rec: rr.RecordingStream,
    plot: str,
    t_s: float,
    words: str,
    reason: str | None,
    completed: bool,
) -> None:
    """How the session ended, at its last sample (``t_s``, s): a marker named so ("Session
    emergency-stopped") on the view's main plot (``plot``, its entity path), the phase
    timeline's last state, and a line of the events with why (a warning unless it completed).
    The view a therapist was watching keeps its last picture, with the stop on it."""
    mark = f"Session {words}"
    path = f"{plot}/session_end"
    rec.log(
        path,
        rr.SeriesPoints(
            colors=[END_MARK_RGB], names=[mark], markers=["cross"], marker_sizes=[10.0]
        ),
        static=True,
    )
    rec.set_time("time", duration=t_s)
    rec.log(path, rr.Scalars([0.0]))
    rec.log("phase", rr.StateChange(state=[mark]))
    level = rr.TextLogLevel.INFO if completed else rr.TextLogLevel.WARN
    rec.log("events", rr.TextLog(f"{mark}: {reason}" if reason else mark, level=level))


def log_fa(rec: rr.RecordingStream, times_s: Sequence[float], fa: Sequence[float]) -> None:
    """FA per trial (0-4), a point at each trial's end."""
    if len(times_s):
        rec.send_columns(
            "trials/fa",
            indexes=[rr.TimeColumn("time", duration=list(times_s))],
            columns=rr.Scalars.columns(scalars=list(fa)),
        )


def log_exo_trials(
    rec: rr.RecordingStream,
    trials: Iterable[TrialTrace],
    decimate_3d: int = 40,
    decimate_plots: int = 10,
    tau0: float | None = None,
) -> None:
    """Send each trial's signals, events and FA (``tau0``: see :func:`log_exo_block`)."""
    fa_t: list[float] = []
    fa_v: list[float] = []
    for tr in trials:
        t = np.asarray(tr.signals["t"], dtype=np.float64)
        if t.size == 0:
            continue
        log_exo_block(rec, tr.signals, 0, decimate_3d, decimate_plots, tau0)
        for ev in tr.events:
            log_event(rec, ev)
        if tr.fa is not None:
            fa_t.append(float(t[-1]))
            fa_v.append(float(tr.fa))
    log_fa(rec, fa_t, fa_v)


#: One thread at a time in the SDK's calls that touch its process-wide registry of streams:
#: making a stream, building and sending a blueprint, disconnecting one and cleaning up the
#: orphans. Two threads in them at once (a session starting while another ends: the storm test,
#: rerun-sdk 0.41) deadlocked the service: one waited in ``flush_and_cleanup_orphaned_recordings``
#: for the registry, another held it in ``new_blueprint`` waiting for the GIL, and every other
#: thread, the event loop's included, waited for the GIL.
SDK_LOCK = threading.RLock()


def open_stream(recording_id: str, *sinks: object) -> rr.RecordingStream:
    """A recording stream of this application with the given sinks."""
    with SDK_LOCK:
        rec = rr.RecordingStream(APP_ID, recording_id=recording_id)
        rec.set_sinks(*sinks)  # type: ignore[arg-type]
    return rec


def start_exo_recording(
    rec: rr.RecordingStream, geom: ArmGeometry, tau0: float | None = None, *, live: bool = False
) -> None:
    """Blueprint, series styles and the static scene of an exoskeleton recording; ``tau0`` (N·m)
    fixes the assistance axis around the session's limit; ``live``: the live blueprint."""
    send_blueprint(rec, exo_blueprint(tau0, geom, live=live))
    log_exo_styles(rec)
    log_static_arm(rec, geom)


def write_exo_rrd(
    path: str | Path,
    recording_id: str,
    geom: ArmGeometry,
    trials: Iterable[TrialTrace],
    tau0: float | None = None,
) -> Path:
    """Write an .rrd file of an exoskeleton protocol (``tau0``: the session's limit, N·m)."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    rec = open_stream(recording_id, rr.FileSink(str(out)))
    try:
        start_exo_recording(rec, geom, tau0)
        log_exo_trials(rec, trials, tau0=tau0)
    finally:
        close_stream(rec)
    return out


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
    trail = _last(2.0)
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
                    plot_legend=_legend(),
                    time_ranges=_window(live),
                ),
                rrb.TimeSeriesView(
                    origin="distance",
                    name="Distance from the path (mm)",
                    axis_y=rrb.ScalarAxis(range=(0.0, d_top)) if d_top else None,
                    plot_legend=_legend(),
                    time_ranges=_window(live),
                ),
                _phase_view("Lap", live),
                row_shares=[4, 4, 2],
            ),
            column_shares=[2, 3],
        ),
        *_panels(),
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
    k = _every(t.size, offset, decimate)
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
    _log_limits(rec, t, limits)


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
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    rec = open_stream(recording_id, rr.FileSink(str(out)))
    try:
        start_circle_recording(rec, geom, force_limit_n, r_s_m)
        for lap in laps:
            log_circle_block(rec, lap.signals, 0, decimate, force_limit_n, r_s_m)
            for ev in lap.events:
                log_event(rec, ev)
    finally:
        close_stream(rec)
    return out


def send_blueprint(rec: rr.RecordingStream, blueprint: rrb.Blueprint) -> None:
    """``rec.send_blueprint(blueprint)`` without its leak: rerun-sdk 0.41 builds the blueprint
    in a stream of its own that it never disconnects, and that stream's two threads (a batcher
    and its sender) outlive it, one pair a session for the service's life (found by the soak:
    41 sessions, 80 threads). Here the blueprint's stream is the SDK's own, built the SDK's
    way, and disconnected once its contents are sent: the same bytes in the file."""
    import rerun_bindings as bindings
    from rerun.recording_stream import RecordingStream, get_application_id

    with SDK_LOCK:
        stream = RecordingStream._from_native(
            bindings.new_blueprint(
                application_id=get_application_id(recording=rec) or APP_ID,
                make_default=False,
                make_thread_default=False,
                default_enabled=True,
            )
        )
        try:
            stream.set_time("blueprint", sequence=0)
            blueprint.to_blueprint()._log_to_stream(stream)
            storage = stream.memory_recording().storage
            bindings.send_blueprint(storage, True, True, recording=rec.to_native())
            del storage
        finally:
            stream.flush()
            stream.disconnect()
            del stream
            bindings.flush_and_cleanup_orphaned_recordings()


def close_stream(rec: rr.RecordingStream) -> None:
    """Flush, disconnect and drop a stream without leaking its threads (rerun-notes.md, 1)."""
    with SDK_LOCK:
        try:
            rec.flush()
        finally:
            rec.disconnect()
            del rec
            try:
                import rerun_bindings

                rerun_bindings.flush_and_cleanup_orphaned_recordings()
            except (ImportError, AttributeError):  # pragma: no cover - older or newer SDKs
                pass


# -- one view per device: what the recording draws and how it logs a device's signals ----------


@dataclass(frozen=True)
class ExoView:
    """The exoskeleton's recording: the patient's arm, joint torques against tau0."""

    geom: ArmGeometry
    tau0: float | None = None
    #: the plot a therapist watches (the session's end is marked on it)
    plot: ClassVar[str] = "assistance"

    def start(self, rec: rr.RecordingStream, *, live: bool = False) -> None:
        start_exo_recording(rec, self.geom, tau0=self.tau0, live=live)

    def finish(self, rec: rr.RecordingStream) -> None:
        """A live recording at its end: the recorded view's blueprint (the whole session)."""
        send_blueprint(rec, exo_blueprint(self.tau0, self.geom))

    def block(
        self, rec: rr.RecordingStream, s: Mapping[str, NDArray[np.float64]], offset: int
    ) -> None:
        log_exo_block(rec, s, offset, tau0=self.tau0)

    def write(self, path: str | Path, recording_id: str, trials: Iterable[TrialTrace]) -> Path:
        return write_exo_rrd(path, recording_id, self.geom, trials, tau0=self.tau0)

    def changed(self, name: str, value: float) -> ExoView:
        """The view once a setting changed between trials: the limit drawn is the new tau0."""
        return replace(self, tau0=value) if name == "tau0" else self

    def result(
        self, rec: rr.RecordingStream, index: int, t_start: float, t_end: float, result: object
    ) -> None:
        """A finished trial: its FA, at the time of its last sample."""
        fa = getattr(result, "fa", None)
        if isinstance(fa, float):
            log_fa(rec, [t_end], [fa])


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


DeviceView = ExoView | CircleView
