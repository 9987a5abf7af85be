"""Rerun recordings of a protocol, laid out for a therapist: the device's assistance against the
patient's own torque with the limit drawn (N·m; forces in N and the distance from the path in mm
for the circle), the phase of the task in words, the arm (or hand) in frame, the joint angle in
degrees and FA per trial (0-4); colour-blind safe colours and legends logged as static styles.
Logged in columns (``send_columns``), never per control tick (rerun-notes.md: ~0.4 µs a sample in
columns against ~40 µs a ``log`` call).

This module holds what both devices' recordings share (the SDK's streams, taken in turns;
the colours, the phases in words, the layout's parts, the events and the session's end); the
exoskeleton's are in :mod:`backend.viz.exo`, the end effector's in :mod:`backend.viz.circle`.
It takes plain arrays; it imports neither mujoco nor the simulator.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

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


def legend() -> rrb.PlotLegend:
    return rrb.PlotLegend(corner=rrb.Corner2D.LeftBottom, visible=True)


def panels() -> tuple[rrb.BlueprintPanel, rrb.SelectionPanel, rrb.TimePanel]:
    """Side panels collapsed and the time panel hidden, so the plots get the height their axis
    ticks need at 800x450; the viewer's toolbar opens them again."""
    return (
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="hidden"),
    )


def last(seconds: float) -> rrb.VisibleTimeRange:
    """The last ``seconds`` of the session's time line up to the time the viewer shows."""
    return rrb.VisibleTimeRange(
        "time",
        start=rrb.TimeRangeBoundary.cursor_relative(seconds=-seconds),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )


def window(live: bool) -> list[rrb.VisibleTimeRange] | None:
    """The time a view shows: the live window (:data:`LIVE_WINDOW_S` up to the time shown) while
    the session runs, everything (the default) in its recording."""
    return [last(LIVE_WINDOW_S)] if live else None


def phase_view(name: str, live: bool = False) -> rrb.StateTimelineView:
    return rrb.StateTimelineView(origin="phase", name=name, time_ranges=window(live))


def log_styles(
    rec: rr.RecordingStream, styles: Mapping[str, tuple[tuple[int, int, int], str, float]]
) -> None:
    """Colour, legend name and width of each series (static: they hold for the whole session)."""
    for path, (color, name, width) in styles.items():
        rec.log(path, rr.SeriesLines(colors=[color], names=[name], widths=[width]), static=True)


def every(n: int, offset: int, step: int) -> slice:
    """The samples of a block whose index in the trial (``offset`` + i) is a multiple of ``step``,
    so that blocks sent one after another decimate like the whole trial at once."""
    return slice((-offset) % step, n, step)


def log_limits(
    rec: rr.RecordingStream, times: NDArray[np.float64], paths: Mapping[str, float]
) -> None:
    """Constant lines (a limit) over a block: the value at the block's first and last time."""
    if times.size == 0:
        return
    ends = np.array([times[0], times[-1]], dtype=np.float64)
    col = [rr.TimeColumn("time", duration=ends)]
    for path, value in paths.items():
        rec.send_columns(path, indexes=col, columns=rr.Scalars.columns(scalars=np.full(2, value)))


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


@contextlib.contextmanager
def file_recording(path: str | Path, recording_id: str) -> Iterator[rr.RecordingStream]:
    """A stream written to the .rrd file at ``path`` (its folder made), closed when the block
    ends, however it ends (:func:`close_stream`)."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    rec = open_stream(recording_id, rr.FileSink(str(out)))
    try:
        yield rec
    finally:
        close_stream(rec)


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
