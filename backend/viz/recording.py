"""Rerun recordings of a protocol: the 3D arm, joint angle, reference / applied / patient torque,
automaton state and FA per trial. Logged in columns (``send_columns``), never per control tick
(rerun-notes.md: ~0.4 µs a sample in columns against ~40 µs a ``log`` call).

This module takes plain arrays; it imports neither mujoco nor the simulator.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import NDArray

APP_ID = "reachassist"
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


def _blueprint(scene: str, plots: Sequence[tuple[str, str]]) -> rrb.Blueprint:
    """The 3D scene on the left, time series (origin, title) stacked on the right."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name=scene),
            rrb.Vertical(*(rrb.TimeSeriesView(origin=o, name=n) for o, n in plots)),
            column_shares=[2, 3],
        ),
        collapse_panels=True,
    )


def exo_blueprint() -> rrb.Blueprint:
    return _blueprint(
        "Arm",
        [
            ("signals/torque", "Torque (Nm)"),
            ("signals/angle", "Joint angle (deg)"),
            ("signals/state", "Automaton state"),
            ("trials", "FA per trial"),
        ],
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


def log_exo_block(
    rec: rr.RecordingStream,
    s: Mapping[str, NDArray[np.float64]],
    offset: int = 0,
    decimate_3d: int = 40,
    decimate_plots: int = 10,
) -> None:
    """Send a block of one trial's signals as columns (time line ``time``, seconds of session
    time); ``offset`` is the number of samples of the trial sent before this block."""
    t = np.asarray(s["t"], dtype=np.float64)
    if t.size == 0:
        return
    k = _every(t.size, offset, decimate_plots)
    times = rr.TimeColumn("time", duration=t[k])
    series = {
        "signals/angle/task_joint": np.degrees(s["q"][k]),
        "signals/torque/reference": s["tau_ref"][k],
        "signals/torque/applied": s["tau_applied"][k],
        "signals/torque/patient": s["tau_patient"][k],
        "signals/state/code": s["state"][k],
        "signals/state/assist": s["assist"][k],
    }
    for path, values in series.items():
        rec.send_columns(path, indexes=[times], columns=rr.Scalars.columns(scalars=values))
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


def log_event(rec: rr.RecordingStream, ev: Mapping[str, object]) -> None:
    """An automaton transition as a text line at its time."""
    rec.set_time("time", duration=float(ev["t"]))  # type: ignore[arg-type]
    rec.log(
        "events",
        rr.TextLog(
            f"trial {ev.get('trial')}: {ev.get('from_state')} -> {ev.get('to_state')} "
            f"({ev.get('eps')})"
        ),
    )


def log_fa(rec: rr.RecordingStream, times_s: Sequence[float], fa: Sequence[float]) -> None:
    """FA per trial, each at its trial's end."""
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
) -> None:
    """Send each trial's signals, events and FA."""
    fa_t: list[float] = []
    fa_v: list[float] = []
    for tr in trials:
        t = np.asarray(tr.signals["t"], dtype=np.float64)
        if t.size == 0:
            continue
        log_exo_block(rec, tr.signals, 0, decimate_3d, decimate_plots)
        for ev in tr.events:
            log_event(rec, ev)
        if tr.fa is not None:
            fa_t.append(float(t[-1]))
            fa_v.append(float(tr.fa))
    log_fa(rec, fa_t, fa_v)


def open_stream(recording_id: str, *sinks: object) -> rr.RecordingStream:
    """A recording stream of this application with the given sinks."""
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id)
    rec.set_sinks(*sinks)  # type: ignore[arg-type]
    return rec


def start_exo_recording(rec: rr.RecordingStream, geom: ArmGeometry) -> None:
    """Blueprint and the static scene of an exoskeleton recording."""
    rec.send_blueprint(exo_blueprint())
    log_static_arm(rec, geom)


def write_exo_rrd(
    path: str | Path, recording_id: str, geom: ArmGeometry, trials: Iterable[TrialTrace]
) -> Path:
    """Write an .rrd file of an exoskeleton protocol; returns its path."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    rec = open_stream(recording_id, rr.FileSink(str(out)))
    try:
        start_exo_recording(rec, geom)
        log_exo_trials(rec, trials)
    finally:
        close_stream(rec)
    return out


@dataclass(frozen=True)
class CircleGeometry:
    """The circle to track: centre (m) and radius (m)."""

    center: tuple[float, float, float]
    radius: float


def circle_blueprint() -> rrb.Blueprint:
    return _blueprint(
        "Hand and path",
        [("signals/d", "Distance to the path (mm)"), ("signals", "Forces (N) and gains")],
    )


def start_circle_recording(rec: rr.RecordingStream, geom: CircleGeometry) -> None:
    """Blueprint and the target path of a circle-tracking recording."""
    rec.send_blueprint(circle_blueprint())
    cx, cy, cz = geom.center
    a = np.linspace(0.0, 2 * math.pi, 181)
    circle = np.stack(
        [cx + geom.radius * np.cos(a), cy + geom.radius * np.sin(a), np.full_like(a, cz)],
        axis=1,
    )
    rec.log("world/target", rr.LineStrips3D([circle], colors=[[220, 40, 40]]), static=True)


def log_circle_block(
    rec: rr.RecordingStream,
    s: Mapping[str, NDArray[np.float64]],
    offset: int = 0,
    decimate: int = 4,
) -> None:
    """Send a block of one lap's signals: the hand, its distance to the path, the forces."""
    t = np.asarray(s["t"], dtype=np.float64)
    k = _every(t.size, offset, decimate)
    if t[k].size == 0:
        return
    times = rr.TimeColumn("time", duration=t[k])
    pts = np.stack([s["x"][k], s["y"][k], s["z"][k]], axis=1)
    rec.send_columns("world/hand", indexes=[times], columns=rr.Points3D.columns(positions=pts))
    for name in ("d", "f_an", "f_at", "k_ani", "k_ati"):
        values = s[name][k] * (1e3 if name == "d" else 1.0)
        rec.send_columns(
            f"signals/{name}", indexes=[times], columns=rr.Scalars.columns(scalars=values)
        )


def write_circle_rrd(
    path: str | Path,
    recording_id: str,
    geom: CircleGeometry,
    laps: Iterable[TrialTrace],
    decimate: int = 4,
) -> Path:
    """Write an .rrd file of a circle-tracking protocol: the path, the hand, the forces."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    rec = open_stream(recording_id, rr.FileSink(str(out)))
    try:
        start_circle_recording(rec, geom)
        for lap in laps:
            log_circle_block(rec, lap.signals, 0, decimate)
    finally:
        close_stream(rec)
    return out


def close_stream(rec: rr.RecordingStream) -> None:
    """Flush, disconnect and drop a stream without leaking its threads (rerun-notes.md, 1)."""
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
