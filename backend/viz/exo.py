"""The exoskeleton's Rerun recording: the arm in frame, the joint angle, the torques against
the patient's own with the limit drawn, the phase and FA per trial (:class:`ExoView`)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import ClassVar

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import NDArray

from backend.viz.recording import (
    EXO_STYLES,
    FA_GREEN,
    TrialTrace,
    every,
    file_recording,
    legend,
    log_event,
    log_fa,
    log_limits,
    log_styles,
    panels,
    phase_view,
    send_blueprint,
    window,
)


@dataclass(frozen=True)
class ArmGeometry:
    """Segment lengths (m) and the shoulder's position (m) for drawing the arm."""

    upper_arm_m: float
    forearm_m: float
    hand_m: float
    shoulder: tuple[float, float, float] = (0.0, 0.0, 1.0)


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
        plot_legend=legend(),
        time_ranges=window(live),
    )
    angle = rrb.TimeSeriesView(
        origin="angle",
        name="Joint angle (°)",
        plot_legend=rrb.PlotLegend(visible=False),
        time_ranges=window(live),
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
                    phase_view("Phase of the task", live),
                    rrb.Horizontal(angle, fa, column_shares=[3, 2]),
                    row_shares=[5, 6],
                ),
                column_shares=[3, 5],
            ),
            row_shares=[9, 8],
        ),
        *panels(),
    )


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
    k = every(t.size, offset, decimate_plots)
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
        log_limits(
            rec, t, {"assistance/limit_upper": abs(tau0), "assistance/limit_lower": -abs(tau0)}
        )
    j = every(t.size, offset, decimate_3d)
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
    with file_recording(path, recording_id) as rec:
        start_exo_recording(rec, geom, tau0)
        log_exo_trials(rec, trials, tau0=tau0)
    return Path(path)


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
