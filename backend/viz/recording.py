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


def exo_blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="Arm"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="signals/torque", name="Torque (Nm)"),
                rrb.TimeSeriesView(origin="signals/angle", name="Joint angle (deg)"),
                rrb.TimeSeriesView(origin="signals/state", name="Automaton state"),
                rrb.TimeSeriesView(origin="trials", name="FA per trial"),
            ),
            column_shares=[2, 3],
        ),
        collapse_panels=True,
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


def log_exo_trials(
    rec: rr.RecordingStream,
    trials: Iterable[TrialTrace],
    decimate_3d: int = 40,
    decimate_plots: int = 10,
) -> None:
    """Send each trial's signals as columns (time line ``time``, seconds of session time)."""
    fa_t: list[float] = []
    fa_v: list[float] = []
    for tr in trials:
        s = tr.signals
        t = np.asarray(s["t"], dtype=np.float64)
        if t.size == 0:
            continue
        k = slice(None, None, decimate_plots)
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
        j = slice(None, None, decimate_3d)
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
        for ev in tr.events:
            rec.set_time("time", duration=float(ev["t"]))  # type: ignore[arg-type]
            rec.log(
                "events",
                rr.TextLog(
                    f"trial {ev.get('trial')}: {ev.get('from_state')} -> {ev.get('to_state')} "
                    f"({ev.get('eps')})"
                ),
            )
        if tr.fa is not None:
            fa_t.append(float(t[-1]))
            fa_v.append(float(tr.fa))
    if fa_t:
        rec.send_columns(
            "trials/fa",
            indexes=[rr.TimeColumn("time", duration=fa_t)],
            columns=rr.Scalars.columns(scalars=fa_v),
        )


def write_exo_rrd(
    path: str | Path, recording_id: str, geom: ArmGeometry, trials: Iterable[TrialTrace]
) -> Path:
    """Write an .rrd file of an exoskeleton protocol; returns its path."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id)
    rec.set_sinks(rr.FileSink(str(out)))
    try:
        rec.send_blueprint(exo_blueprint())
        log_static_arm(rec, geom)
        log_exo_trials(rec, trials)
        rec.flush()
    finally:
        close_stream(rec)
    return out


def write_circle_rrd(
    path: str | Path,
    recording_id: str,
    center: tuple[float, float, float],
    radius: float,
    laps: Iterable[TrialTrace],
    decimate: int = 4,
) -> Path:
    """Write an .rrd file of a circle-tracking protocol: the path, the hand, the forces."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id)
    rec.set_sinks(rr.FileSink(str(out)))
    try:
        a = np.linspace(0.0, 2 * math.pi, 181)
        circle = np.stack(
            [
                center[0] + radius * np.cos(a),
                center[1] + radius * np.sin(a),
                np.full_like(a, center[2]),
            ],
            axis=1,
        )
        rec.log("world/target", rr.LineStrips3D([circle], colors=[[220, 40, 40]]), static=True)
        for lap in laps:
            s = lap.signals
            t = np.asarray(s["t"], dtype=np.float64)
            if t.size == 0:
                continue
            k = slice(None, None, decimate)
            times = rr.TimeColumn("time", duration=t[k])
            pts = np.stack([s["x"][k], s["y"][k], s["z"][k]], axis=1)
            rec.send_columns(
                "world/hand", indexes=[times], columns=rr.Points3D.columns(positions=pts)
            )
            for name in ("d", "f_an", "f_at", "k_ani", "k_ati"):
                values = s[name][k] * (1e3 if name == "d" else 1.0)
                rec.send_columns(
                    f"signals/{name}", indexes=[times], columns=rr.Scalars.columns(scalars=values)
                )
        rec.flush()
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
